"""``rfloc-view``: a Foxglove live view of a team (``docs/design.md`` §6.2).

A read-only Zenoh client of the team (the agent's connection and team options; under TLS the
``viewer`` certificate) that serves a Foxglove WebSocket (foxglove-sdk; loopback by default):

* ``/robot_<id>/estimate`` (``foxglove.SceneUpdate`` in frame ``robot_<id>``): every team mate
  of robot ``<id>``'s estimate with its 1-, 2- and 3-σ ellipses and a label;
* ``/truth`` (``foxglove.SceneUpdate`` in ``world``), when the emulator publishes it;
* ``/tf`` (``foxglove.FrameTransforms``): ``world`` → ``robot_<id>`` from the least-squares
  alignment the scoring uses (:mod:`radio_emulator.tools.view`), so each robot's view is seen over
  the truth;
* ``/rfloc/figures`` (JSON): running coverage at 1/2/3 σ, mean NEES, each robot's latest error,
  estimates missing and late -- plottable.

Time: the slot's virtual time (log time, and broadcast to the app) unless the run is realtime
(its ``RunInfo`` says so), then the wall clock. The viewer only subscribes: a viewer that starts
late, stalls or leaves changes nothing in a run. ``rfloc-record`` writes the same scene
channels into a recording (:class:`SceneFeed`).

Exit codes: 0 on SIGINT/SIGTERM (or at the run's end with ``--exit-at-end``); 2 for bad options.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import queue
import signal
import sys
import threading
import time
from collections import deque

from rfloc_agent.argtypes import add_log_level
from rfloc_agent.estimator.ellipse import ellipse_axes
from rfloc_agent.net.transport import (
    add_read_only_client_arguments,
    configure_logging,
    follow_team,
    open_read_only_session,
    read_only_config_factory,
    undeclared_at_exit,
    watch_team,
)
from rfloc_agent.wire import protocol

log = logging.getLogger("rfloc.view")

READY = "foxglove live view on"
"""The start of the log line with the address to open (the harness and tests wait for it)."""
DEFAULT_PORT = 8765
TRUTH_KEPT = 256
"""Truths of recent slots kept to place estimates that arrive after the next slot's truth."""
ELLIPSE_THICKNESS_M = 0.02
SIGMA_ALPHA = {1: 0.45, 2: 0.25, 3: 0.12}
END_GRACE_S = 2.0
"""With ``--exit-at-end``: longest wait for the last slot's estimates after its truth [s]."""


