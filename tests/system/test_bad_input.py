"""Fuzzing a running team over Zenoh: more than 10^4 generated messages -- structure-aware
(valid msgpack maps of every message type with fields missing, of the wrong type, extreme or
unknown; the right shape with a run id the fuzzer cannot know) and random bytes -- on every
key, ranging queries and liveliness tokens under the team's prefix included. Nothing crashes,
each process counts every bad message aimed at it, per key, and the lockstep estimates are
those of the clean run."""

from __future__ import annotations

import math
import random
import time

import msgpack
import zenoh
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, client, running_team

from radio_emulator.tools.harness import EmulatorOptions
from rfloc_agent.wire import protocol
from rfloc_agent.wire.tdma import SLOT_S

BLOCK = zenoh.CongestionControl.BLOCK
PUTS = 10_000
QUERIES = 200
TOKENS = 120
SEED = 4
DURATION_S = 240.0
"""Long enough that the run still goes on when the last message has been sent."""

EXTREMES = [
    None,
    True,
    "",
    "x" * 200,
    -1,
    0,
    2**63 - 1,
    -(2**63),
    2**64 - 1,
    1e308,
    -1e308,
    math.nan,
    math.inf,
    -math.inf,
    [],
    [[]],
    {},
    {"a": 1},
    [1.0] * 300,
    b"\x00\x01",
]
"""Values that a field must not hold (or must not hold everywhere)."""


def valid_bodies(rng: random.Random) -> list[dict]:
    """One well-formed body of every message type, of a run the fuzzer does not know."""
    run = rng.getrandbits(64)
    team = [1, 2, 3, 4, 5]
    row = {
        "v": protocol.SCHEMA_VERSION,
        "type": "row",
        "run": run,
        "src": 2,
        "slot": 1,
        "ids": team,
        "d_m": [1.0, 0.0, 2.0, 3.0, 4.0],
        "var_m2": [0.1, 0.0, 0.1, math.inf, 0.1],
    }
    return [
        {
            "v": protocol.SCHEMA_VERSION,
            "type": "clock",
            "run": run,
            "slot": 7,
            "t": 0.35,
            "owner": 3,
            "team": team,
            "end": False,
            "slots": 4800,
            "lockstep": True,
        },
        row,
        dict(row, rssi_dbm=-60.0),
        {
            "v": protocol.SCHEMA_VERSION,
            "type": "estimate",
            "run": run,
            "src": 2,
            "slot": 1,
            "t": 0.05,
            "ids": [1, 2],
            "pos_m": [[0.0, 0.0], [1.0, 0.0]],
            "cov_m2": [[[0.0, 0], [0, 0]], [[1, 0], [0, 1]]],
            "profile": "paper",
        },
        {"v": protocol.SCHEMA_VERSION, "type": "range_query", "run": run, "slot": 3},
        {
            "v": protocol.SCHEMA_VERSION,
            "type": "truth",
            "run": run,
            "slot": 1,
            "t": 0.05,
            "ids": [1, 2],
            "pos_m": [[0.0, 0.0], [1.0, 0.0]],
        },
    ]


def structured(rng: random.Random) -> bytes:
    """A msgpack map close to a valid message: one to three fields removed, replaced by an
    extreme or wrong-typed value, or added; or none (the valid shape of a foreign run)."""
    body = dict(rng.choice(valid_bodies(rng)))
    for _ in range(rng.randint(0, 3)):
        what = rng.random()
        field = rng.choice(list(body))
        if what < 0.25:
            body.pop(field, None)
        elif what < 0.9:
            body[field] = rng.choice(EXTREMES)
        else:
            body[rng.choice(["extra", "v2", "Type", ""])] = rng.choice(EXTREMES)
    try:
        return msgpack.packb(body, use_bin_type=True)
    except (OverflowError, ValueError):
        return msgpack.packb({"v": 2, "type": "row"})


def random_bytes(rng: random.Random) -> bytes:
    kind = rng.random()
    if kind < 0.5:
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 96)))
    if kind < 0.8:  # a valid message cut short
        payload = structured(rng)
        return payload[: rng.randint(0, max(len(payload) - 1, 0))]
    if kind < 0.9:  # msgpack that is not a map
        return msgpack.packb(rng.choice([[1, 2], "row", 42, None, 3.5, [{}] * 5]))
    return b"\x00" * (protocol.MAX_PAYLOAD_BYTES + rng.randint(1, 1000))


