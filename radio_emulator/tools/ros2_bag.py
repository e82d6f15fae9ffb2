"""``rfloc-bag``: export a recording as a ROS 2 bag (rosbag2, MCAP storage, CDR) with standard
messages (``docs/design.md`` §6.3).

Per robot ``i`` (frame ``robot_<i>``), at each placed estimate's slot time:

* ``/robot_<i>/estimate`` -- ``geometry_msgs/msg/PoseArray`` of every robot of the estimate;
* ``/robot_<i>/mates/robot_<j>`` -- ``geometry_msgs/msg/PoseWithCovarianceStamped`` of team mate
  ``j``: the x/y covariance in place (indices 0, 1, 6, 7 of the 6×6), :data:`UNOBSERVED_VAR`
  on z, roll, pitch and yaw (never zeros: RViz mishandles them);

and ``/truth`` (``PoseArray`` in ``world``) and one ``/tf`` (``tf2_msgs/msg/TFMessage``)
with ``world`` → ``robot_<i>`` from the scoring's least-squares alignment. Positions and
covariances are the live view's (``radio_emulator/tools/view.py``): mirror-corrected in the robot's
frame, so that the transform is a rotation. Timestamps are the run's virtual time.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path

import numpy as np

UNOBSERVED_VAR = 1e6
"""Variance given to the axes a 2-D estimate does not observe (z, roll, pitch, yaw) [m², rad²]."""
STORE = "ROS2_JAZZY"
"""The type store (Humble, Jazzy and Kilted serialise these messages to the same bytes)."""


def covariance_6x6(cov_m2) -> list[float]:
    """The row-major 6×6 pose covariance of a 2×2 position covariance [m²]."""
    c = np.zeros((6, 6))
    c[:2, :2] = cov_m2
    for k in range(2, 6):
        c[k, k] = UNOBSERVED_VAR
    return c.reshape(-1).tolist()


def export(recording: Path, out: Path, progress=None) -> dict[str, int]:
    """Write the bag of ``recording`` into the folder ``out`` (replaced); messages per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from radio_emulator.tools.recording import read_recording
    from radio_emulator.tools.view import view_of

    rec = read_recording(recording)
    ts = get_typestore(getattr(Stores, STORE))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Pose, Point, Quat = (
        T["geometry_msgs/msg/Pose"],
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
    )
    PoseArray = T["geometry_msgs/msg/PoseArray"]
    PoseCov, PoseCovStamped = (
        T["geometry_msgs/msg/PoseWithCovariance"],
        T["geometry_msgs/msg/PoseWithCovarianceStamped"],
    )
    TF, TransformStamped = T["tf2_msgs/msg/TFMessage"], T["geometry_msgs/msg/TransformStamped"]
    Transform, Vector3 = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/Vector3"]

    def header(t: float, frame: str):
        ns = round(t * 1e9)
        return Header(
            stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame
        )

    def pose(x: float, y: float, yaw: float = 0.0):
        q = Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        return Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=q)

    if out.exists():
        shutil.rmtree(out)
    counts: dict[str, int] = {}
    connections: dict[str, object] = {}
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:

        def write(topic: str, msgtype: str, message, t: float) -> None:
            conn = connections.get(topic)
            if conn is None:
                conn = connections[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conn, round(t * 1e9), ts.serialize_cdr(message, msgtype))
            counts[topic] = counts.get(topic, 0) + 1

        for slot in sorted(rec.truth):
            truth = rec.truth[slot]
            poses = [pose(x, y) for x, y in truth.pos_m]
            msg = PoseArray(header=header(truth.t, "world"), poses=poses)
            write("/truth", "geometry_msgs/msg/PoseArray", msg, truth.t)
        for est in rec.estimates:
            truth = rec.truth.get(est.slot)
            view = None if truth is None else view_of(est, truth)
            if view is None:
                continue
            frame = f"robot_{est.src}"
            arr = PoseArray(header=header(est.t, frame), poses=[pose(x, y) for x, y in view.pos_m])
            write(f"/{frame}/estimate", "geometry_msgs/msg/PoseArray", arr, est.t)
            for rid, (x, y), cov in zip(view.ids, view.pos_m, view.cov_m2, strict=True):
                if rid == est.src:
                    continue
                msg = PoseCovStamped(
                    header=header(est.t, frame),
                    pose=PoseCov(pose=pose(x, y), covariance=np.array(covariance_6x6(cov))),
                )
                write(
                    f"/{frame}/mates/robot_{rid}",
                    "geometry_msgs/msg/PoseWithCovarianceStamped",
                    msg,
                    est.t,
                )
            tx, ty = view.translation_m
            tf = TransformStamped(
                header=header(est.t, "world"),
                child_frame_id=frame,
                transform=Transform(
                    translation=Vector3(x=float(tx), y=float(ty), z=0.0),
                    rotation=pose(0, 0, view.yaw_rad).orientation,
                ),
            )
            write("/tf", "tf2_msgs/msg/TFMessage", TF(transforms=[tf]), est.t)
            if progress is not None:
                progress(1)
    return counts


def main(argv: list[str] | None = None, prog: str = "rfloc-bag") -> int:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Export a recording (rfloc-record) as a ROS 2 bag (MCAP storage, CDR).",
    )
    parser.add_argument("recording", type=Path, help="the MCAP recording")
    parser.add_argument("out", type=Path, help="the bag's folder (replaced)")
    args = parser.parse_args(argv)
    try:
        import mcap  # noqa: F401
        import rosbags  # noqa: F401

        from radio_emulator.tools.recording import RecordingError
    except ImportError as exc:
        print(
            f"rfloc-bag: error: {exc.name} is not installed: pip install 'rfloc[ros2]'",
            file=sys.stderr,
        )
        return 2
    from tqdm import tqdm

    try:
        with tqdm(unit="estimate", disable=not sys.stderr.isatty(), desc="exporting") as bar:
            counts = export(args.recording, args.out, bar.update)
    except RecordingError as exc:
        print(f"rfloc-bag: error: {exc}", file=sys.stderr)
        return 2
    print(f"bag: {args.out} ({sum(counts.values())} messages on {len(counts)} topics)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
