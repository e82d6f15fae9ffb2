"""``rfloc-replay``: publish a recorded run back onto Zenoh (``docs/design.md`` §6.1).

Every recorded message of the team goes out on its key (the live view's scene channels in the
file are not published), in the order it was recorded, paced by its log
time (the run's virtual time) at ``--speed`` times real time, or as fast as the subscribers
take it (``--speed 0``: every put waits for a full queue, nothing is lost); liveliness tokens
come and go as recorded, and the run's description is answered to queries on
``<prefix>/run`` as the emulator does. ``--prefix`` replays under another prefix than the
recorded one. By default it is the router (listening on ``tcp/127.0.0.1:7447``, like the
emulator), so a viewer connects to it as to a live team; ``--connect`` joins another router.

Exit codes: 0 when everything was published (or on SIGINT/SIGTERM); 1 if no subscriber came
within ``--wait-s``; 2 for a bad file or options.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from rfloc_agent.argtypes import add_log_level, non_negative_float
from rfloc_agent.net.transport import (
    DEFAULT_ENDPOINT,
    add_zenoh_arguments,
    configure_logging,
    zenoh_config,
)

log = logging.getLogger("rfloc.replay")

READY = "replaying"
"""The start of the log line that says the replay is about to publish."""
MATCH_POLL_S = 0.05


def build_parser(prog: str = "rfloc-replay") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog, description="Publish a recorded run (rfloc-record) back onto Zenoh."
    )
    parser.add_argument("recording", type=Path, help="the MCAP file")
    parser.add_argument(
        "--speed",
        type=non_negative_float,
        default=1.0,
        help="times real time (by the run's virtual time); 0: as fast as the subscribers take "
        "it, losing nothing",
    )
    parser.add_argument(
        "--prefix", default=None, help="key prefix to publish under (default: the recorded one)"
    )
    parser.add_argument(
        "--wait-s",
        type=non_negative_float,
        default=0.0,
        help="first wait up to this long for a subscriber of the recorded keys [s] (exit 1 if "
        "none comes); 0: start at once",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_log_level(parser)
    add_zenoh_arguments(parser, default_mode="router")
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc-replay") -> int:
    args = build_parser(prog).parse_args(argv)
    configure_logging(args.log_level)
    try:
        import mcap  # noqa: F401  (the reader)
        from mcap.reader import make_reader

        from radio_emulator.tools.recording import LIVELINESS, RecordingError, read_recording
    except ImportError as exc:
        print(
            f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[view]'",
            file=sys.stderr,
        )
        return 2
    try:
        rec = read_recording(args.recording)
        zconf = zenoh_config(
            args, default_mode="router", default_listen=[DEFAULT_ENDPOINT], default_connect=[]
        )
    except (RecordingError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    old = rec.prefix
    new = args.prefix or old

    def key_of(topic: str) -> str:
        return new + topic[len(old) :] if old and topic.startswith(old) else topic

    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    cc = zenoh.CongestionControl.BLOCK if args.speed == 0 else zenoh.CongestionControl.DROP
    total = sum(n for t, n in rec.counts.items() if t.startswith(old + "/"))
    show = not args.no_progress and sys.stderr.isatty()
    sent = 0
    with zenoh.open(zconf) as session, args.recording.open("rb") as f:
        run_info: list[bytes] = []
        queryable = session.declare_queryable(
            f"{new}/run",
            lambda q: [q.reply(f"{new}/run", p) for p in run_info[-1:]],
        )
        team_topics = [t for t in rec.counts if t.startswith(old + "/")]  # not the scenes
        publishers = {
            topic: session.declare_publisher(key_of(topic), congestion_control=cc)
            for topic in team_topics
            if not topic.endswith(LIVELINESS)
        }
        if args.wait_s > 0 and not _wait_for_subscriber(publishers.values(), args.wait_s, stop):
            log.error("no subscriber of %s/** within %g s", new, args.wait_s)
            return 1
        tokens: dict[str, object] = {}
        log.info("%s %s (%d messages) under %s", READY, args.recording, total, new)
        start, first = time.monotonic(), None
        with tqdm(total=total, unit="msg", disable=not show, desc="replaying") as bar:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                if stop.is_set():
                    break
                first = message.log_time if first is None else first
                if args.speed > 0:
                    due = start + (message.log_time - first) / 1e9 / args.speed
                    if stop.wait(max(due - time.monotonic(), 0.0)):
                        break
                topic = channel.topic
                if not topic.startswith(old + "/"):
                    continue  # the live view's scene channels: not the team's messages
                if topic.endswith(LIVELINESS):
                    _replay_token(session, tokens, key_of, json.loads(message.data))
                else:
                    if topic.endswith("/run"):
                        run_info.append(bytes(message.data))
                    publishers[topic].put(bytes(message.data))
                sent += 1
                bar.update()
        for token in tokens.values():
            token.undeclare()
        for p in publishers.values():
            p.undeclare()
        queryable.undeclare()
    log.info("replayed %d of %d messages in %.1f s", sent, total, time.monotonic() - start)
    return 0


def _wait_for_subscriber(publishers, wait_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        if any(p.matching_status.matching for p in publishers):
            return True
        if stop.wait(MATCH_POLL_S):
            return False
    return False


def _replay_token(session, tokens: dict, key_of, event: dict) -> None:
    key = key_of(str(event.get("key", "")))
    if event.get("kind") == "put" and key not in tokens:
        tokens[key] = session.liveliness().declare_token(key)
    elif event.get("kind") == "delete" and key in tokens:
        tokens.pop(key).undeclare()


if __name__ == "__main__":
    sys.exit(main())