def payloads(rng: random.Random, n: int) -> list[bytes]:
    return [structured(rng) if rng.random() < 0.7 else random_bytes(rng) for _ in range(n)]


def token_keys(rng: random.Random, prefix: str, n: int) -> list[str]:
    """Liveliness token keys under the team's prefix: agents and emulators that are not
    (robots outside the team, bad ids and session ids, foreign runs), and other chunks."""
    hexes = "0123456789abcdef"
    out = []
    for _ in range(n):
        session = "".join(rng.choice(hexes) for _ in range(rng.randint(1, 32)))
        out.append(
            rng.choice(
                [
                    f"{prefix}/alive/agent/{rng.choice([0, 6, 99, 2**31])}/{session}",
                    f"{prefix}/alive/agent/{rng.choice(['x', '-1', '1e3'])}/{session}",
                    f"{prefix}/alive/agent/{rng.randint(1, 5)}/not-hex-{session}",
                    f"{prefix}/alive/emulator/{session}",
                    f"{prefix}/alive/emulator/{rng.getrandbits(64):016x}",
                    f"{prefix}/alive/{rng.choice(['robot', 'agent', 'x'])}",
                ]
            )
        )
    return out


def test_fuzzing_a_running_team_crashes_nothing_and_changes_no_estimate(tmp_path):
    rng = random.Random(7)
    emulator = EmulatorOptions(scenario="paper", duration_s=DURATION_S, seed=SEED)
    with running_team(tmp_path, emulator, ROBOTS) as (team, heard):
        keys = protocol.Keys(team.prefix)
        fuzzer = client(team.endpoint, team)
        try:
            targets = [
                keys.clock,
                keys.truth,
                *(keys.rx(r) for r in ROBOTS),
                *(keys.tx(r) for r in ROBOTS),
                *(keys.estimate(r) for r in ROBOTS),
            ]
            deadline = time.monotonic() + 60
            while not heard.estimates and time.monotonic() < deadline:
                time.sleep(0.05)  # mid-run: once estimates flow
            bad = payloads(rng, PUTS)
            sent: dict[str, int] = {}
            for i, payload in enumerate(bad):
                key = targets[i % len(targets)]
                fuzzer.put(key, payload, congestion_control=BLOCK)
                sent[key] = sent.get(key, 0) + 1
            queried: dict[str, int] = {}
            for i in range(QUERIES):  # bad ranging queries, and some with no payload at all
                key = keys.range(1 + i % 5, 1 + (i + 1) % 5)
                payload = bad[i] if i % 10 else None
                for _ in fuzzer.get(key, payload=payload, timeout=2.0):
                    pass
                queried[key] = queried.get(key, 0) + 1
            tokens = [
                fuzzer.liveliness().declare_token(k) for k in token_keys(rng, keys.prefix, TOKENS)
            ]
            time.sleep(0.3)
            for token in tokens:
                token.undeclare()
            time.sleep(0.3)
            # the run must still be going, so that every message met a live process
            assert team.emulator.poll() is None
            assert all(team.agent(r).poll() is None for r in ROBOTS)
            done = team.wait(PROCESS_TIMEOUT_S)
        finally:
            fuzzer.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert sum(sent.values()) + sum(queried.values()) + len(tokens) >= 10_000
    drops = done.emulator_stats["drops"]
    # the emulator hears rows, estimates and ranging queries: each bad one counted on its key
    for key, count in [*sent.items(), *queried.items()]:
        if "/air/tx/" in key or "/estimate" in key or "/air/range/" in key:
            assert drops.get(key) == count, (key, drops.get(key), count)
    token_drops = sum(v for k, v in drops.items() if "/alive/" in k)
    assert token_drops > 0  # the tokens of robots outside the team, or unreadable
    for rid in ROBOTS:  # an agent hears the clock and its own received frames
        agent_drops = done.agent_stats[rid]["drops"]
        for key in (keys.clock, keys.rx(rid)):
            assert agent_drops.get(key) == sent[key], (rid, key, agent_drops)
        assert done.agent_stats[rid]["runs"] == 1
    # the listener heard the fuzzer's estimates too, of runs not the emulator's
    run = int(done.emulator_stats["run"], 16)
    slots = round(DURATION_S / SLOT_S)
    assert_same_estimates(heard.by_run[run], in_process(DURATION_S, SEED), slots)
