"""The team as ROS 2 sees it, sans I/O (``radio_emulator/tools/ros2_face.py``): the samples of a
simulated run decode to the agents' estimates, under rmw_zenoh's keys and attachments, with a
liveliness token for the node and for each publisher as its topic appears."""

from __future__ import annotations

import queue

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from zenoh_ros2_sdk.attachment import Attachment as SdkAttachment

from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.tools import rmw_zenoh as rz
from radio_emulator.tools.ros2_face import Ros2Face
from radio_emulator.tools.ros2_messages import DIAGNOSTIC_ARRAY, POSE_ARRAY, POSE_WITH_COVARIANCE
from radio_emulator.tools.view import view_of
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.wire.messages import Estimate

SAME = 1e-9
"""The agents' numbers after a CDR round trip [m, m²] (the issue's tolerance; float64 gives
them exactly)."""
SESSION = "0123456789abcdef"


@pytest.fixture(scope="module")
def run():
    spec = build_runs("paper", 1, 3.0, seed=3)[0]
    sim = Simulation(spec)
    estimates = sim.estimates()
    return sim.medium, estimates


def test_estimates_decode_to_the_agents_numbers_under_rmw_zenoh_keys(run):
    _, estimates = run
    face = Ros2Face(SESSION, domain=4)
    store = get_typestore(Stores.ROS2_JAZZY)
    sequences: dict[str, list[int]] = {}
    for est in estimates:
        pubs = face.on_estimate(est, now_ns=round(est.t * 1e9))
        by_topic = {p.topic: p for p in pubs}
        arr = store.deserialize_cdr(by_topic[f"/robot_{est.src}/estimate"].payload, POSE_ARRAY)
        assert arr.header.frame_id == f"robot_{est.src}"
        assert arr.header.stamp.sec * 10**9 + arr.header.stamp.nanosec == round(est.t * 1e9)
        got = np.array([[p.position.x, p.position.y] for p in arr.poses])
        np.testing.assert_allclose(got, est.pos_m, atol=SAME, rtol=0)
        for k, rid in enumerate(est.ids):
            if rid == est.src:
                continue
            pub = by_topic[f"/robot_{est.src}/mates/robot_{rid}"]
            mate = store.deserialize_cdr(pub.payload, POSE_WITH_COVARIANCE)
            cov = np.asarray(mate.pose.covariance).reshape(6, 6)
            np.testing.assert_allclose(cov[:2, :2], est.cov_m2[k], atol=SAME, rtol=0)
            assert mate.pose.pose.position.x == pytest.approx(est.pos_m[k][0], abs=SAME)
        for p in pubs:
            assert p.key == rz.topic_key(4, p.topic, p.typename)
            theirs = SdkAttachment.from_bytes(p.attachment)  # the independent decoder
            assert theirs.timestamp_ns == round(est.t * 1e9) and len(theirs.gid) == 16
            sequences.setdefault(p.topic, []).append(theirs.sequence_id)
    # each publisher numbers its samples 1, 2, 3, ... and has a GID of its own
    assert all(seq == list(range(1, len(seq) + 1)) for seq in sequences.values())
    assert len({p.gid for p in face._publishers.values()}) == len(sequences)


def test_the_node_and_each_publisher_get_one_token_as_they_appear(run):
    medium, estimates = run
    face = Ros2Face(SESSION, namespace="/lab", node_name="rfloc_face")
    assert face.take_new_tokens() == [face.node.token()]
    first = estimates[0]
    pubs = face.on_estimate(first, 0)
    tokens = face.take_new_tokens()
    assert len(tokens) == len(pubs) and all("/MP/%/%lab/rfloc_face/" in t for t in tokens)
    same = next(e for e in estimates[1:] if e.src == first.src and e.ids == first.ids)
    assert face.on_estimate(same, 1) and face.take_new_tokens() == []  # no new topic
    truth = medium.truth(first.slot)
    pubs = face.on_truth(truth, 2)  # the truth, and the /tf of the estimate that waited
    tokens = face.take_new_tokens()
    assert tokens[0].endswith(
        f"/%truth/geometry_msgs::msg::dds_::PoseArray_/{rz.type_hash(POSE_ARRAY)}/::2,:,:,:,,"
    )
    view = view_of(first, truth)
    topics = [p.topic for p in pubs]
    assert topics == (["/truth"] if view.mirrored else ["/truth", "/tf"])
    assert face.stats.mirrored_tf_skipped == int(view.mirrored)


