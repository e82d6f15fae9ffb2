"""The CDR layouts (``radio_emulator/tools/ros2_cdr.py``): for any numbers, an encoder's bytes are
the type store's own serialisation of the message built from them, in Jazzy's and Humble's
stores, and a message whose numbers the store does not write in place is refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from radio_emulator.tools.ros2_cdr import LAYOUTS_KEPT, CdrLayout, LayoutError, Ros2Encoder
from radio_emulator.tools.ros2_messages import (
    DIAGNOSTIC_ARRAY,
    MARKER_ARRAY,
    POSE_ARRAY,
    POSE_WITH_COVARIANCE,
    TF_MESSAGE,
    Status,
    covariance_6x6,
    ellipse_numbers,
    stamp,
    yaw_quaternion,
)

ENCODERS = {name: Ros2Encoder(name) for name in ("ROS2_JAZZY", "ROS2_HUMBLE")}
numbers = st.floats(allow_nan=True, allow_infinity=True, width=64)
times = st.floats(min_value=0.0, max_value=2.0e9, allow_nan=False)
frames = st.sampled_from(["robot_1", "robot_12", "world", ""])
stores = st.sampled_from(sorted(ENCODERS))


def reference(encoder: Ros2Encoder, message, typename: str) -> bytes:
    """The message serialised by the type store itself."""
    return encoder.messages.cdr(message, typename)


@settings(max_examples=200, deadline=None)
@given(
    stores,
    times,
    frames,
    st.lists(numbers, min_size=0, max_size=16).filter(lambda v: len(v) % 2 == 0),
)
def test_pose_arrays_are_the_stores_bytes(store, t_s, frame, xy):
    enc = ENCODERS[store]
    pos = np.array(xy, dtype=float).reshape(-1, 2)
    message = enc.messages.pose_array(*stamp(t_s), frame, xy)
    assert enc.pose_array(t_s, frame, pos) == reference(enc, message, POSE_ARRAY)


@settings(max_examples=200, deadline=None)
@given(stores, times, frames, st.lists(numbers, min_size=6, max_size=6))
def test_poses_with_covariance_are_the_stores_bytes(store, t_s, frame, v):
    enc = ENCODERS[store]
    message = enc.messages.pose_with_covariance(*stamp(t_s), frame, *v)
    ours = enc.pose_with_covariance(t_s, frame, v[:2], np.array(v[2:]).reshape(2, 2))
    assert ours == reference(enc, message, POSE_WITH_COVARIANCE)


@settings(max_examples=200, deadline=None)
@given(stores, times, frames, numbers, numbers, st.floats(-10.0, 10.0))
@example("ROS2_JAZZY", 0.0, "robot_1", 0.0, 0.0, -5e-324)  # a turn of -0.0: the sign kept
def test_transforms_are_the_stores_bytes(store, t_s, child, x, y, yaw):
    enc = ENCODERS[store]
    message = enc.messages.transform(*stamp(t_s), child, x, y, *yaw_quaternion(yaw))
    assert enc.transform(t_s, child, (x, y), yaw) == reference(enc, message, TF_MESSAGE)


finite = st.floats(-1e3, 1e3)


@st.composite
def teams(draw):
    n = draw(st.integers(1, 6))
    ids = sorted(draw(st.sets(st.integers(1, 30), min_size=n, max_size=n)))
    pos = np.array([[draw(finite), draw(finite)] for _ in ids])
    cov = []
    for _ in ids:
        a, b, c = draw(st.floats(0, 50)), draw(st.floats(0, 50)), draw(st.floats(-1, 1))
        off = c * np.sqrt(a * b)
        cov.append([[a, off], [off, b]])
    skip = draw(st.sampled_from([None, *ids]))
    gone = tuple(draw(st.sets(st.integers(31, 40), max_size=3)))
    return ids, pos, np.array(cov), skip, gone


@settings(max_examples=150, deadline=None)
@given(stores, times, frames, teams(), st.booleans())
def test_ellipses_are_the_stores_bytes(store, t_s, frame, team, clear):
    enc = ENCODERS[store]
    ids, pos, cov, skip, gone = team
    drawn, values = ellipse_numbers(ids, pos, cov, skip)
    message = enc.messages.ellipses(*stamp(t_s), frame, drawn, values, clear, gone)
    ours = enc.ellipses(t_s, frame, ids, pos, cov, skip, clear, gone)
    assert ours == reference(enc, message, MARKER_ARRAY)


def test_the_numbers_land_where_ros_2_reads_them():
    """Known answer, decoded by the store: a mate's pose and its covariance in place."""
    enc = ENCODERS["ROS2_JAZZY"]
    raw = enc.pose_with_covariance(12.5, "robot_3", (1.5, -2.25), [[0.5, 0.125], [0.125, 2.0]])
    msg = enc.store.deserialize_cdr(raw, POSE_WITH_COVARIANCE)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert msg.header.frame_id == "robot_3"
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (1.5, -2.25)
    np.testing.assert_array_equal(msg.pose.covariance, covariance_6x6([[0.5, 0.125], [0.125, 2.0]]))
    tf = enc.store.deserialize_cdr(enc.transform(1.0, "robot_2", (3.0, 4.0), np.pi), TF_MESSAGE)
    q = tf.transforms[0].transform.rotation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 1.0, pytest.approx(0.0, abs=1e-15))


def test_diagnostics_are_serialised_by_the_store():
    enc = ENCODERS["ROS2_JAZZY"]
    statuses = [Status("rfloc: team", "WARN", "4 of 5 robots live", (("live", "1 2 3 4"),))]
    raw = enc.diagnostics(3.25, statuses)
    msg = enc.store.deserialize_cdr(raw, DIAGNOSTIC_ARRAY)
    assert msg.status[0].message == "4 of 5 robots live"
    assert (msg.status[0].values[0].key, msg.status[0].values[0].value) == ("live", "1 2 3 4")


def test_a_message_that_drops_a_number_is_refused():
    enc = ENCODERS["ROS2_JAZZY"]

    def make(sec, ns, x, y):  # y never reaches the message
        return enc.messages.pose_array(sec, ns, "robot_1", (x, 0.0))

    with pytest.raises(LayoutError, match="number 3 is not in"):
        CdrLayout(enc.store, POSE_ARRAY, make, "iIdd")


def test_a_message_whose_shape_follows_its_numbers_is_refused():
    enc = ENCODERS["ROS2_JAZZY"]

    def make(sec, ns, x):  # the frame's length depends on the number
        return enc.messages.pose_array(sec, ns, "r" * (int(x) % 7), (x, x))

    with pytest.raises(LayoutError, match="does not write its numbers in place"):
        CdrLayout(enc.store, POSE_ARRAY, make, "iId")


def test_an_encoder_keeps_a_bounded_number_of_layouts():
    enc = Ros2Encoder()
    for k in range(LAYOUTS_KEPT + 40):
        enc.pose_with_covariance(1.0, f"robot_{k}", (0.0, 0.0), np.eye(2))
    assert len(enc._layouts) == LAYOUTS_KEPT
