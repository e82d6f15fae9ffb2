"""Zenoh session configuration and the small pieces every process shares at its edge.

Only the runtimes import this module (and ``zenoh``); the estimation core never does.

Defaults are safe for one machine: multicast and gossip scouting off, explicit loopback
endpoints, shared memory off (:data:`SHARED_MEMORY`). A LAN deployment passes ``--connect
tcp/<emulator-ip>:7447`` or a config file from ``deploy/`` (which is the only way to turn
multicast scouting on).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, TypeVar

T = TypeVar("T")

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"

LEAN_RUNTIME = "(rx: (handover: app), acc: (handover: app), app: (worker_threads: 1))"
"""Zenoh's thread pools for rfloc's processes (the ``ZENOH_RUNTIME`` syntax, RON): the receive
and accept work runs on the single application worker instead of three pools of their own.
Each process handles a few small messages per 50 ms slot, so the threads mostly hand work to
each other; with fewer of them, lockstep runs 13-19 % faster on 2 cores (A/B, 6 runs each:
median 22.3x -> 25.1x) and no latency is lost."""


SHARED_MEMORY = False
"""Zenoh's shared-memory transport, off in every rfloc config (``docs/design.md`` §1). Zenoh
1.x turns it on by default and sets it up lazily, in the put of the first message over 3 KB:
at n = 20 an estimate passes that size about 16 s into a run, and then every process on
the machine maps a 16 MB pool and starts two watchdog threads in the same second. On
2 cores that second of set-up made ~190 of 24000 estimates late (slots 316-324, every run).
rfloc's messages are a few KB and robots sit on different computers, so it saves nothing."""


def use_lean_runtime() -> None:
    """Use :data:`LEAN_RUNTIME` unless ``ZENOH_RUNTIME`` is already set (the user's choice
    wins). Call before the first Zenoh session is opened: Zenoh reads it once.

    Not for the emulator's router in realtime: there, with one worker for every link, one
    robot whose Wi-Fi died stalled the router -- and every other robot's clock and estimates
    -- for about 10 s (p99 latency 9.6 s in the netns LAN test); with Zenoh's own pools the
    others stay within a slot."""
    os.environ.setdefault("ZENOH_RUNTIME", LEAN_RUNTIME)


def freeze_startup_heap() -> None:
    """Exempt everything allocated so far from Python's cyclic garbage collector.

    Call once a process is ready to go live (modules imported, compiled kernels loaded). The
    start-up heap of numpy, scipy and numba is hundreds of thousands of long-lived objects;
    left in the collector's oldest generation, every full collection walks them again and
    stalls the process for 40-90 ms, more than a TDMA slot. Frozen, they are never scanned;
    garbage made afterwards is collected as usual.
    """
    gc.collect()
    gc.freeze()


def congestion_control(lockstep: bool):
    """What a put does when a link's queue is full (``docs/design.md`` §1), for every key:

    * **lockstep**: ``BLOCK`` -- nothing is lost, so a lockstep run reproduces the simulator;
      a link that stays blocked for Zenoh's ``wait_before_close`` (5 s) is closed.
    * **realtime**: ``DROP`` -- a robot whose link stalls or dies (Wi-Fi), or a slow viewer,
      loses its own messages after Zenoh's ``wait_before_drop`` (1 ms) and holds up no one
      else's clock, frames or estimates; a late message in realtime is worth little anyway.
    """
    import zenoh

    return zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP


def spare_the_team_from_viewers(config, keys) -> None:
    """Router QoS (``docs/design.md`` §1): what the router forwards of the estimates and the
    truth -- the keys viewers and recorders subscribe to, and no agent does -- is ``DROP`` in
    every mode, so a viewer that stalls loses its own copies after ``wait_before_drop`` and
    never holds up the team. The emulator's own subscribers are in its process (no link) and
    still get every estimate; the agents' puts into the router keep their pacing's rule.

    Parameters
    ----------
    config : zenoh.Config
        The router's configuration; rules already under ``qos/network`` are kept.
    keys : rfloc_agent.wire.protocol.Keys
        The team's keys.
    """
    rules = json.loads(config.get_json("qos/network") or "[]")
    rules.append(
        {
            "id": "viewers-never-hold-up-the-team",
            "messages": ["put"],
            "flows": ["egress"],
            "key_exprs": [keys.estimate("*"), keys.truth],
            "overwrite": {"congestion_control": "drop"},
        }
    )
    config.insert_json5("qos/network", json.dumps(rules))


