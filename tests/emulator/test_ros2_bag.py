"""``rfloc-bag``: a recording exported as a ROS 2 bag and read back with rosbags gives the live
view's positions and covariances, the truth and the transforms
(``radio_emulator/tools/ros2_bag.py``)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from test_recording_files import record_simulation

from radio_emulator.tools import ros2_bag
from radio_emulator.tools.recording import read_recording
from radio_emulator.tools.ros2_messages import ELLIPSE_SIGMAS, UNOBSERVED_VAR
from radio_emulator.tools.view import view_of
from rfloc_agent.estimator.ellipse import confidence_ellipse

SAME = 1e-12
"""Positions and covariances after a CDR round trip [m, m²] (float64 on both sides)."""


def test_a_bag_read_back_gives_the_estimates_covariances_truth_and_transforms(tmp_path):
    path = tmp_path / "sim.mcap"
    record_simulation(path)
    assert ros2_bag.main([str(path), str(tmp_path / "bag")]) == 0
    rec = read_recording(path)
    ts = get_typestore(Stores.ROS2_JAZZY)
    got = defaultdict(list)
    with Reader(tmp_path / "bag") as reader:
        for conn, timestamp, raw in reader.messages():
            got[conn.topic].append((conn.msgtype, timestamp, ts.deserialize_cdr(raw, conn.msgtype)))
    # truth: every slot, in world
    assert len(got["/truth"]) == len(rec.truth)
    msgtype, stamp, truth0 = got["/truth"][0]
    assert msgtype == "geometry_msgs/msg/PoseArray" and truth0.header.frame_id == "world"
    np.testing.assert_allclose(
        [[p.position.x, p.position.y] for p in truth0.poses], rec.truth[0].pos_m, atol=SAME
    )
    # robot 2's estimates: poses and each mate's covariance, as the live view places them
    placed = [e for e in rec.estimates if e.src == 2 and len(e.ids) >= 2]
    arrays = got["/robot_2/estimate"]
    assert len(arrays) == len(placed) > 0
    est = placed[-1]
    view = view_of(est, rec.truth[est.slot])
    _, stamp, arr = arrays[-1]
    assert stamp == round(est.t * 1e9) and arr.header.frame_id == "robot_2"
    np.testing.assert_allclose(
        [[p.position.x, p.position.y] for p in arr.poses], view.pos_m, atol=SAME
    )
    for k, rid in enumerate(view.ids):
        if rid == 2:
            continue
        msgtype, _, mate = got[f"/robot_2/mates/robot_{rid}"][-1]
        assert msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped"
        cov = np.asarray(mate.pose.covariance).reshape(6, 6)
        np.testing.assert_allclose(cov[:2, :2], view.cov_m2[k], atol=SAME)
        assert np.all(np.diag(cov)[2:] == UNOBSERVED_VAR)  # never zeros
        assert mate.pose.pose.position.x == view.pos_m[k][0]
    # the ellipses: a DELETEALL, then 1/2/3 sigma of every mate, as flat cylinders whose
    # diameters and turn are the k-sigma ellipse's
    _, _, markers = got["/robot_2/ellipses"][-1]
    assert markers.markers[0].action == 3  # DELETEALL
    drawn = {(m.ns, m.id): m for m in markers.markers[1:]}
    mates = [rid for rid in view.ids if rid != 2]
    assert set(drawn) == {(f"robot_{r}", k) for r in mates for k in ELLIPSE_SIGMAS}
    k = view.ids.index(mates[0])
    disc = drawn[(f"robot_{mates[0]}", 2)]
    want = confidence_ellipse(view.cov_m2[k], 2.0)
    assert disc.type == 3 and disc.action == 0  # CYLINDER, ADD
    assert (disc.pose.position.x, disc.pose.position.y) == tuple(view.pos_m[k])
    assert disc.scale.x == pytest.approx(2 * want.semi_major_m, rel=1e-9)
    assert disc.scale.y == pytest.approx(2 * want.semi_minor_m, rel=1e-9)
    yaw = 2 * np.arctan2(disc.pose.orientation.z, disc.pose.orientation.w)
    assert np.cos(2 * (yaw - want.angle_rad)) == pytest.approx(1.0, abs=1e-9)  # axis, mod pi
    # one /tf: world -> robot_<id> at each placed estimate
    transforms = [m.transforms[0] for _, _, m in got["/tf"]]
    assert len(transforms) == sum(len(e.ids) >= 2 for e in rec.estimates)
    last = [t for t in transforms if t.child_frame_id == "robot_2"][-1]
    assert last.header.frame_id == "world"
    assert abs(last.transform.translation.x - view.translation_m[0]) < SAME
    assert (
        abs(2 * np.arctan2(last.transform.rotation.z, last.transform.rotation.w) - view.yaw_rad)
        % (2 * np.pi)
        < 1e-9
    )


def test_a_bad_recording_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_text("no")
    assert ros2_bag.main([str(bad), str(tmp_path / "bag")]) == 2
    assert "bad.mcap: not a readable MCAP file" in capsys.readouterr().err
