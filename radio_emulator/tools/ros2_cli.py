"""``rfloc ros2``: the team as ROS 2 topics over Zenoh, in the format of ``rmw_zenoh``, from pure
Python (``docs/design.md`` §6.3). No ROS installation is needed: a ROS 2 computer on
``rmw_zenoh`` whose router reaches this process sees the node and its topics.

A read-only client of the team (the viewer's options; under TLS its own ``ros2`` certificate,
made by ``rfloc certs``, with the viewer's rights: it may hear the team and put nothing there)
that turns every estimate and truth into ROS 2 samples (:mod:`radio_emulator.tools.ros2_face`)
and puts them, with the node's and publishers' liveliness tokens, on a session of its own to a
ROS 2 side router (``--ros2-connect``: ``rmw_zenohd`` or a ``zenohd``) or, without it, on the
team's session. It only subscribes to the team, as the viewer does (the team's router drops
what a slow viewer cannot take): a face that stalls or leaves changes nothing in a run. Its
publishers are reliable and keep all (``BLOCK``): a ROS 2 subscriber gets every sample, and a
slow one holds up the face alone, whose intake then keeps the latest
:data:`INTAKE` messages of the team (the older ones dropped and counted). Give the ROS 2 side
a router of its own: a blocked sample on the team's router would wait there too. Time stamps
are the run's virtual time in lockstep and the wall clock in realtime (the run's description
says which).

Exit codes: 0 on SIGINT/SIGTERM (or at the run's end with ``--exit-at-end``); 2 for bad options;
1 when the team's router cannot be reached.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import queue
import signal
import sys
import threading
import time

from rfloc_agent.argtypes import add_log_level
from rfloc_agent.net.transport import (
    add_read_only_client_arguments,
    configure_logging,
    follow_team,
    open_read_only_session,
    read_only_config_factory,
    undeclared_at_exit,
    watch_team,
    zenoh_endpoint,
)
from rfloc_agent.wire import protocol

log = logging.getLogger("rfloc.ros2")

READY = "ROS 2 face publishing"
"""The start of the log line once the node is announced (tests wait for it)."""
ANNOUNCED = "ROS 2 topics announced"
"""The start of the log line once the team's topics are announced (from the run's
description)."""
CPU = "CPU time"
"""In the last log line: the face's CPU time since it announced its node, over the wall time
(its running cost, start-up aside), and the CPU time its start-up took."""
DIAGNOSTICS_EVERY_S = 1.0
END_GRACE_S = 2.0
INTAKE = 20_000
"""The team's messages the face keeps waiting to be published, at most (about a minute of a
5-robot team's estimates and truth); beyond, the oldest are dropped and counted."""


class _Intake:
    """The team's messages waiting to be published: bounded, the oldest dropped first; filled
    from Zenoh's threads without blocking them. A ``queue.SimpleQueue`` underneath, whose put
    and blocking get are C code: the loop wakes for each message without Python-level locks."""

    def __init__(self, size: int = INTAKE) -> None:
        self._items: queue.SimpleQueue = queue.SimpleQueue()
        self._size = size
        self.dropped = 0

    def put(self, item) -> None:
        if self._items.qsize() >= self._size:
            try:
                self._items.get_nowait()
                self.dropped += 1
            except queue.Empty:
                pass
        self._items.put(item)

    def get(self, timeout: float):
        """The oldest item; raises queue.Empty when none comes within ``timeout`` [s]."""
        return self._items.get(timeout=timeout)

    def empty(self) -> bool:
        return self._items.empty()


def build_parser(prog: str = "rfloc ros2") -> argparse.ArgumentParser:
    from radio_emulator.tools.rmw_zenoh import DISTROS

    parser = argparse.ArgumentParser(
        prog=prog,
        description="Publish a team's estimates, truth, /tf and health as ROS 2 topics "
        "(rmw_zenoh's format; read-only to the team).",
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
        help="ROS_DOMAIN_ID of the topics (default: $ROS_DOMAIN_ID, else 0)",
    )
    parser.add_argument(
        "--ros-namespace", default="/", help="the ROS 2 node's namespace (default /)"
    )
    parser.add_argument("--node-name", default="rfloc", help="the ROS 2 node's name")
    parser.add_argument(
        "--ros-format",
        choices=DISTROS,
        default="jazzy",
        help="rmw_zenoh's format: jazzy (and later; type hashes in the keys) or humble "
        "(TypeHashNotSupported)",
    )
    parser.add_argument(
        "--ros2-connect",
        type=zenoh_endpoint,
        metavar="ENDPOINT",
        help="publish on a session of its own to this ROS 2 side router (e.g. rmw_zenohd's "
        "tcp/127.0.0.1:7447); default: on the team's session",
    )
    parser.add_argument(
        "--exit-at-end", action="store_true", help="exit after the run's last estimates"
    )
    add_log_level(parser)
    add_read_only_client_arguments(parser)
    return parser


