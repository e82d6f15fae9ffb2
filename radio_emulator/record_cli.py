"""``rfloc-record``: record one run of a team to an MCAP file (``docs/design.md`` §6.1).

A read-only Zenoh client of the team (the agent's connection and team options) that writes
every message it hears -- clock, rows, received frames, estimates, truth, the run's
description and liveliness tokens -- with the run's virtual time as log time
(:mod:`radio_emulator.recording`), from the moment it is subscribed until the run's final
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
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from rfloc_agent import protocol
from rfloc_agent.messages import MessageError
from rfloc_agent.transport import (
    DEFAULT_ENDPOINT,
    add_team_arguments,
    add_zenoh_arguments,
    configure_logging,
    open_session,
    zenoh_config,
)

CONNECT_TIMEOUT_S = 60.0
"""Default longest wait for the team's router [s]."""
log = logging.getLogger("rfloc.record")

READY = "recording"
"""The start of the log line that says the recorder hears the team (the harness waits for it)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rfloc-record",
        description="Record one run of a team (every message on its keys) to an MCAP file.",
    )
    parser.add_argument("out", type=Path, help="the MCAP file to write (overwritten)")
    parser.add_argument(
        "--wait-s",
        type=float,
        default=600.0,
        help="longest wait for the run's first clock [s] (exit 1 after it)",
    )
    parser.add_argument(
        "--idle-s",
        type=float,
        default=30.0,
        help="a run whose clock stops this long before its end is given up [s] (exit 1)",
    )
    parser.add_argument(
        "--linger-s",
        type=float,
        default=1.0,
        help="how long to keep recording after the final clock, for the last estimates [s]",
    )
    parser.add_argument(
        "--scenes",
        action="store_true",
        help="add the live view's scene channels (ellipses, truth, transforms, figures); they "
        "cost about 1 ms of CPU per estimate, so a lockstep team outruns the recorder",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--connect-timeout-s",
        type=float,
        default=CONNECT_TIMEOUT_S,
        help="give up (exit 1) if the team's router is not reachable within this long [s]; "
        "0: wait for ever",
    )
    parser.add_argument(
        "--log-level", default="info", choices=("debug", "info", "warning", "error")
    )
    add_team_arguments(parser)
    add_zenoh_arguments(parser, default_mode="client")
    return parser


class Recorder:
    """Feeds what a Zenoh session hears into a :class:`RecordingWriter` and follows the run's
    clock (thread-safe: Zenoh's callbacks call it)."""

    def __init__(self, writer, keys: protocol.Keys, progress=None, scenes: bool = False) -> None:
        self.writer = writer
        self.view = None
        if scenes:  # the live view's channels, into the same file
            from radio_emulator.view_cli import LiveView

            self.view = LiveView(writer.context)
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
        self._scene_lock = threading.Lock()
        self._last_slot: int | None = None
        """The run's last slot (from its description)."""
        self._lock = threading.Lock()

    def on_sample(self, sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        if key == self.keys.clock:
            self._on_clock(payload)
        elif key == self.keys.truth:
            self._on_truth(payload)
        elif key == self.keys.run_info:
            self._on_run_info(payload)
        self.writer.write(key, payload)
        if self.view is not None:
            self._scene(key, payload)

    def _scene(self, key: str, payload: bytes) -> None:
        """Feed the live view's scenes (an estimate whose slot's truth has not come yet, from
        another subscriber's thread, is not shown)."""
        with self._scene_lock:
            self._scene_locked(key, payload)

    def _scene_locked(self, key: str, payload: bytes) -> None:
        try:
            if key == self.keys.truth:
                self.view.on_truth(protocol.decode_truth(payload))
            elif key.startswith(self.keys.prefix + "/robot/") and key.endswith("/estimate"):
                self.view.on_estimate(protocol.decode_estimate(payload))
        except MessageError:
            return

    def on_token(self, sample) -> None:
        import zenoh

        self.writer.write_token(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    def _on_clock(self, payload: bytes) -> None:
        try:
            clock = protocol.decode_clock(payload)
        except MessageError:
            return  # recorded as it was; not followed
        with self._lock:
            self._clock_heard = True
            if self.run is None:
                self.run, self.slots = clock.run, clock.slots
                self.started.set()
            if clock.run != self.run or clock.slot <= self.last_slot:
                return
            done, self.last_slot = clock.slot - max(self.last_slot, 0), clock.slot
            self.heard_s = time.monotonic()
        self.writer.advance(clock.t)
        if self.progress is not None:
            self.progress(done)
        if clock.end:
            self.ended.set()

    def _on_truth(self, payload: bytes) -> None:
        """The truth keeps the time where the clock is not heard (a viewer's certificate under
        access control): its slot's time, and the run's end at its last slot."""
        try:
            truth = protocol.decode_truth(payload)
        except MessageError:
            return
        with self._lock:
            if self._clock_heard or (self.run is not None and truth.run != self.run):
                return
            if self.run is None:
                self.run = truth.run
                self.started.set()
            self.heard_s = time.monotonic()
            done = truth.slot - max(self.last_slot, 0)
            self.last_slot = max(self.last_slot, truth.slot)
            last = self._last_slot
        self.writer.advance(truth.t)
        if self.progress is not None and done > 0:
            self.progress(done)
        if last is not None and truth.slot >= last:
            self.ended.set()

    def _on_run_info(self, payload: bytes) -> None:
        try:
            info = protocol.decode_run_info(payload)
        except MessageError:
            return
        with self._lock:
            if info.run in self._infos:
                return
            self._infos.add(info.run)
            self.slots = self.slots or round(info.duration_s / info.slot_s)
            self._last_slot = round(info.duration_s / info.slot_s) - 1
        self.writer.write_run_info(info)
        if self.view is not None:
            self.view.figures.warmup_s = info.warmup_s
            for rid in info.config.get("team", []):
                if isinstance(rid, int):
                    self.view.scene_channel(rid)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.log_level)
    try:
        keys = protocol.Keys.for_team(args.team, args.prefix)

        def make_config():
            config = zenoh_config(
                args, default_mode="client", default_listen=[], default_connect=[DEFAULT_ENDPOINT]
            )
            if args.tls_dir is not None:
                from rfloc_agent.security import VIEWER, apply_client_tls

                apply_client_tls(config, args.tls_dir, VIEWER)
            return config

        make_config()
    except ValueError as exc:
        print(f"rfloc-record: error: {exc}", file=sys.stderr)
        return 2
    try:
        import foxglove  # noqa: F401  (the MCAP writer)

        from radio_emulator.recording import RecordingWriter
    except ImportError as exc:
        print(
            f"rfloc-record: error: {exc.name} is not installed: pip install 'rfloc[view]'",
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
    try:
        session = open_session(
            make_config, stop, log, "recorder", timeout_s=args.connect_timeout_s or None
        )
        if session is None:
            if stop.is_set():
                return 0
            endpoints = ", ".join(args.connect) or DEFAULT_ENDPOINT
            log.error(
                "no team's router reachable at %s within %g s", endpoints, args.connect_timeout_s
            )
            return 1
        with session, tqdm(unit="slot", disable=not show, desc="recording") as bar:
            recorder = Recorder(writer, keys, progress=bar.update, scenes=args.scenes)
            subs = [
                session.declare_subscriber(k, recorder.on_sample) for k in heard_keys(keys, args)
            ]
            if args.tls_dir is None:
                subs.append(
                    session.liveliness().declare_subscriber(
                        f"{keys.prefix}/alive/**", recorder.on_token, history=True
                    )
                )
            for reply in session.get(keys.run_info, timeout=2.0):  # a run already going
                if reply.ok is not None:
                    recorder._on_run_info(reply.ok.payload.to_bytes())
            log.info("%s %s to %s", READY, keys.prefix, args.out)
            status = _follow(recorder, bar, stop, args)
            if recorder.ended.is_set() and not stop.is_set():
                stop.wait(args.linger_s)
            for s in subs:
                s.undeclare()
    finally:
        writer.close()
    counts = writer.counts
    log.info(
        "recorded %d messages on %d keys (%d slots) to %s",
        sum(counts.values()),
        len(counts),
        recorder.last_slot + 1,
        args.out,
    )
    return status


def heard_keys(keys: protocol.Keys, args) -> list[str]:
    """What the recorder subscribes to: every key of the team; under TLS only what the viewer
    certificate may receive (estimates, truth, the run's description): the router denies a
    subscription wider than the rules, it does not narrow it."""
    if args.tls_dir is not None:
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
