"""Bad input over Zenoh: malformed payloads on every key, bad ranging queries and foreign
liveliness tokens, mid-run. Nothing crashes, every process counts what it dropped, and the
estimates are those of the clean run."""

from __future__ import annotations

import random
import time

import msgpack
import zenoh
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, client, running_team

from radio_emulator.harness import EmulatorOptions
from rfloc_agent import protocol
from rfloc_agent.tdma import SLOT_S

BLOCK = zenoh.CongestionControl.BLOCK
PUTS = 1600
QUERIES = 100
TOKENS = ("99/1f", "abc/1f", "7/1f", "3/not-hex")
COUNTED = 0.95
"""Each process must count at least this fraction of the bad messages aimed at it (a few may
reach an agent after its run's end)."""


def malformed_payloads(rng: random.Random, n: int) -> list[bytes]:
    row = {
        "v": 2,
        "type": "row",
        "run": 1,
        "src": 2,
        "slot": 1,
        "ids": [1, 2, 3, 4, 5],
        "d_m": [1.0, 0.0, 2.0, 3.0, 4.0],
        "var_m2": [0.1, 0.0, 0.1, 0.1, 0.1],
        "rssi_dbm": -60.0,
    }
    est = {
        "v": 2,
        "type": "estimate",
        "run": 1,
        "src": 2,
        "slot": 1,
        "t": 0.05,
        "ids": [1, 2],
        "pos_m": [[0.0, 0.0], [1.0, 0.0]],
        "cov_m2": [[[0.0, 0], [0, 0]], [[1, 0], [0, 1]]],
        "profile": "paper",
    }
    clock = {
        "v": 2,
        "type": "clock",
        "run": 1,
        "slot": 1,
        "t": 0.05,
        "owner": 2,
        "team": [1, 2, 3, 4, 5],
        "end": False,
        "slots": 10,
        "lockstep": True,
    }
    variants = [
        lambda: bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64))),
        lambda: msgpack.packb(rng.choice([[1, 2], "row", 42, None, 3.5])),
        lambda: msgpack.packb(dict(row, d_m=[1.0, float("nan"), 2.0, 3.0, 4.0])),
        lambda: msgpack.packb(dict(row, var_m2=[0.1, 0.0, -1.0, 0.1, 0.1])),
        lambda: msgpack.packb(dict(row, d_m=[1.0, 2.0])),
        lambda: msgpack.packb(dict(row, v=99)),
        lambda: msgpack.packb(dict(row, src=99)),
        lambda: msgpack.packb(dict(row, ids=[1, 1, 3, 4, 5])),
        lambda: msgpack.packb(dict(est, pos_m=[[0.0, float("inf")], [1.0, 0.0]])),
        lambda: msgpack.packb(dict(est, src=4)),
        lambda: msgpack.packb(dict(est, ids=[1, 2, 3])),
        lambda: msgpack.packb(dict(clock, owner="two")),
        lambda: msgpack.packb(dict(clock, slot=-5)),
        lambda: msgpack.packb(dict(clock, team=[1, 1])),
        lambda: msgpack.packb(dict(clock, end="yes")),
        lambda: msgpack.packb(dict(clock, end=True)),  # ends only at slot `slots`
        lambda: msgpack.packb(dict(clock, run=-1)),
        lambda: msgpack.packb(dict(row, run="x")),
        lambda: b"\x00" * (protocol.MAX_PAYLOAD_BYTES + rng.randint(1, 1000)),
    ]
    return [rng.choice(variants)() for _ in range(n)]


def test_malformed_messages_are_dropped_counted_and_change_nothing(tmp_path):
    rng = random.Random(7)
    duration = 60.0
    sent = 0
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=4)
    with running_team(tmp_path, emulator, ROBOTS) as (team, heard):
        keys = protocol.Keys(team.prefix)
        fuzzer = client(team.endpoint, team)
        try:
            targets = [
                keys.clock,
                *(keys.rx(r) for r in ROBOTS),
                *(keys.tx(r) for r in ROBOTS),
                *(keys.estimate(r) for r in ROBOTS),
            ]
            deadline = time.monotonic() + 60
            while not heard.estimates and time.monotonic() < deadline:
                time.sleep(0.05)  # mid-run: once estimates flow
            payloads = malformed_payloads(rng, PUTS)
            for i, payload in enumerate(payloads):
                fuzzer.put(targets[i % len(targets)], payload, congestion_control=BLOCK)
                sent += 1
            for i in range(QUERIES):  # bad ranging queries too
                for _ in fuzzer.get(
                    keys.range(1 + i % 5, 1 + (i + 1) % 5), payload=payloads[i], timeout=2.0
                ):
                    pass
                sent += 1
            # liveliness of robots that are not in the team, or not robots at all
            tokens = [
                fuzzer.liveliness().declare_token(f"{team.prefix}/alive/agent/{n}") for n in TOKENS
            ]
            time.sleep(0.2)
            for token in tokens:
                token.undeclare()
            sent += len(tokens)
            # the run must still be going, so that every message met a live process
            assert team.emulator.poll() is None
            assert all(team.agent(r).poll() is None for r in ROBOTS)
            done = team.wait(PROCESS_TIMEOUT_S)
        finally:
            fuzzer.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert sent >= 1000
    s = done.emulator_stats
    # the emulator listens to tx, estimate and range keys: 10 of every 16 puts, plus the
    # queries and the tokens (each token appears and goes)
    aimed_at_emulator = sum(1 for i in range(PUTS) if i % 16 >= 6) + QUERIES + len(TOKENS)
    assert s["drops_total"] >= COUNTED * aimed_at_emulator
    # each agent listens to the clock and its own rx key: 2 of every 16 puts
    for rid in ROBOTS:
        dropped = sum(done.agent_stats[rid]["drops"].values())
        aimed = sum(1 for i in range(PUTS) if i % 16 in (0, rid))
        assert dropped >= COUNTED * aimed, (rid, done.agent_stats[rid]["drops"])
    assert_same_estimates(heard.estimates, in_process(duration, 4), round(duration / SLOT_S))