PLACED_SAME = 1e-9
"""The face's closed-form placement against the live view's [m, rad, -]."""


def test_the_face_places_estimates_as_the_live_view_does(run):
    from radio_emulator.tools.ros2_face import place

    medium, estimates = run
    mirrored = 0
    for est in estimates:
        truth = medium.truth(est.slot)
        view, ours = view_of(est, truth), place(est, truth)
        assert ours.mirrored == view.mirrored
        mirrored += ours.mirrored
        np.testing.assert_allclose(ours.translation_m, view.translation_m, atol=PLACED_SAME)
        assert np.cos(ours.yaw_rad - view.yaw_rad) == pytest.approx(1.0, abs=PLACED_SAME)
        assert ours.error_m == pytest.approx(view.error_m, abs=PLACED_SAME)
        np.testing.assert_allclose(ours.mahalanobis2, view.mahalanobis2, rtol=1e-9)
    assert 0 < len(estimates)


def test_the_humble_format_writes_no_type_hash_and_the_same_messages(run):
    from radio_emulator.tools.ros2_messages import MARKER_ARRAY

    _, estimates = run
    est = next(e for e in estimates if len(e.ids) >= 3)
    face = Ros2Face(SESSION, distro="humble")
    pubs = face.on_estimate(est, 0)
    assert all(p.key.endswith("/TypeHashNotSupported") for p in pubs)
    assert all("/TypeHashNotSupported/" in t for t in face.take_new_tokens()[1:])
    humble = next(p for p in pubs if p.typename == MARKER_ARRAY)
    jazzy = next(p for p in Ros2Face(SESSION).on_estimate(est, 0) if p.typename == MARKER_ARRAY)
    # Humble's Marker has Jazzy's fields (ros2/common_interfaces #153): the same bytes
    assert humble.payload == jazzy.payload
    markers = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(humble.payload, MARKER_ARRAY)
    drawn = [m for m in markers.markers if m.action == m.ADD]
    assert len(drawn) == 3 * (len(est.ids) - 1)
    assert all(m.header.frame_id == f"robot_{est.src}" for m in drawn)


def test_the_diagnostics_say_who_is_live_and_what_went_missing(run):
    medium, estimates = run
    face = Ros2Face(SESSION)
    face.figures.warmup_s = 0.0
    quiet = 3  # robot 3 is heard no more after the first slot
    for est in estimates:
        if est.src != quiet or est.slot < 2:
            face.on_estimate(est, now_ns=round(est.t * 1e9))
    for slot in range(medium.slots):
        face.on_truth(medium.truth(slot), now_ns=round(slot * 0.05 * 1e9))
    pub = face.diagnostics(now_ns=round(3.0 * 1e9))
    msg = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(pub.payload, DIAGNOSTIC_ARRAY)
    (status,) = msg.status
    values = {v.key: v.value for v in status.values}
    assert pub.topic == "/diagnostics" and status.level == 1  # WARN
    assert status.message == "4 of 5 robots live" and values["live"] == "1 2 4 5"
    assert int(values["missing estimates"]) > 50  # robot 3's, slot after slot
    assert values["coverage 1 sigma"].endswith("%")


def test_bad_settings_are_refused():
    for bad in ({"distro": "rolling"}, {"domain": 300}, {"namespace": "lab"}):
        with pytest.raises(ValueError):
            Ros2Face(SESSION, **bad)