def ros2_side_config(endpoint: str):
    """The Zenoh config of the ROS 2 side session: a client of ``endpoint``, no scouting."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", f'["{endpoint}"]')
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def main(argv: list[str] | None = None, prog: str = "rfloc ros2") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    try:
        from radio_emulator.tools.ros2_face import Ros2Face
    except ImportError as exc:
        print(f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[ros2]'")
        return 2
    if args.tls_dir is not None and args.ros2_connect is None:
        parser.error(
            "with --tls-dir the face publishes on a ROS 2 side router of its own: give "
            "--ros2-connect (its certificate may only hear the team)"
        )
    try:
        from rfloc_agent.net.security import ROS2

        keys = protocol.Keys.for_team(args.team, args.prefix)
        make_config = read_only_config_factory(args, identity=ROS2)
        Ros2Face("0", args.domain_id, args.ros_namespace, args.node_name, args.ros_format)
        if args.ros2_connect is not None:
            ros2_side_config(args.ros2_connect)
    except Exception as exc:  # bad options: zenoh raises its own error types
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    events = _Intake()

    def on_signal(*_) -> None:
        stop.set()
        events.put(None)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    with contextlib.ExitStack() as done:
        team = open_read_only_session(make_config, stop, log, "ROS 2 face", args)
        if team is None:
            return 0 if stop.is_set() else 1
        done.enter_context(team)
        keep = undeclared_at_exit(done)
        ros2 = team
        if args.ros2_connect is not None:
            ros2 = done.enter_context(zenoh.open(ros2_side_config(args.ros2_connect)))
        face = Ros2Face(
            str(ros2.info.zid()),
            args.domain_id,
            args.ros_namespace,
            args.node_name,
            args.ros_format,
        )
        shell = _Shell(face, ros2, keep)
        shell.announce()
        ask_run_info = watch_team(team, keys, events.put, keep)
        log.info(
            "%s as node %s%s on domain %d (%s format)",
            READY,
            args.ros_namespace.rstrip("/") + "/",
            args.node_name,
            args.domain_id,
            args.ros_format,
        )

        ready_cpu_s, ready_wall_s = time.process_time(), time.monotonic()
        follow_team(shell, events, stop, ask_run_info, log, args.exit_at_end)
        cpu_s, wall_s = time.process_time() - ready_cpu_s, time.monotonic() - ready_wall_s
        log.info(
            "published %d samples on %d topics; %d messages of the team dropped unpublished; "
            "%s %.2f s over %.1f s since ready (%.1f %% of a core; start-up took %.2f s)",
            face.stats.published,
            face.stats.topics,
            events.dropped,
            CPU,
            cpu_s,
            wall_s,
            100 * cpu_s / max(wall_s, 1e-9),
            ready_cpu_s,
        )
    return 0


class _Shell:
    """Puts a face's samples on a Zenoh session (a publisher per key, the tokens declared),
    fed by :func:`follow_team`: the team's messages, the diagnostics every
    :data:`DIAGNOSTICS_EVERY_S`."""

    def __init__(self, face, session, keep) -> None:
        self.face = face
        self.session = session
        self.keep = keep
        self.publishers: dict[str, object] = {}
        self.realtime = False
        self.last_slot: int | None = None
        self.latest_t = 0.0
        self.next_health = time.monotonic() + DIAGNOSTICS_EVERY_S
        self.end_by: float | None = None

    def announce(self) -> None:
        tokens = self.face.take_new_tokens()
        if tokens:
            liveliness = self.session.liveliness()
            for token in tokens:
                self.keep(liveliness.declare_token(token))

    def put(self, publications) -> None:
        for p in publications:
            pub = self.publishers.get(p.key)
            if pub is None:
                import zenoh

                pub = self.publishers[p.key] = self.keep(
                    self.session.declare_publisher(
                        p.key,
                        congestion_control=zenoh.CongestionControl.BLOCK,
                        reliability=zenoh.Reliability.RELIABLE,
                    )
                )
            pub.put(p.payload, attachment=p.attachment)
        self.announce()

    def now_ns(self, t: float) -> int:
        """The samples' source time: the run's time in lockstep, the wall clock in realtime."""
        return time.time_ns() if self.realtime else round(t * 1e9)

    # ------------------------------------------------------------- TeamWatcher (follow_team)
    def knows_run(self) -> bool:
        return self.last_slot is not None

    def on_truth(self, truth) -> None:
        self.latest_t = truth.t
        self.put(self.face.on_truth(truth, self.now_ns(truth.t)))
        if self.last_slot is not None and truth.slot >= self.last_slot:
            self.end_by = time.monotonic() + END_GRACE_S

    def on_estimate(self, est) -> None:
        self.put(self.face.on_estimate(est, self.now_ns(est.t)))

    def on_run_info(self, info) -> None:
        face = self.face
        team = tuple(r for r in info.config.get("team", []) if isinstance(r, int))
        if team and self.last_slot is None:
            face.on_team(team)
            self.announce()
            log.info("%s: %d, for robots %s", ANNOUNCED, face.stats.topics, team)
        self.realtime = info.config.get("mode") == "realtime"
        if self.realtime:
            face.stamp_offset_s = time.time() - self.latest_t
        self.last_slot = round(info.duration_s / info.slot_s) - 1

    def tick(self, now_s: float) -> None:
        if now_s >= self.next_health:
            self.next_health = now_s + DIAGNOSTICS_EVERY_S
            self.put([self.face.diagnostics(self.now_ns(self.latest_t))])

    def finished(self, now_s: float) -> bool:
        """The run has ended (:data:`END_GRACE_S` after its last slot's truth)."""
        return self.end_by is not None and now_s > self.end_by


if __name__ == "__main__":
    sys.exit(main())