def direct(callback):
    """A Zenoh callback that runs ``callback`` on Zenoh's receiving thread.

    By default zenoh-python runs each subscriber's callback on a thread of its own, so a
    message could overtake one received just before it on another key; run on the receiving
    thread (``indirect=False``), callbacks that only queue keep the link's FIFO order across
    keys (docs/design.md §2). Keep ``callback`` tiny: it holds up the link.
    """
    from zenoh.handlers import Callback

    return Callback(callback, indirect=False)


ENDPOINT_PROTOCOLS = (
    "tcp",
    "udp",
    "tls",
    "quic",
    "ws",
    "unixsock-stream",
    "unixpipe",
    "serial",
    "vsock",
)
"""Zenoh's link protocols an endpoint may name (``<protocol>/<address>``)."""
_HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def zenoh_endpoint(text: str) -> str:
    """An endpoint option's value checked as Zenoh's ``<protocol>/<address>[?…][#…]``, with a
    ``host:port`` address for the IP protocols (``[v6]:port`` for IPv6); raises
    ``argparse.ArgumentTypeError`` naming what is wrong, so that a bad endpoint is one line and
    exit status 2 before any work (under systemd, a restart loop otherwise)."""
    example = "e.g. tcp/192.168.1.10:7447"
    protocol, slash, address = text.partition("/")
    if not slash or protocol not in ENDPOINT_PROTOCOLS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a Zenoh endpoint: expected <protocol>/<address> with a protocol "
            f"of {', '.join(ENDPOINT_PROTOCOLS)}, {example}"
        )
    address = address.split("?", 1)[0].split("#", 1)[0]
    if protocol in _HOST_PORT_PROTOCOLS:
        host, colon, port = address.rpartition(":")
        if not colon or not host or not port.isdigit() or not int(port) < 65536:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a Zenoh endpoint: {protocol}/ takes <host>:<port> with a port "
                f"of 0 to 65535 (0: any free one), {example}"
            )
    elif not address:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh endpoint: no address")
    return text