def test_the_shipped_rviz_configuration_shows_topics_the_face_publishes():
    """deploy/ros2/rfloc.rviz (for robots 1-5) subscribes to topics the face announces, with
    the display class that fits each one's type, in the fixed frame ``world``."""
    from pathlib import Path

    from ruamel.yaml import YAML

    root = Path(__file__).resolve().parents[2]
    config = YAML(typ="safe").load((root / "deploy" / "ros2" / "rfloc.rviz").read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    face = Ros2Face(SESSION)
    face.on_team((1, 2, 3, 4, 5))
    types = {t: p for t, p in face.topics.items()}
    display_for = {
        "rviz_default_plugins/PoseArray": "geometry_msgs::msg::dds_::PoseArray_",
        "rviz_default_plugins/MarkerArray": "visualization_msgs::msg::dds_::MarkerArray_",
        "rviz_default_plugins/PoseWithCovariance": (
            "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
        ),
    }
    shown = [d for d in manager["Displays"] if "Topic" in d]
    assert {d["Topic"]["Value"] for d in shown} >= {
        "/truth",
        *(f"/robot_{r}/estimate" for r in (1, 2, 3, 4, 5)),
    }
    for display in shown:
        topic = display["Topic"]["Value"]
        assert topic in types, topic
        assert display_for[display["Class"]] in types[topic], (topic, display["Class"])


def test_the_command_refuses_what_it_cannot_do(tmp_path, capsys):
    from radio_emulator.tools.ros2_cli import main

    with pytest.raises(SystemExit) as done:  # under mTLS its certificate may only hear
        main(["--tls-dir", str(tmp_path)])
    assert done.value.code == 2 and "--ros2-connect" in capsys.readouterr().err
    assert main(["--domain-id", "500", "--connect", "tcp/127.0.0.1:9"]) == 2
    assert "ROS_DOMAIN_ID must be in [0, 232]" in capsys.readouterr().err


def test_the_intake_keeps_the_latest_messages_and_counts_the_dropped():
    from radio_emulator.tools.ros2_cli import _Intake

    intake = _Intake(size=3)
    for k in range(5):
        intake.put(k)
    assert intake.dropped == 2
    assert [intake.get(timeout=0.1) for _ in range(3)] == [2, 3, 4]
    assert intake.empty()
    with pytest.raises(queue.Empty):
        intake.get(timeout=0.01)


def test_a_robots_first_ellipses_clear_then_only_the_mates_that_left_are_deleted():
    from radio_emulator.tools.ros2_face import ELLIPSES_EVERY_S
    from radio_emulator.tools.ros2_messages import MARKER_ARRAY

    store = get_typestore(Stores.ROS2_JAZZY)
    Marker = store.types["visualization_msgs/msg/Marker"]
    face = Ros2Face(SESSION)

    def markers(ids, t):
        pos = np.arange(2.0 * len(ids)).reshape(-1, 2)
        cov = np.tile(np.diag([0.2, 0.1]), (len(ids), 1, 1))
        cov[0] = 0.0  # robot 1, the estimating robot, at its origin
        est = Estimate(1, round(t / 0.05), t, ids, pos, cov, "improved")
        (pub,) = [p for p in face.on_estimate(est, round(t * 1e9)) if p.typename == MARKER_ARRAY]
        return [
            (m.action, m.ns, m.id) for m in store.deserialize_cdr(pub.payload, MARKER_ARRAY).markers
        ]

    adds = [(Marker.ADD, f"robot_{j}", k) for j in (2, 3) for k in (1, 2, 3)]
    assert markers((1, 2, 3), 0.0) == [(Marker.DELETEALL, "", 0), *adds]
    assert markers((1, 2, 3), ELLIPSES_EVERY_S) == adds  # the same mates: each replaces its own
    left = [(Marker.DELETE, "robot_3", k) for k in (1, 2, 3)]
    assert markers((1, 2), 2 * ELLIPSES_EVERY_S) == [*left, *adds[:3]]
