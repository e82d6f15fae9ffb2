"""``rfloc-record``: record one run of a team to an MCAP file (``docs/design.md`` §6.1).

A read-only Zenoh client of the team (the agent's connection and team options) that writes
every message it hears -- clock, rows, received frames, estimates, truth, the run's
description and liveliness tokens -- with the run's virtual time as log time
(:mod:`radio_emulator.tools.recording`), from the moment it is subscribed until the run's final
clock (and ``--linger-s`` more, for the last estimates). Start it before the agents to hear a
whole run; ``rfloc-launch --record DIR`` does so, one file per run.

Ranging exchanges are Zenoh queries between an agent and the emulator and are not heard by
other clients: a recording holds their outcome only through the rows and estimates.

Exit codes: 0 after the run's end, or on SIGINT/SIGTERM (the file is closed properly and
readable); 1 if no run was heard within ``--wait-s`` or the run went silent for ``--idle-s``
before its end; 2 for bad options.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import queue
import signal
import sys
import threading
import time

from tqdm import tqdm

from rfloc_agent.argtypes import add_log_level, non_negative_float, output_file, positive_float
from rfloc_agent.net.security import RECORDER, VIEWER
from rfloc_agent.net.transport import (
    add_read_only_client_arguments,
    configure_logging,
    open_read_only_session,
    read_only_config_factory,
    undeclared_at_exit,
)
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Clock, Estimate, MessageError, RunInfo, Truth

log = logging.getLogger("rfloc.record")

READY = "recording"
"""The start of the log line that says the recorder hears the team (the harness waits for it)."""


def build_parser(prog: str = "rfloc-record") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Record one run of a team (every message on its keys) to an MCAP file.",
    )
    parser.add_argument("out", type=output_file(), help="the MCAP file to write (overwritten)")
    parser.add_argument(
        "--wait-s",
        type=positive_float,
        default=600.0,
        help="longest wait for the run's first clock [s] (exit 1 after it)",
    )
    parser.add_argument(
        "--idle-s",
        type=positive_float,
        default=30.0,
        help="a run whose clock stops this long before its end is given up [s] (exit 1)",
    )
    parser.add_argument(
        "--linger-s",
        type=non_negative_float,
        default=1.0,
        help="how long to keep recording after the final clock, for the last estimates [s]",
    )
    parser.add_argument(
        "--no-scenes",
        dest="scenes",
        action="store_false",
        help="leave out the live view's scene channels (ellipses, truth, transforms, figures; "
        "about 0.25 ms of CPU per estimate, built off the receiving path): raw messages only",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_log_level(parser)
    add_read_only_client_arguments(parser)
    return parser


SCENE_BACKLOG = 50_000
"""Messages waiting for the scene builder at most; beyond, scenes are left out (counted)."""


class Recorder:
    """Feeds what a Zenoh session hears into a :class:`RecordingWriter` and follows the run's
    clock (thread-safe: Zenoh's callbacks call it).

    With ``scenes``, the live view's channels are built from the truth, the estimates and the
    run's description by a thread of its own, fed through a bounded queue: a message is
    recorded as soon as it is heard whatever the scenes cost, so a lockstep team that
    outruns the scene builder loses nothing (the scenes follow later; :meth:`close` waits for
    them).
    """

    def __init__(self, writer, keys: protocol.Keys, progress=None, scenes: bool = False) -> None:
        self.writer = writer
        self.view = None
        self.scenes_left_out = 0
        if scenes:  # the live view's channels, into the same file
            from radio_emulator.tools.view_cli import LiveView, SceneFeed

            self.view = LiveView(writer.context)
            self._feed = SceneFeed(self.view)
            self._scene_queue: queue.Queue = queue.Queue(SCENE_BACKLOG)
            self._scene_thread = threading.Thread(
                target=self._build_scenes, name="scenes", daemon=True
            )
            self._scene_thread.start()
        self.keys = keys
        self.progress = progress
        self.run: int | None = None
        self.slots: int | None = None
        self.last_slot = -1
        self.ended = threading.Event()
        self.started = threading.Event()
        self.heard_s = time.monotonic()
        self._infos: set[int] = set()
        self._clock_heard = False
        self._last_slot: int | None = None
        """The run's last slot (from its description)."""
        self._lock = threading.Lock()

    def on_sample(self, sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        message = self._decode(key, payload)
        if isinstance(message, Clock):
            self._follow(message.run, message.slots, message.slot, message.t, message.end, True)
        elif isinstance(message, Truth):
            self._follow(message.run, None, message.slot, message.t, False, False)
        elif isinstance(message, RunInfo):
            self._on_run_info(message)
        self.writer.write(key, payload)
        if self.view is not None and isinstance(message, Truth | Estimate):
            self._to_scenes(message)

    def _to_scenes(self, message) -> None:
        try:
            self._scene_queue.put_nowait(message)
        except queue.Full:
            with self._lock:
                self.scenes_left_out += 1
                first = self.scenes_left_out == 1
            if first:
                log.warning("the scene builder lags %d messages: scenes left out", SCENE_BACKLOG)

    def _build_scenes(self) -> None:
        feed = self._feed
        while (message := self._scene_queue.get()) is not None:
            if isinstance(message, Truth):
                feed.on_truth(message)
            elif isinstance(message, Estimate):
                feed.on_estimate(message)
            else:
                feed.on_run_info(message)

    def close(self, timeout_s: float = 60.0) -> None:
        """Wait (up to ``timeout_s``) for the scenes of what was heard to be written."""
        if self.view is not None:
            self._scene_queue.put(None)
            self._scene_thread.join(timeout_s)
            if self._scene_thread.is_alive():
                log.warning("the scene builder did not finish in %g s", timeout_s)

    def _decode(self, key: str, payload: bytes):
        """The message the recorder follows or shows, decoded once; None for the others and
        for what does not decode (recorded as it was, not followed)."""
        keys = self.keys
        try:
            if key == keys.clock:
                return protocol.decode_clock(payload)
            if key == keys.truth:
                return protocol.decode_truth(payload)
            if key == keys.run_info:
                return protocol.decode_run_info(payload)
            estimate = key.startswith(keys.prefix + "/robot/") and key.endswith("/estimate")
            if self.view is not None and estimate:
                return protocol.decode_estimate(payload)
        except MessageError:
            return None
        return None

    def on_token(self, sample) -> None:
        import zenoh

        self.writer.write_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def on_run_info(self, payload: bytes) -> None:
        """A run's description answered to the recorder's query."""
        try:
            self._on_run_info(protocol.decode_run_info(payload))
        except MessageError:
            return

    def _follow(
        self, run: int, slots: int | None, slot: int, t: float, end: bool, by_clock: bool
    ) -> None:
        """Follow the run's time: by its clock, or -- where the clock is not heard (a viewer's
        certificate under access control) -- by its truth, whose last slot ends the run."""
        with self._lock:
            if by_clock:
                self._clock_heard = True
            elif self._clock_heard:
                return
            if self.run is None:
                self.run, self.slots = run, slots or self.slots
                self.started.set()
            if run != self.run or slot <= self.last_slot:
                return
            done, self.last_slot = slot - max(self.last_slot, 0), slot
            self.heard_s = time.monotonic()
            if not by_clock and self._last_slot is not None:
                end = slot >= self._last_slot
        self.writer.advance(t)
        if self.progress is not None:
            self.progress(done)
        if end:
            self.ended.set()

    def _on_run_info(self, info: RunInfo) -> None:
        with self._lock:
            if info.run in self._infos:
                return
            self._infos.add(info.run)
            self.slots = self.slots or round(info.duration_s / info.slot_s)
            self._last_slot = round(info.duration_s / info.slot_s) - 1
        self.writer.write_run_info(info)
        if self.view is not None:
            self._to_scenes(info)


def main(argv: list[str] | None = None, prog: str = "rfloc-record") -> int:
    args = build_parser(prog).parse_args(argv)
    configure_logging(args.log_level)
    identity = certificate_of(args)
    try:
        keys = protocol.Keys.for_team(args.team, args.prefix)
        make_config = read_only_config_factory(args, identity)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    try:
        import foxglove  # noqa: F401  (the MCAP writer)

        from radio_emulator.tools.recording import RecordingWriter
    except ImportError as exc:
        print(
            f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[view]'",
            file=sys.stderr,
        )
        return 2

    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    writer = RecordingWriter(args.out, keys.prefix)
    show = not args.no_progress and sys.stderr.isatty()
    status = 0
    with contextlib.ExitStack() as done:  # the file is closed in every path, last
        done.callback(writer.close)
        session = open_read_only_session(make_config, stop, log, "recorder", args)
        if session is None:
            return 0 if stop.is_set() else 1
        done.enter_context(session)
        bar = done.enter_context(tqdm(unit="slot", disable=not show, desc="recording"))
        recorder = Recorder(writer, keys, progress=bar.update, scenes=args.scenes)
        done.callback(recorder.close)  # after the subscriptions below are undeclared
        keep = undeclared_at_exit(done)
        for k in heard_keys(keys, identity):
            keep(session.declare_subscriber(k, recorder.on_sample))
        if identity != VIEWER:
            keep(
                session.liveliness().declare_subscriber(
                    f"{keys.prefix}/alive/**", recorder.on_token, history=True
                )
            )
        for reply in session.get(keys.run_info, timeout=2.0):  # a run already going
            if reply.ok is not None:
                recorder.on_run_info(reply.ok.payload.to_bytes())
        log.info("%s %s to %s", READY, keys.prefix, args.out)
        status = _follow(recorder, bar, stop, args)
        if recorder.ended.is_set() and not stop.is_set():
            stop.wait(args.linger_s)
    counts = writer.counts
    log.info(
        "recorded %d messages on %d keys (%d slots) to %s",
        sum(counts.values()),
        len(counts),
        recorder.last_slot + 1,
        args.out,
    )
    if recorder.scenes_left_out:
        log.warning("scenes of %d messages were left out", recorder.scenes_left_out)
    return status


def certificate_of(args) -> str | None:
    """The certificate the recorder authenticates with under TLS: the folder's ``recorder``
    (it may hear everything), else -- a folder made before there were recorder certificates
    -- the ``viewer``'s, with a warning; None without TLS."""
    if args.tls_dir is None:
        return None
    if (args.tls_dir / f"{RECORDER}.pem").exists():
        return RECORDER
    log.warning(
        "no %s certificate in %s: recording as the %s (estimates, truth and the run only); "
        "rfloc certs makes one",
        RECORDER,
        args.tls_dir,
        VIEWER,
    )
    return VIEWER


def heard_keys(keys: protocol.Keys, identity: str | None) -> list[str]:
    """What the recorder subscribes to: every key of the team; with the viewer's certificate
    only what it may receive (estimates, truth, the run's description): the router denies a
    subscription wider than the rules, it does not narrow it."""
    if identity == VIEWER:
        return [keys.estimate("*"), keys.truth, keys.run_info]
    return [f"{keys.prefix}/**"]


def _follow(recorder: Recorder, bar, stop: threading.Event, args) -> int:
    """Wait for the run's first clock, then for its end; the exit status."""
    deadline = time.monotonic() + args.wait_s
    while not recorder.started.is_set():
        if stop.wait(0.1):
            return 0
        if time.monotonic() > deadline:
            log.error("no run heard on %s within %g s", recorder.keys.prefix, args.wait_s)
            return 1
    bar.total = recorder.slots
    while not recorder.ended.is_set():
        if stop.wait(0.1):
            return 0
        if time.monotonic() - recorder.heard_s > args.idle_s:
            log.error(
                "the run's clock stopped at slot %d of %s for %g s: recording ends",
                recorder.last_slot,
                recorder.slots,
                args.idle_s,
            )
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