def build_parser(prog: str = "rfloc-view") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog, description="Serve a Foxglove live view of a team (read-only)."
    )
    parser.add_argument("--host", default="127.0.0.1", help="WebSocket host (default loopback)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="WebSocket port (0: any)")
    parser.add_argument(
        "--exit-at-end", action="store_true", help="exit after the final clock's estimates"
    )
    add_log_level(parser)
    add_read_only_client_arguments(parser)
    return parser


def app_url(port: int, host: str = "127.0.0.1") -> str:
    """The Foxglove app's address that opens this live view."""
    return f"https://app.foxglove.dev/view?ds=foxglove-websocket&ds.url=ws://{host}:{port}"


class LiveView:
    """Turns estimates and truth into Foxglove messages on its own context's channels."""

    def __init__(self, context, warmup_s: float = 10.0) -> None:
        import foxglove
        from foxglove import channels

        from radio_emulator.tools.view import RunningFigures

        self.m = foxglove.messages
        self.context = context
        self.truth: dict[int, object] = {}
        self._order: deque[int] = deque()
        self.figures = RunningFigures(warmup_s)
        self.realtime = False
        self._scenes: dict[int, object] = {}
        self._truth_ch = channels.SceneUpdateChannel("/truth", context=context)
        self._tf_ch = channels.FrameTransformsChannel("/tf", context=context)
        self._fig_ch = foxglove.Channel(
            "/rfloc/figures",
            schema={"type": "object"},
            message_encoding="json",
            context=context,
        )
        self._channels = channels
        m = self.m
        self._level = _yaw(m, 0.0)
        self._self_size = m.Vector3(x=0.25, y=0.25, z=0.1)
        self._sigma_colour = {k: m.Color(r=0.1, g=0.4, b=0.9, a=a) for k, a in SIGMA_ALPHA.items()}

    def scene_channel(self, robot: int):
        """The channel of robot ``robot``'s scenes (advertised when first asked for: the
        run's team is asked for as soon as it is known, before its estimates)."""
        channel = self._scenes.get(robot)
        if channel is None:
            channel = self._scenes[robot] = self._channels.SceneUpdateChannel(
                f"/robot_{robot}/estimate", context=self.context
            )
        return channel

    def _time(self, t: float) -> int | None:
        return None if self.realtime else round(t * 1e9)

    def _stamp(self, t: float):
        ns = round(t * 1e9)
        return self.m.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def on_truth(self, truth) -> None:
        m = self.m
        self.truth[truth.slot] = truth
        self._order.append(truth.slot)
        while len(self._order) > TRUTH_KEPT:
            self.truth.pop(self._order.popleft(), None)
        self.figures.slot_started(truth.slot, truth.ids)
        spheres, texts = [], []
        for rid, (x, y) in zip(truth.ids, truth.pos_m, strict=True):
            pose = m.Pose(position=m.Vector3(x=float(x), y=float(y)), orientation=_yaw(m, 0.0))
            spheres.append(
                m.SpherePrimitive(pose=pose, size=m.Vector3(x=0.3, y=0.3, z=0.05), color=_grey(m))
            )
            texts.append(_label(m, pose, f"{rid}"))
        entity = m.SceneEntity(
            timestamp=self._stamp(truth.t),
            frame_id="world",
            id="truth",
            spheres=spheres,
            texts=texts,
        )
        self._truth_ch.log(m.SceneUpdate(entities=[entity]), log_time=self._time(truth.t))
        self._fig_ch.log(self.figures.as_message(truth.slot, truth.t), log_time=self._time(truth.t))

    def on_estimate(self, est) -> bool:
        """Show one estimate; False if its slot's truth is unknown (not shown)."""
        from radio_emulator.tools.view import view_of

        m = self.m
        truth = self.truth.get(est.slot)
        if truth is None:
            return False
        view = view_of(est, truth)
        if view is None:
            self.figures.alone(est)
            return True
        self.figures.add(view)
        frame = f"robot_{est.src}"
        spheres, texts = [], []
        major, minor, angle = ellipse_axes(view.cov_m2)
        for j, (rid, (x, y)) in enumerate(zip(view.ids, view.pos_m, strict=True)):
            centre = m.Vector3(x=float(x), y=float(y))
            if rid == est.src:
                pose = m.Pose(position=centre, orientation=self._level)
                spheres.append(m.SpherePrimitive(pose=pose, size=self._self_size))
                texts.append(_label(m, pose, f"{rid} (self)"))
                continue
            pose = m.Pose(position=centre, orientation=_yaw(m, float(angle[j])))
            a, b = 2 * float(major[j]), 2 * float(minor[j])  # 1-sigma axes [m]
            for k in (1, 2, 3):
                size = m.Vector3(x=max(k * a, 1e-3), y=max(k * b, 1e-3), z=ELLIPSE_THICKNESS_M)
                spheres.append(m.SpherePrimitive(pose=pose, size=size, color=self._sigma_colour[k]))
            level = m.Pose(position=centre, orientation=self._level)
            texts.append(_label(m, level, f"{rid}"))
        entity = m.SceneEntity(
            timestamp=self._stamp(est.t),
            frame_id=frame,
            id=f"{frame}/estimate",
            spheres=spheres,
            texts=texts,
            metadata=[m.KeyValuePair(key="mirrored", value=str(view.mirrored).lower())],
        )
        when = self._time(est.t)
        self.scene_channel(est.src).log(m.SceneUpdate(entities=[entity]), log_time=when)
        tx, ty = view.translation_m
        transform = m.FrameTransform(
            timestamp=self._stamp(est.t),
            parent_frame_id="world",
            child_frame_id=frame,
            translation=m.Vector3(x=float(tx), y=float(ty)),
            rotation=_yaw(m, view.yaw_rad),
        )
        self._tf_ch.log(m.FrameTransforms(transforms=[transform]), log_time=when)
        return True


class SceneFeed:
    """Feeds a :class:`LiveView` with a team's decoded messages in the order they come: an
    estimate heard before its slot's truth (another key, another thread) waits for it.

    Attributes
    ----------
    last : int or None
        The run's last slot, once its description is known.
    done : set of int
        Robots whose estimate of the last slot has been shown.
    """

    WAITING = 1024
    """Estimates kept waiting for their slot's truth (the oldest go first)."""

    def __init__(self, view: LiveView) -> None:
        self.view = view
        self.waiting: deque = deque(maxlen=self.WAITING)
        self.last: int | None = None
        self.team: tuple[int, ...] = ()
        self.done: set[int] = set()

    def on_truth(self, truth) -> None:
        self.view.on_truth(truth)
        self.team = truth.ids
        for est in [e for e in self.waiting if e.slot == truth.slot]:
            self.waiting.remove(est)
            self.on_estimate(est)

    def on_estimate(self, est) -> None:
        if not self.view.on_estimate(est):  # its slot's truth has not come yet
            self.waiting.append(est)
        elif est.slot == self.last:
            self.done.add(est.src)

    def on_run_info(self, info) -> None:
        view = self.view
        for rid in info.config.get("team", []):
            if isinstance(rid, int):
                view.scene_channel(rid)
        view.realtime = info.config.get("mode") == "realtime"
        view.figures.warmup_s = info.warmup_s
        self.last = round(info.duration_s / info.slot_s) - 1


def _yaw(m, angle: float):
    return m.Quaternion(z=math.sin(angle / 2), w=math.cos(angle / 2))


def _grey(m):
    return m.Color(r=0.5, g=0.5, b=0.5, a=0.8)


def _label(m, pose, text: str):
    return m.TextPrimitive(
        pose=pose,
        billboard=True,
        font_size=14.0,
        scale_invariant=True,
        text=text,
        color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
    )


def main(argv: list[str] | None = None, prog: str = "rfloc-view") -> int:
    args = build_parser(prog).parse_args(argv)
    configure_logging(args.log_level)
    try:
        keys = protocol.Keys.for_team(args.team, args.prefix)
        make_config = read_only_config_factory(args)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    try:
        import foxglove
    except ImportError:
        print(
            f"{prog}: error: foxglove-sdk is not installed: pip install 'rfloc[view]'",
            file=sys.stderr,
        )
        return 2
    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    events: queue.SimpleQueue = queue.SimpleQueue()

    def on_signal(*_) -> None:
        stop.set()
        events.put(None)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    context = foxglove.Context()
    try:
        server = foxglove.start_server(
            name="rfloc",
            host=args.host,
            port=args.port,
            capabilities=[foxglove.Capability.Time],
            context=context,
        )
    except Exception as exc:  # foxglove raises its own error type for a port in use
        print(f"{prog}: error: cannot serve on {args.host}:{args.port}: {exc}")
        return 2
    view = LiveView(context)
    # served from now on; the team's router may come later (it is retried)
    log.info("%s ws://%s:%d  open %s", READY, args.host, server.port, app_url(server.port))
    with contextlib.ExitStack() as done:  # the server stops in every path
        done.callback(server.stop)
        session = open_read_only_session(make_config, stop, log, "viewer", args)
        if session is None:
            return 0 if stop.is_set() else 1
        done.enter_context(session)
        keep = undeclared_at_exit(done)
        ask_run_info = watch_team(session, keys, events.put, keep)

        follow_team(_ViewWatcher(view, server), events, stop, ask_run_info, log, args.exit_at_end)
    return 0


class _ViewWatcher:
    """Follows a team (:func:`follow_team`) into a :class:`SceneFeed` and the server's clock
    (virtual time in lockstep); finished once every robot's estimate of the run's last slot
    has been shown, or :data:`END_GRACE_S` after that slot's truth."""

    def __init__(self, view: LiveView, server) -> None:
        self.view = view
        self.server = server
        self.feed = SceneFeed(view)
        self.end_by: float | None = None

    def knows_run(self) -> bool:
        return self.feed.last is not None

    def on_truth(self, truth) -> None:
        self.feed.on_truth(truth)
        if not self.view.realtime:
            self.server.broadcast_time(round(truth.t * 1e9))
        if self.feed.last is not None and truth.slot == self.feed.last:
            self.end_by = time.monotonic() + END_GRACE_S

    def on_estimate(self, est) -> None:
        self.feed.on_estimate(est)

    def on_run_info(self, info) -> None:
        self.feed.on_run_info(info)

    def tick(self, now_s: float) -> None:
        pass

    def finished(self, now_s: float) -> bool:
        feed = self.feed
        return self.end_by is not None and (set(feed.team) <= feed.done or now_s > self.end_by)


if __name__ == "__main__":
    sys.exit(main())
