"""``rfloc-bag``: export a recording as a ROS 2 bag (rosbag2, MCAP storage, CDR) with standard
messages (``docs/design.md`` §6.3).

Per robot ``i`` (frame ``robot_<i>``), at each placed estimate's slot time:

* ``/robot_<i>/estimate`` -- ``geometry_msgs/msg/PoseArray`` of every robot of the estimate;
* ``/robot_<i>/mates/robot_<j>`` -- ``geometry_msgs/msg/PoseWithCovarianceStamped`` of team mate
  ``j``: the x/y covariance in place (indices 0, 1, 6, 7 of the 6×6),
  :data:`~radio_emulator.tools.ros2_messages.UNOBSERVED_VAR` on z, roll, pitch and yaw (never
  zeros: RViz mishandles them);
* ``/robot_<i>/ellipses`` -- ``visualization_msgs/msg/MarkerArray``: each mate's 1, 2 and 3-sigma
  ellipses;

and ``/truth`` (``PoseArray`` in ``world``) and one ``/tf`` (``tf2_msgs/msg/TFMessage``)
with ``world`` → ``robot_<i>`` from the scoring's least-squares alignment. Positions and
covariances are the live view's (``radio_emulator/tools/view.py``): mirror-corrected in the robot's
frame, so that the transform is a rotation. Timestamps are the run's virtual time. The topics
and messages are those of :mod:`radio_emulator.tools.ros2_messages`.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from radio_emulator.tools.ros2_cdr import Ros2Encoder
from radio_emulator.tools.ros2_messages import (
    MARKER_ARRAY,
    POSE_ARRAY,
    POSE_WITH_COVARIANCE,
    TF_MESSAGE,
    TF_TOPIC,
    TRUTH_TOPIC,
    ellipses_topic,
    estimate_topic,
    mate_topic,
    robot_frame,
)
from rfloc_agent.argtypes import replaced_dir


def export(recording: Path, out: Path, progress=None) -> dict[str, int]:
    """Write the bag of ``recording`` into the folder ``out`` (replaced); messages per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from radio_emulator.tools.recording import read_recording
    from radio_emulator.tools.view import view_of

    rec = read_recording(recording)
    build = Ros2Encoder()
    if out.exists():
        shutil.rmtree(out)
    counts: dict[str, int] = {}
    connections: dict[str, object] = {}
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:

        def write(topic: str, msgtype: str, payload: bytes, t: float) -> None:
            conn = connections.get(topic)
            if conn is None:
                conn = connections[topic] = writer.add_connection(
                    topic, msgtype, typestore=build.store
                )
            writer.write(conn, round(t * 1e9), payload)
            counts[topic] = counts.get(topic, 0) + 1

        for slot in sorted(rec.truth):
            truth = rec.truth[slot]
            write(TRUTH_TOPIC, POSE_ARRAY, build.pose_array(truth.t, "world", truth.pos_m), truth.t)
        for est in rec.estimates:
            truth = rec.truth.get(est.slot)
            view = None if truth is None else view_of(est, truth)
            if view is None:
                continue
            frame = robot_frame(est.src)
            write(
                estimate_topic(est.src),
                POSE_ARRAY,
                build.pose_array(est.t, frame, view.pos_m),
                est.t,
            )
            for rid, pos, cov in zip(view.ids, view.pos_m, view.cov_m2, strict=True):
                if rid == est.src:
                    continue
                msg = build.pose_with_covariance(est.t, frame, pos, cov)
                write(mate_topic(est.src, rid), POSE_WITH_COVARIANCE, msg, est.t)
            markers = build.ellipses(est.t, frame, view.ids, view.pos_m, view.cov_m2, est.src)
            write(ellipses_topic(est.src), MARKER_ARRAY, markers, est.t)
            tf = build.transform(est.t, frame, view.translation_m, view.yaw_rad)
            write(TF_TOPIC, TF_MESSAGE, tf, est.t)
            if progress is not None:
                progress(1)
    return counts


def main(argv: list[str] | None = None, prog: str = "rfloc-bag") -> int:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Export a recording (rfloc-record) as a ROS 2 bag (MCAP storage, CDR).",
    )
    parser.add_argument("recording", type=Path, help="the MCAP recording")
    parser.add_argument(
        "out",
        type=replaced_dir("metadata.yaml"),
        help="the bag's folder (replaced: missing, empty or an earlier bag)",
    )
    args = parser.parse_args(argv)
    try:
        import mcap  # noqa: F401
        import rosbags  # noqa: F401

        from radio_emulator.tools.recording import RecordingError
    except ImportError as exc:
        print(
            f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[ros2]'",
            file=sys.stderr,
        )
        return 2
    from tqdm import tqdm

    try:
        with tqdm(unit="estimate", disable=not sys.stderr.isatty(), desc="exporting") as bar:
            counts = export(args.recording, args.out, bar.update)
    except RecordingError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"bag: {args.out} ({sum(counts.values())} messages on {len(counts)} topics)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
