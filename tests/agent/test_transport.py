"""The shared process edge: Zenoh configuration from options, the runtime's thread pools,
the frozen start-up heap."""

import argparse
import gc
import json
import os
import sys
import weakref
from pathlib import Path

import pytest

from rfloc_agent.net import transport

RUNTIME_AT_IMPORT = os.environ.get("ZENOH_RUNTIME")


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    transport.add_zenoh_arguments(parser, default_mode="client")
    return parser.parse_args(list(argv))


def _get(config, key: str):
    return json.loads(config.get_json(key))


def test_defaults_are_loopback_without_scouting():
    c = transport.zenoh_config(
        _args(), default_mode="client", default_listen=[], default_connect=["tcp/127.0.0.1:7447"]
    )
    assert _get(c, "mode") == "client"
    assert _get(c, "scouting/multicast/enabled") is False
    assert _get(c, "scouting/gossip/enabled") is False
    assert _get(c, "connect/endpoints") == ["tcp/127.0.0.1:7447"]


DEPLOY_CONFIGS = sorted((Path(__file__).parents[2] / "deploy" / "zenoh").glob("*.json5"))


def test_shared_memory_is_off_by_default_and_in_every_shipped_config():
    import zenoh

    # Zenoh's own default is on (set up lazily by the first put over 3 KB, mid-run)
    assert _get(zenoh.Config(), "transport/shared_memory/enabled") is True
    c = transport.zenoh_config(
        _args(), default_mode="client", default_listen=[], default_connect=[]
    )
    assert _get(c, "transport/shared_memory/enabled") is False
    assert len(DEPLOY_CONFIGS) >= 6
    for path in DEPLOY_CONFIGS:
        c = transport.zenoh_config(
            _args("--zenoh-config", str(path)),
            default_mode="client",
            default_listen=[],
            default_connect=[],
        )
        assert _get(c, "transport/shared_memory/enabled") is False, path.name


def test_options_override_and_bad_lease_is_refused():
    c = transport.zenoh_config(
        _args("--connect", "tcp/10.0.0.1:7447", "--lease-s", "2.5", "--namespace", "lab"),
        default_mode="client",
        default_listen=[],
        default_connect=["tcp/127.0.0.1:7447"],
    )
    assert _get(c, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert _get(c, "transport/link/tx/lease") == 2500
    assert _get(c, "namespace") == "lab"
    with pytest.raises(ValueError, match="lease"):
        transport.zenoh_config(
            _args("--lease-s", "0"), default_mode="client", default_listen=[], default_connect=[]
        )


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/192.168.1.10:7447", "tls/robot-3.local:7447", "tcp/[::1]:7447", "udp/127.0.0.1:0",
     "tcp/127.0.0.1:7447?prio=1#iface=lo", "unixsock-stream//tmp/rfloc.sock"],
)  # fmt: skip
def test_a_zenoh_endpoint_is_taken_as_given(endpoint):
    assert transport.zenoh_endpoint(endpoint) == endpoint
    assert _args("--connect", endpoint, "--listen", endpoint).connect == [endpoint]


@pytest.mark.parametrize(
    ("endpoint", "says"),
    [("192.168.1.10:7447", "<protocol>/<address>"), ("tpc/127.0.0.1:7447", "protocol of"),
     ("tcp/127.0.0.1", "<host>:<port>"), ("tcp/:7447", "<host>:<port>"),
     ("tcp/127.0.0.1:70000", "0 to 65535"), ("tcp/127.0.0.1:x", "<host>:<port>"),
     ("unixsock-stream/", "no address")],
)  # fmt: skip
def test_a_bad_endpoint_is_one_line_and_exit_2_before_any_work(endpoint, says, capsys):
    with pytest.raises(argparse.ArgumentTypeError, match=says):
        transport.zenoh_endpoint(endpoint)
    for option in ("--connect", "--listen"):
        with pytest.raises(SystemExit) as exit_:
            _args(option, endpoint)
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith(f"{Path(sys.argv[0]).name}: error: argument {option}: ")
        assert says in err[-1] and "Traceback" not in "".join(err)