def add_zenoh_arguments(
    parser: argparse.ArgumentParser, *, default_mode: str, mode_flag: str = "--mode"
) -> None:
    """The usual Zenoh options: ``--zenoh-config``, ``--mode`` (or ``mode_flag``, where
    ``--mode`` means something else), ``--connect``, ``--listen``, ``--namespace``."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 config file (the options below override it)",
    )
    g.add_argument(
        mode_flag,
        dest="zenoh_mode",
        choices=("client", "peer", "router"),
        default=None,
        help=f"session mode (default {default_mode}, or the config file's)",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        type=zenoh_endpoint,
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        type=zenoh_endpoint,
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--namespace",
        default=None,
        help="Zenoh namespace that isolates this team on a shared network",
    )
    g.add_argument(
        "--lease-s",
        type=float,
        default=None,
        help="transport lease [s]: how fast a vanished peer is noticed",
    )
    g.add_argument(
        "--tls-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="mutual TLS with the team's certificates in DIR (made by rfloc certs); default "
        "endpoints become tls/",
    )


def add_team_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("team")
    g.add_argument("--team", default="default", help="team name: keys live under rfloc/<team>")
    g.add_argument("--prefix", default=None, help="key prefix (overrides rfloc/<team>)")


def zenoh_config(
    args: argparse.Namespace,
    *,
    default_mode: str,
    default_listen: list[str],
    default_connect: list[str],
):
    """Build a ``zenoh.Config`` from the parsed options."""
    import zenoh

    if getattr(args, "tls_dir", None) is not None:
        default_listen = [_tls(e) for e in default_listen]
        default_connect = [_tls(e) for e in default_connect]
    if args.zenoh_config is not None:
        try:
            config = zenoh.Config.from_file(str(args.zenoh_config))
        except Exception as exc:  # zenoh raises its own error type
            raise ValueError(f"{args.zenoh_config}: cannot load Zenoh config: {exc}") from None
        mode = args.zenoh_mode
    else:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
        config.insert_json5("transport/shared_memory/enabled", json.dumps(SHARED_MEMORY))
        mode = args.zenoh_mode or default_mode
        if not args.listen and not default_listen:
            config.insert_json5("listen/endpoints", "[]")
    if mode is not None:
        config.insert_json5("mode", json.dumps(mode))
    listen = args.listen or (default_listen if args.zenoh_config is None else [])
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    connect = args.connect or (default_connect if args.zenoh_config is None else [])
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
        # Start in any order: open() waits up to a second for the router and is retried by
        # open_session(); once connected, the session reconnects by itself.
        config.insert_json5("connect/timeout_ms", "1000")
        config.insert_json5(
            "connect/retry",
            '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}',
        )
    if args.namespace:
        config.insert_json5("namespace", json.dumps(args.namespace))
    if args.lease_s is not None:
        if not args.lease_s > 0:
            raise ValueError(f"--lease-s must be > 0, got {args.lease_s}")
        config.insert_json5("transport/link/tx/lease", str(int(args.lease_s * 1000)))
    return config


def _tls(endpoint: str) -> str:
    return "tls/" + endpoint.removeprefix("tcp/")


def client_config(connect: list[str], tls_dir: Path | None = None, name: str | None = None):
    """The ``zenoh.Config`` of a plain client of a team (a viewer, a test's listener): the
    defaults of :func:`zenoh_config` (scouting off) connecting to ``connect``; with
    ``tls_dir``, authenticated as ``name`` (a certificate of that folder)."""
    args = argparse.Namespace(
        zenoh_config=None, zenoh_mode=None, connect=connect, listen=[], namespace=None, lease_s=None
    )
    config = zenoh_config(args, default_mode="client", default_listen=[], default_connect=[])
    if tls_dir is not None:
        from rfloc_agent.net.security import VIEWER, apply_client_tls

        apply_client_tls(config, tls_dir, name or VIEWER)
    return config


READ_ONLY_CONNECT_TIMEOUT_S = 60.0
"""Default longest wait of a read-only client (viewer, recorder) for the team's router [s]."""


def add_read_only_client_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of a read-only client of a team (``rfloc-view``, ``rfloc-record``): the
    agent's team and Zenoh options (client mode) and ``--connect-timeout-s``."""
    parser.add_argument(
        "--connect-timeout-s",
        type=float,
        default=READ_ONLY_CONNECT_TIMEOUT_S,
        help="give up (exit 1) if the team's router is not reachable within this long [s]; "
        "0: wait for ever",
    )
    add_team_arguments(parser)
    add_zenoh_arguments(parser, default_mode="client")


def read_only_config_factory(args: argparse.Namespace, identity: str | None = None):
    """The Zenoh config factory of a read-only client (under TLS, the certificate
    ``identity`` of the team's folder, by default the ``viewer``'s), tried once now so that
    bad options raise ValueError at start-up."""

    def make_config():
        config = zenoh_config(
            args, default_mode="client", default_listen=[], default_connect=[DEFAULT_ENDPOINT]
        )
        if args.tls_dir is not None:
            from rfloc_agent.net.security import VIEWER, apply_client_tls

            apply_client_tls(config, args.tls_dir, identity or VIEWER)
        return config

    make_config()
    return make_config


def open_read_only_session(make_config, stop, log: logging.Logger, what: str, args):
    """The read-only client's session, or None: stopped (``stop`` is set), or the router not
    reachable within ``--connect-timeout-s`` (an error is logged)."""
    session = open_session(make_config, stop, log, what, timeout_s=args.connect_timeout_s or None)
    if session is None and not stop.is_set():
        endpoints = ", ".join(args.connect) or DEFAULT_ENDPOINT
        log.error("no team's router reachable at %s within %g s", endpoints, args.connect_timeout_s)
    return session


RUN_INFO_EVERY_S = 1.0
"""How often a read-only client asks for the run's description until it has it [s]."""
RUN_INFO_TIMEOUT_S = 2.0
"""How long one such question waits for its answer [s]."""


def watch_team(session, keys, put: Callable[[tuple[str, object]], None], keep):
    """Subscribe a read-only client to what it watches of a team -- the truth, every
    estimate and the run's description -- each sample handed to ``put`` as ``(kind,
    sample)`` (``truth``, ``estimate``, ``run``), every subscriber registered with ``keep``
    (:func:`undeclared_at_exit`). Returns the function that asks for the run's description
    (its answer comes to ``put`` as a ``run`` sample)."""
    keep(session.declare_subscriber(keys.truth, lambda s: put(("truth", s))))
    keep(session.declare_subscriber(keys.estimate("*"), lambda s: put(("estimate", s))))
    keep(session.declare_subscriber(keys.run_info, lambda s: put(("run", s))))

    def ask_run_info() -> None:
        def on_reply(reply) -> None:
            if reply.ok is not None:
                put(("run", reply.ok))

        session.get(keys.run_info, on_reply, timeout=RUN_INFO_TIMEOUT_S)

    return ask_run_info


class TeamWatcher(Protocol):
    """What a read-only client does with a team's decoded messages (:func:`follow_team`)."""

    def knows_run(self) -> bool:
        """Whether the run's description has come (until then it is asked for)."""
        ...

    def on_truth(self, truth) -> None: ...

    def on_estimate(self, est) -> None: ...

    def on_run_info(self, info) -> None: ...

    def tick(self, now_s: float) -> None:
        """Called on every turn of the loop, at least every ``poll_s``, with the monotonic
        clock [s]: the watcher's periodic work."""
        ...

    def finished(self, now_s: float) -> bool:
        """Whether the run's end has been handled (asked with ``exit_at_end`` only)."""
        ...


def follow_team(
    watcher: TeamWatcher,
    events,
    stop,
    ask_run_info: Callable[[], None],
    log: logging.Logger,
    exit_at_end: bool = False,
    poll_s: float = 0.1,
) -> None:
    """Hand a team's messages to ``watcher`` until ``stop`` is set, a None event comes, or
    (with ``exit_at_end``) the watcher has finished and no event waits.

    ``events`` holds the ``(kind, sample)`` pairs of :func:`watch_team` (a queue whose
    ``get(timeout=)`` raises ``queue.Empty``, with ``empty()``); each is decoded and handed to
    the watcher, a malformed one dropped (logged at debug). The run's description is asked
    for every :data:`RUN_INFO_EVERY_S` until it is known (the emulator may not be up yet).
    """
    import queue

    from rfloc_agent.wire import protocol
    from rfloc_agent.wire.messages import MessageError

    decode = {
        "truth": (protocol.decode_truth, watcher.on_truth),
        "estimate": (protocol.decode_estimate, watcher.on_estimate),
        "run": (protocol.decode_run_info, watcher.on_run_info),
    }
    asked = -math.inf
    while not stop.is_set():
        now = time.monotonic()
        if not watcher.knows_run() and now - asked > RUN_INFO_EVERY_S:
            asked = now
            ask_run_info()
        watcher.tick(now)
        if exit_at_end and watcher.finished(now) and events.empty():
            return
        try:
            event = events.get(timeout=poll_s)
        except queue.Empty:
            continue
        if event is None:
            return
        kind, sample = event
        to_message, handle = decode[kind]
        try:
            message = to_message(sample.payload.to_bytes())
        except MessageError as exc:
            log.debug("dropped a %s message: %s", kind, exc)
            continue
        handle(message)


def open_session(
    config_factory,
    stop,
    log: logging.Logger,
    what: str,
    why_refused=None,
    timeout_s: float | None = None,
):
    """Open a Zenoh session, retrying while the router is not reachable yet.

    ``config_factory()`` builds a fresh config for each try; ``stop`` (a ``threading.Event``)
    ends the wait early, and so does ``timeout_s`` [s] if given; None is returned then.
    ``why_refused(endpoints)``, if given, says in words why a connection does not come up
    (Zenoh only says "Unable to connect"): it is asked after each failure, and its answer
    logged as a warning whenever it changes.
    """
    import zenoh

    waited = False
    said = None
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        config = config_factory()
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if "Unable to connect" not in str(exc):
                raise
            if not waited:
                log.info("%s: waiting for the router (%s)", what, str(exc).split("!")[0])
                waited = True
            reason = why_refused(_endpoints(config)) if why_refused is not None else None
            if reason and reason != said:
                log.warning("%s: no link to the router: %s", what, reason)
                said = reason
    return None


def _endpoints(config) -> list[str]:
    try:
        return list(json.loads(config.get_json("connect/endpoints")))
    except Exception:  # a config without endpoints, or in another form
        return []


class DropCounter:
    """Counts dropped (malformed) messages by key and reason, and logs them rate-limited."""

    def __init__(self, log: logging.Logger, interval_s: float = 2.0) -> None:
        self.log = log
        self.interval_s = interval_s
        self.by_key: Counter[str] = Counter()
        self._suppressed = 0
        self._last = -float("inf")

    @property
    def total(self) -> int:
        return sum(self.by_key.values())

    def drop(self, key: str, reason: str) -> None:
        self.by_key[key] += 1
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            extra = (
                f" (+{self._suppressed} more since the last warning)" if self._suppressed else ""
            )
            self.log.warning("dropped a bad message on %s: %s%s", key, reason, extra)
            self._last = now
            self._suppressed = 0
        else:
            self._suppressed += 1


def configure_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )


def undeclared_at_exit(stack: contextlib.ExitStack) -> Callable[[T], T]:
    """A function that registers a Zenoh entity's ``undeclare`` on ``stack`` (so that leaving
    the stack's ``with`` undoes every declaration, the last first, in every path) and returns
    the entity."""

    def keep(entity: T) -> T:
        stack.callback(entity.undeclare)  # type: ignore[attr-defined]
        return entity

    return keep
