"""A team under mutual TLS and access control (``rfloc-certs``, ``--tls-dir``): its lockstep run
equals the in-process simulator; a client without a certificate or with one of another CA
cannot connect, and is told why; robot 2's certificate cannot act as robot 3, the clock or the
truth -- each checked by what does not arrive."""

from __future__ import annotations

import threading
import time
from collections import Counter

import pytest
import zenoh
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, client, last_clock, running_team, unique_prefix, wait_for

from radio_emulator.tools.harness import EmulatorOptions
from radio_emulator.tools.recording import read_recording
from rfloc_agent.net import security
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Clock, Estimate, Row, Truth
from rfloc_agent.wire.tdma import SLOT_S, Schedule

BLOCK = zenoh.CongestionControl.BLOCK
REFUSED_WITHIN_S = 3.0
FORGED_EACH = 5
"""How many times each forged message is put."""


class Heard:
    def __init__(self) -> None:
        self.count = 0
        self._lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self._lock:
            self.count += 1


def test_a_team_under_mtls_and_acl(tmp_path):
    certs, other = tmp_path / "certs", tmp_path / "other-ca"
    keys = protocol.Keys(unique_prefix())
    security.create_team_certificates(certs, ROBOTS, ["127.0.0.1"], keys)
    security.create_team_certificates(other, ROBOTS, ["127.0.0.1"], keys)
    duration, seed = 120.0, 11
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed, tls_dir=certs)
    recording = tmp_path / "secure.mcap"
    with running_team(
        tmp_path / "run", emulator, ROBOTS, prefix=keys.prefix, start_agents=False
    ) as (team, heard):
        team.start_recorder(recording)  # with the recorder's certificate: everything
        team.start_agents()
        assert team.endpoint.startswith("tls/")
        plain = team.endpoint.replace("tls/", "tcp/")
        with pytest.raises(zenoh.ZError):  # no certificate: plain TCP to the TLS port
            client(plain, timeout_s=REFUSED_WITHIN_S, tls_dir=None)
        with pytest.raises(zenoh.ZError):  # robot 2's certificate of another CA
            client(team.endpoint, timeout_s=REFUSED_WITHIN_S, tls_dir=other, name="robot-2")
        why = security.why_refused(other, "robot-2", team.endpoint)
        assert "router's certificate is not accepted" in why, why
        rogue = client(team.endpoint, team, tls_dir=certs, name="robot-2")
        try:
            own, theirs = Heard(), Heard()
            subs = [
                rogue.declare_subscriber(keys.rx(2), own),
                rogue.declare_subscriber(keys.rx(3), theirs),  # robot 3's frames: denied
            ]
            wait_for(lambda: heard.latest_slot() >= 100, "estimates")
            seen = last_clock(rogue, keys)  # robot 2 may hear the clock
            forge_as_robot_2(rogue, keys, seen)
            time.sleep(0.5)
            assert team.emulator.poll() is None
            done = team.wait(PROCESS_TIMEOUT_S)
            for s in subs:
                s.undeclare()
        finally:
            rogue.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    run = int(done.emulator_stats["run"], 16)
    assert_same_estimates(heard.by_run[run], in_process(duration, seed), round(duration / SLOT_S))
    assert heard.duplicates == 0 and set(heard.by_run) == {run}  # no forged estimate heard
    assert own.count > 0 and theirs.count == 0
    # nothing forged arrived: the emulator and the agents would have dropped and counted it
    assert done.emulator_stats["drops_total"] == 0, done.emulator_stats["drops"]
    for rid in ROBOTS:
        stats = done.agent_stats[rid]
        assert sum(stats["drops"].values()) == 0 and stats["foreign_clocks"] == 0, (rid, stats)
        assert stats["runs"] == 1
    assert "another agent claims robot 3" not in team.agent(3).log.read_text()
    # the recording made with the recorder's certificate: every key of the team, whole (the
    # forged messages were refused by the router: none is in it)
    rec = read_recording(recording)
    slots = round(duration / SLOT_S)
    assert rec.counts[keys.truth] == slots and rec.counts[keys.clock] == slots + 1  # + end
    assert all(rec.counts[keys.estimate(r)] == slots for r in ROBOTS)
    owners = Counter(Schedule(ROBOTS).owner(k) for k in range(slots))
    assert all(rec.counts[keys.tx(r)] == owners[r] for r in ROBOTS)  # every robot's rows
    assert all(rec.counts[keys.rx(r)] > 0 for r in ROBOTS)  # the frames relayed to each
    assert rec.counts[f"{keys.prefix}/@liveliness"] >= len(ROBOTS) + 1  # agents + emulator
    assert rec.end_ns - rec.start_ns == round(duration * 1e9)  # the clocks' times
    # what was refused is counted and named by the emulator (design §8); the forged clocks are
    # not: robot 2 had subscribed to the clock, so Zenoh decided once for its declared key
    # and writes nothing for the puts on it
    p = keys.prefix
    assert done.emulator_stats["acl_denials"] == {
        f"robot-2 (interface lo) may not Put (ingress) on {p}/air/tx/3": FORGED_EACH,
        f"robot-2 (interface lo) may not Put (ingress) on {p}/robot/3/estimate": FORGED_EACH,
        f"robot-2 (interface lo) may not Put (ingress) on {p}/truth": FORGED_EACH,
        f"robot-2 (interface lo) declared {p}/air/rx/3 but may not use it": 1,
        f"robot-2 (interface lo) declared {p}/alive/agent/3/01 but may not use it": 1,
        f"viewer (interface lo) declared {p}/clock but may not use it": 1,  # the listener's
    }
    log = team.emulator.log.read_text()
    assert f"denied: robot-2 (interface lo) may not Put (ingress) on {p}/truth" in log


def forge_as_robot_2(rogue, keys: protocol.Keys, seen: Clock) -> None:
    """With robot 2's certificate: robot 3's row and estimate, the clock (far ahead, and the
    final one), the truth, and a liveliness token claiming robot 3 -- all denied by the
    router."""
    run, team = seen.run, Schedule(seen.team)
    slot = seen.slot + 1
    row = Row(3, slot, seen.team, [3.0, 2.0, 0.0, 1.0, 2.0], [0.1, 0.1, 0.0, 0.1, 0.1])
    est = Estimate.alone(3, slot + 50, (slot + 50) * SLOT_S, "improved")
    truth = Truth(slot, slot * SLOT_S, seen.team, [[0.0, 0.0]] * len(seen.team))

    def clock(k: int) -> Clock:
        return Clock(
            k,
            k * SLOT_S,
            team.owner(k),
            seen.team,
            k == seen.slots,
            slots=seen.slots,
            lockstep=seen.lockstep,
            run=run,
        )

    for _ in range(FORGED_EACH):
        rogue.put(keys.tx(3), protocol.encode(row, run), congestion_control=BLOCK)
        rogue.put(keys.estimate(3), protocol.encode(est, run), congestion_control=BLOCK)
        rogue.put(keys.clock, protocol.encode(clock(seen.slot + 500)), congestion_control=BLOCK)
        rogue.put(keys.clock, protocol.encode(clock(seen.slots)), congestion_control=BLOCK)
        rogue.put(keys.truth, protocol.encode(truth), congestion_control=BLOCK)
    token = rogue.liveliness().declare_token(keys.agent_token(3, "01"))
    time.sleep(0.3)
    token.undeclare()