@pytest.mark.parametrize(
    "verb", [["agent"], ["emulator"], ["view"], ["ros2"], ["recording", "record", "out.mcap"]]
)
def test_every_verb_with_an_endpoint_refuses_a_bad_one_with_exit_2(verb, capsys):
    from radio_emulator.command import main

    with pytest.raises(SystemExit) as exit_:
        main([*verb, "--connect", "192.168.1.10:7447"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"rfloc {' '.join(verb[:2] if len(verb) > 2 else verb)}: error:")
    assert "is not a Zenoh endpoint" in err[-1]


def test_lean_runtime_is_the_default_and_the_users_choice_wins(monkeypatch):
    # set, then delete: monkeypatch then restores the variable's state from before the test
    # (a delenv of an absent variable records nothing, and the value set below would leak
    # into every process the later tests start)
    monkeypatch.setenv("ZENOH_RUNTIME", "placeholder")
    monkeypatch.delenv("ZENOH_RUNTIME")
    transport.use_lean_runtime()
    assert os.environ["ZENOH_RUNTIME"] == transport.LEAN_RUNTIME
    monkeypatch.setenv("ZENOH_RUNTIME", "(app: (worker_threads: 2))")
    transport.use_lean_runtime()
    assert os.environ["ZENOH_RUNTIME"] == "(app: (worker_threads: 2))"


def test_no_zenoh_runtime_leaks_from_the_test_above():
    # the system tests' processes inherit this process's environment: the emulator's router
    # in realtime must get Zenoh's own pools unless the user chose otherwise
    assert os.environ.get("ZENOH_RUNTIME") == RUNTIME_AT_IMPORT


def test_frozen_start_up_heap_is_not_scanned_and_new_garbage_is_still_collected():
    class Node:
        pass

    kept = [Node() for _ in range(1000)]  # stands in for the start-up heap
    try:
        transport.freeze_startup_heap()
        frozen = gc.get_freeze_count()
        assert frozen >= len(kept)
        a, b = Node(), Node()  # a reference cycle made after going live
        a.other, b.other = b, a
        probe = weakref.ref(a)
        del a, b
        gc.collect()
        assert probe() is None
        assert gc.get_freeze_count() == frozen  # a collection leaves the frozen heap alone
    finally:
        gc.unfreeze()


class _Sample:
    """What a Zenoh sample gives a read-only client: its payload's bytes."""

    def __init__(self, payload: bytes) -> None:
        self.payload = self

        def to_bytes() -> bytes:
            return payload

        self.to_bytes = to_bytes


class _Watcher:
    """Records what :func:`transport.follow_team` hands it; finished after ``end_after``
    truths."""

    def __init__(self, end_after: int | None = None) -> None:
        self.seen: list[tuple[str, object]] = []
        self.run = None
        self.ticks = 0
        self.end_after = end_after

    def knows_run(self) -> bool:
        return self.run is not None

    def on_truth(self, truth) -> None:
        self.seen.append(("truth", truth.slot))

    def on_estimate(self, est) -> None:
        self.seen.append(("estimate", (est.src, est.slot)))

    def on_run_info(self, info) -> None:
        self.run = info
        self.seen.append(("run", info.scenario))

    def tick(self, now_s: float) -> None:
        self.ticks += 1

    def finished(self, now_s: float) -> bool:
        truths = sum(kind == "truth" for kind, _ in self.seen)
        return self.end_after is not None and truths >= self.end_after


def _team_messages():
    import numpy as np

    from rfloc_agent.wire import protocol
    from rfloc_agent.wire.messages import Estimate, RunInfo, Truth

    info = RunInfo("paper", "run 1", 7, 10.0, 0.05, 1.0, {"team": [1, 2]})
    truth = Truth(3, 0.15, (1, 2), np.array([[0.0, 0.0], [1.0, 2.0]]))
    est = Estimate(2, 3, 0.15, (1, 2), np.zeros((2, 2)), np.zeros((2, 2, 2)), "improved")
    return [
        ("estimate", _Sample(protocol.encode(est))),
        ("truth", _Sample(b"\xc1 not msgpack")),
        ("run", _Sample(protocol.encode(info))),
        ("truth", _Sample(protocol.encode(truth))),
    ]


def test_following_a_team_decodes_hands_on_and_drops_the_malformed():
    import logging
    import queue
    import threading

    events: queue.SimpleQueue = queue.SimpleQueue()
    for event in _team_messages():
        events.put(event)
    events.put(None)  # a signal's stop
    watcher, asked = _Watcher(), []
    transport.follow_team(
        watcher, events, threading.Event(), lambda: asked.append(1), logging.getLogger("t")
    )
    assert watcher.seen == [("estimate", (2, 3)), ("run", "paper"), ("truth", 3)]
    assert asked == [1]  # asked once, before the description came; not again after it
    assert watcher.ticks == 5


def test_following_a_team_ends_once_finished_and_nothing_waits():
    import logging
    import queue
    import threading

    events: queue.SimpleQueue = queue.SimpleQueue()
    for event in _team_messages():
        events.put(event)
    watcher = _Watcher(end_after=1)
    stop = threading.Event()
    runner = threading.Thread(
        target=transport.follow_team,
        args=(watcher, events, stop, lambda: None, logging.getLogger("t"), True, 0.01),
    )
    runner.start()
    runner.join(timeout=10)
    alive = runner.is_alive()
    stop.set()
    runner.join(timeout=10)
    assert not alive  # it ended by itself: finished, with the queue empty
    assert watcher.seen[-1] == ("truth", 3)
