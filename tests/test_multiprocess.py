"""One process per robot over Zenoh, on loopback with a private port and key prefix per test.

Every wait has a timeout and every process started is stopped by its PID (see multiproc.py).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest
import zenoh
from multiproc import ROOT, running_team, start_agent, wait_exit, zenoh_client

from radio_emulator.scenarios import build_runs
from radio_emulator.simulation import Simulation
from rfloc_agent import protocol
from rfloc_agent.config import AgentConfig
from rfloc_agent.profiles import DEFAULT_PROFILE

BLOCK = zenoh.CongestionControl.BLOCK

SAME = 1e-9  # m, m^2: "identical to 1e-9"
DURATION_S = 60.0
ROBOTS = [1, 2, 3, 4, 5]


def in_process(duration_s: float, seed: int, profile: str = DEFAULT_PROFILE):
    spec = build_runs("paper", 1, duration_s, seed)[0]
    sim = Simulation(spec, AgentConfig(profile=profile))
    out = {}
    for k in range(spec.slots):
        for e in sim.step(k):
            out[(e.src, e.slot)] = e
    return out


def assert_same_estimates(distributed: dict, reference: dict, slots: int, robots=ROBOTS):
    for rid in robots:
        for k in range(slots):
            got = distributed.get((rid, k))
            assert got is not None, f"robot {rid} published no estimate for slot {k}"
            ref = reference.get((rid, k))
            if ref is None:
                assert got.ids == (rid,), (rid, k)
                continue
            assert got.ids == ref.ids, (rid, k)
            np.testing.assert_allclose(got.pos_m, ref.pos_m, rtol=0, atol=SAME)
            np.testing.assert_allclose(got.cov_m2, ref.cov_m2, rtol=0, atol=SAME)
            assert got.profile == ref.profile
            np.testing.assert_allclose(got.link_var_m2, ref.link_var_m2, rtol=0, atol=SAME)


def emulator_args(duration_s: float, stats) -> list[str]:
    return ["--scenario", "paper", "--duration", str(duration_s), "--stats-json", str(stats)]


@pytest.mark.parametrize(
    "profile, duration_s, seed", [("paper", DURATION_S, 3), ("improved", 20.0, 5)]
)
def test_lockstep_reproduces_the_in_process_simulator(tmp_path, profile, duration_s, seed):
    stats = tmp_path / "stats.json"
    with running_team(
        tmp_path,
        emulator_args(duration_s, stats),
        ROBOTS,
        seed=seed,
        agent_args=("--profile", profile),
    ) as team:
        assert wait_exit(team.emulator) == 0
        for p in team.agents.values():
            assert wait_exit(p, 30) == 0
        time.sleep(0.2)
    assert team.duplicates == 0
    slots = round(duration_s / 0.05)
    reference = in_process(duration_s, seed, profile)
    assert all(e.profile == profile for e in reference.values())
    assert_same_estimates(team.estimates, reference, slots)
    s = json.loads(stats.read_text())
    assert s["slots"] == slots and s["missing_rows"] == 0 and not s["late_estimates"]
    # the emulator publishes the truth of every slot to whoever subscribes (here the test)
    truth = build_runs("paper", 1, duration_s, seed)[0].trajectory.at_slots(slots, 0.05)
    assert sorted(team.truth) == list(range(slots))
    for k, t in team.truth.items():
        assert t.ids == tuple(ROBOTS) and t.t == pytest.approx(0.05 * k, abs=1e-12)
        np.testing.assert_array_equal(t.pos_m, truth[k])


def test_launcher_paper_scenario_report_equals_in_process_report(tmp_path):
    """The whole paper scenario (9 runs x 300 s, 5 robots) as processes, in lockstep."""
    common = ["--scenario", "paper", "--seed", "5"]
    launched = tmp_path / "launch.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radio_emulator.launch",
            *common,
            "--report-json",
            str(launched),
            "--out",
            str(tmp_path / "launch"),
            "--no-progress",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=20)
    assert proc.returncode == 0, out
    reference = tmp_path / "sim.json"
    from radio_emulator.sim_cli import main as sim_main

    assert sim_main([*common, "--report-json", str(reference), "--no-progress"]) == 0
    a, b = json.loads(launched.read_text()), json.loads(reference.read_text())
    assert a["samples"] == b["samples"] > 0
    for key in (
        "mean_error_m",
        "median_error_m",
        "p90_error_m",
        "max_error_m",
        "rms_error_m",
        "nees_mean",
    ):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
        assert a["paper_frame"][key] == pytest.approx(b["paper_frame"][key], rel=1e-9), key
    assert a["nees_median"] == pytest.approx(b["nees_median"], rel=1e-9)
    assert a["coverage"] == b["coverage"]
    assert a["paper_frame"]["coverage"] == b["paper_frame"]["coverage"]
    for ra, rb in zip(a["per_run"], b["per_run"], strict=True):
        assert ra["all_links_measured_s"] == rb["all_links_measured_s"]
        assert ra["samples"] == rb["samples"]


# ------------------------------------------------------------------------- bad input
def malformed_payloads(rng: random.Random, n: int) -> list[bytes]:
    row = {
        "v": 1,
        "type": "row",
        "src": 2,
        "slot": 1,
        "ids": [1, 2, 3, 4, 5],
        "d_m": [1.0, 0.0, 2.0, 3.0, 4.0],
        "var_m2": [0.1, 0.0, 0.1, 0.1, 0.1],
        "rssi_dbm": -60.0,
    }
    est = {
        "v": 1,
        "type": "estimate",
        "src": 2,
        "slot": 1,
        "t": 0.05,
        "ids": [1, 2],
        "pos_m": [[0.0, 0.0], [1.0, 0.0]],
        "cov_m2": [[[0.0, 0], [0, 0]], [[1, 0], [0, 1]]],
        "profile": "paper",
    }
    clock = {
        "v": 1,
        "type": "clock",
        "slot": 1,
        "t": 0.05,
        "owner": 2,
        "team": [1, 2, 3, 4, 5],
        "end": False,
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
        lambda: b"\x00" * (protocol.MAX_PAYLOAD_BYTES + rng.randint(1, 1000)),
    ]
    return [rng.choice(variants)() for _ in range(n)]


def test_malformed_messages_are_dropped_counted_and_change_nothing(tmp_path):
    rng = random.Random(7)
    stats = tmp_path / "stats.json"
    duration = 60.0
    sent = 0
    with running_team(
        tmp_path, emulator_args(duration, stats), ROBOTS, seed=4, agent_stats=True
    ) as team:
        keys = protocol.Keys(team.prefix)
        fuzzer = zenoh_client(team.endpoint)
        try:
            targets = [
                keys.clock,
                *(keys.rx(r) for r in ROBOTS),
                *(keys.tx(r) for r in ROBOTS),
                *(keys.estimate(r) for r in ROBOTS),
            ]
            deadline = time.monotonic() + 60
            while not team.estimates and time.monotonic() < deadline:
                time.sleep(0.05)  # mid-run: once estimates flow
            payloads = malformed_payloads(rng, 1600)
            for i, payload in enumerate(payloads):
                fuzzer.put(targets[i % len(targets)], payload, congestion_control=BLOCK)
                sent += 1
            for i in range(100):  # bad ranging queries too
                for _ in fuzzer.get(
                    keys.range(1 + i % 5, 1 + (i + 1) % 5), payload=payloads[i], timeout=2.0
                ):
                    pass
                sent += 1
            # liveliness of robots that are not in the team, or not robots at all
            tokens = [
                fuzzer.liveliness().declare_token(keys.alive("agent", name))
                for name in ("99", "abc", "7")
            ]
            time.sleep(0.2)
            for token in tokens:
                token.undeclare()
            sent += len(tokens)
            # the run must still be going, so that every message met a live process
            assert team.emulator.poll() is None
            assert all(p.poll() is None for p in team.agents.values())
            assert wait_exit(team.emulator) == 0
            for p in team.agents.values():
                assert wait_exit(p, 30) == 0
        finally:
            fuzzer.close()
    assert sent >= 1000
    s = json.loads(stats.read_text())
    # the emulator listens to tx, estimate and range keys: 3 of every 16 puts, plus 100 queries
    aimed_at_emulator = sum(1 for i in range(1600) if i % 16 >= 6) + 100 + 3
    assert s["drops_total"] >= 0.95 * aimed_at_emulator
    # each agent listens to the clock and its own rx key: 2 of every 16 puts
    for rid in ROBOTS:
        agent = json.loads((tmp_path / f"agent{rid}.json").read_text())
        dropped = sum(agent["drops"].values())
        aimed = sum(1 for i in range(1600) if i % 16 in (0, rid))
        assert dropped >= 0.95 * aimed, (rid, agent["drops"])
    assert_same_estimates(team.estimates, in_process(duration, 4), round(duration / 0.05))


def test_a_robot_dies_and_rejoins(tmp_path):
    duration = 120.0  # room for the restarted process to start (a few seconds of wall time)
    stats = tmp_path / "stats.json"
    with running_team(
        tmp_path, emulator_args(duration, stats) + ["--deadline-s", "0.5"], ROBOTS, seed=6
    ) as team:

        def wait_slot(slot: int, timeout_s: float = 120) -> None:
            deadline = time.monotonic() + timeout_s
            while max((k for _, k in team.estimates), default=-1) < slot:
                assert time.monotonic() < deadline, f"slot {slot} not reached"
                time.sleep(0.02)

        wait_slot(300)
        victim = team.agents[3]
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(timeout=10)
        killed_at = max(k for _, k in team.estimates)
        wait_slot(killed_at + 100)
        start_agent(team, 3, seed=6)
        assert wait_exit(team.emulator) == 0
    last = round(duration / 0.05) - 1
    for rid in (1, 2, 4, 5):  # the others kept estimating
        assert all((rid, k) in team.estimates for k in range(killed_at + 1, last + 1)), rid
        late = team.estimates[(rid, killed_at + 150)]
        assert len(late.ids) >= 4
    rejoined = sorted(k for r, k in team.estimates if r == 3 and k > killed_at)
    assert rejoined, "robot 3 never came back"
    first = rejoined[0]
    estimating = [k for k in rejoined if len(team.estimates[(3, k)].ids) >= 3]
    assert estimating and estimating[0] - first <= 2 * len(ROBOTS), (first, estimating[:3])
