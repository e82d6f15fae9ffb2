"""Runs and who may take part in them, over Zenoh: forged clocks and a second emulator change
nothing; a second agent for a robot, or an agent outside the team, exits with status 2; agents
outlive runs and follow an emulator that is killed and started again (docs/design.md §2)."""

from __future__ import annotations

import time

import numpy as np
import zenoh
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, WAIT_S, client, last_clock, running_team, wait_for

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Clock, Estimate
from rfloc_agent.wire.tdma import SLOT_S, Schedule

BLOCK = zenoh.CongestionControl.BLOCK
FORGED_EACH = 5
"""How many times each forged message is sent."""
OTHER_RUN = 0x0BAD_0000_0000_0001
UNSEEN_RUN = 0x0BAD_0000_0000_0002
CLAIM_WAIT_S = 1.0
"""How long the tests' late agents wait for another agent of their robot to go [s]."""
STALE_TOKEN_S = 2.0
"""How long a stale token of robot 3 outlives the start of robot 3's new agent [s]."""


def forge(fuzzer, keys: protocol.Keys, seen: Clock) -> int:
    """Forged clocks of the run (far ahead, its final clock, one with a mismatched length),
    clocks of a run without an emulator and of a second emulator with a live token, and a
    forged estimate ahead of the run; returns how many clocks were put."""
    team = Schedule(seen.team)

    def clock(slot: int, run: int = seen.run, slots: int = seen.slots) -> bytes:
        c = Clock(
            slot,
            slot * SLOT_S,
            team.owner(slot),
            seen.team,
            slot == slots,
            slots=slots,
            lockstep=seen.lockstep,
            run=run,
        )
        return protocol.encode(c)

    ahead = min(seen.slot + 1000, seen.slots - 1)
    forged = [
        clock(ahead),
        clock(seen.slots),  # the final clock, long before its time
        clock(10**9, slots=10**9 + 1),  # far ahead, in a run of another length
        clock(seen.slot + 3, run=UNSEEN_RUN),  # no emulator of that run is live
    ]
    for payload in forged * FORGED_EACH:
        fuzzer.put(keys.clock, payload, congestion_control=BLOCK)
    token = fuzzer.liveliness().declare_token(keys.emulator_token(OTHER_RUN))
    try:
        time.sleep(0.2)
        for k in range(FORGED_EACH):  # a second emulator's clocks, its token live
            fuzzer.put(keys.clock, clock(k, run=OTHER_RUN), congestion_control=BLOCK)
        time.sleep(0.2)
    finally:
        token.undeclare()
    slot = min(seen.slot + 1000, seen.slots - 1)  # not finished: it would shadow the real one
    est = Estimate.alone(3, slot, slot * SLOT_S, "improved")
    fuzzer.put(keys.estimate(3), protocol.encode(est, seen.run), congestion_control=BLOCK)
    return len(forged) * FORGED_EACH


def test_forged_clocks_and_a_second_emulator_change_nothing_in_lockstep(tmp_path):
    duration, seed = 120.0, 8
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    with running_team(tmp_path, emulator, ROBOTS) as (team, heard):
        keys = protocol.Keys(team.prefix)
        fuzzer = client(team.endpoint, team)
        try:
            wait_for(lambda: heard.latest_slot() >= 50, "estimates")
            seen = last_clock(fuzzer, keys)
            dropped = forge(fuzzer, keys, seen)
            assert team.emulator.poll() is None  # every forged message met a running team
            done = team.wait(PROCESS_TIMEOUT_S)
        finally:
            fuzzer.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert_same_estimates(heard.estimates, in_process(duration, seed), round(duration / SLOT_S))
    for rid in ROBOTS:
        stats = done.agent_stats[rid]
        # every forged clock dropped; of the second emulator's, the first is reported (once)
        # and the rest dropped as well
        assert stats["runs"] == 1 and stats["foreign_clocks"] == FORGED_EACH, (rid, stats)
        assert sum(stats["drops"].values()) == dropped + FORGED_EACH - 1, (rid, stats)
        log = team.agent(rid).log.read_text()
        assert log.count("two emulators publish on the team") == 1, rid
        assert f"{seen.run:016x}" in log and f"{OTHER_RUN:016x}" in log
    s = done.emulator_stats
    assert s["run"] == f"{seen.run:016x}" and s["drops_total"] == 1  # the forged estimate
    assert f"another emulator (run {OTHER_RUN:016x})" in team.emulator.log.read_text()


def test_forged_clocks_leave_no_gap_over_two_slots_in_realtime(tmp_path):
    duration, seed = 12.0, 2
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed, mode="realtime")
    with running_team(tmp_path, emulator, ROBOTS, range_timeout_s=0.03) as (team, heard):
        keys = protocol.Keys(team.prefix)
        fuzzer = client(team.endpoint, team)
        try:
            wait_for(lambda: heard.latest_slot() >= 40, "estimates")
            seen = last_clock(fuzzer, keys)
            forge(fuzzer, keys, seen)
            done = team.wait(PROCESS_TIMEOUT_S)
        finally:
            fuzzer.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    slots = round(duration / SLOT_S)
    for rid in ROBOTS:
        got = sorted(k for r, k in heard.estimates if r == rid)
        assert got[-1] == slots - 1, rid  # to the run's end
        gaps = np.diff([k for k in got if k >= seen.slot - 5])
        assert gaps.max() <= 2, (rid, gaps.max())
        assert done.agent_stats[rid]["foreign_clocks"] >= 1


def test_a_second_agent_for_a_robot_and_an_agent_outside_the_team_exit_with_status_2(tmp_path):
    duration, seed = 60.0, 9
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    with running_team(tmp_path, emulator, ROBOTS) as (team, heard):
        wait_for(lambda: heard.latest_slot() >= 20, "estimates")
        second = team.start_agent(
            AgentOptions(3, seed=seed, claim_wait_s=CLAIM_WAIT_S), name="second-3"
        )
        outsider = team.start_agent(AgentOptions(9, seed=seed), name="outsider-9")
        assert second.wait(WAIT_S) == 2 and outsider.wait(WAIT_S) == 2
        assert team.emulator.poll() is None  # the team goes on meanwhile
        done = team.wait(PROCESS_TIMEOUT_S)
    assert "robot 3 already has an agent" in second.log.read_text()
    assert f"still live after {CLAIM_WAIT_S:g} s" in second.log.read_text()
    assert "robot 9 is not in the team [1, 2, 3, 4, 5]" in outsider.log.read_text()
    team_codes = [done.exit_codes[name] for name in ("emulator", *(f"agent {r}" for r in ROBOTS))]
    assert set(team_codes) == {0}, done.exit_codes
    assert_same_estimates(heard.estimates, in_process(duration, seed), round(duration / SLOT_S))


def test_an_agent_waits_for_a_stale_token_of_its_robot_to_go(tmp_path):
    """Robot 3's computer lost power: its agent's token stays at the router until the lease
    ends. The agent started in its place (by systemd) waits for it instead of exiting 2."""
    emulator = EmulatorOptions(scenario="paper", duration_s=20.0, seed=2, mode="realtime")
    others = tuple(r for r in ROBOTS if r != 3)
    with running_team(tmp_path, emulator, others, range_timeout_s=0.03) as (team, heard):
        keys = protocol.Keys(team.prefix)
        ghost = client(team.endpoint, team)
        try:
            stale = ghost.liveliness().declare_token(keys.agent_token(3, "0dead"))
            wait_for(lambda: heard.latest_slot() >= 20, "estimates")
            late = team.start_agent(
                AgentOptions(3, seed=2, range_timeout_s=0.03, claim_wait_s=3 * STALE_TOKEN_S),
                name="replacement-3",
            )
            wait_for(lambda: "waiting up to" in late.log.read_text(), "the replacement to wait")
            time.sleep(STALE_TOKEN_S)
            stale.undeclare()
            wait_for(lambda: any(r == 3 for r, _ in heard.estimates), "robot 3's estimates")
            done = team.wait(PROCESS_TIMEOUT_S)
            assert late.wait(WAIT_S) == 0
        finally:
            ghost.close()
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert "waiting up to 6 s for it to go" in late.log.read_text()


def test_of_two_agents_started_at_once_for_one_robot_exactly_one_runs(tmp_path):
    emulator = EmulatorOptions(scenario="paper", duration_s=10.0, seed=1)
    others = tuple(r for r in ROBOTS if r != 3)
    with running_team(tmp_path, emulator, others) as (team, heard):
        twin = AgentOptions(3, seed=1, claim_wait_s=0.0)  # the run lasts less than 1 s
        twins = [team.start_agent(twin, name=f"twin-{k}") for k in (1, 2)]
        wait_for(lambda: any(t.poll() is not None for t in twins), "one twin to yield")
        done = team.wait(PROCESS_TIMEOUT_S)
        codes = sorted(t.wait(WAIT_S) for t in twins)
    assert codes == [0, 2], codes  # one ran the whole run, the other yielded
    assert done.exit_codes["emulator"] == 0 and done.emulator_stats["slots"] == 200
    assert {r for r, _ in heard.estimates} == set(ROBOTS)


def test_agents_outlive_runs_and_follow_an_emulator_killed_and_started_again(tmp_path):
    duration, seed = 20.0, 5
    first = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    with running_team(tmp_path, first, ROBOTS, exit_at_end=False) as (team, heard):
        # run A: to its end; the agents stay for the next run
        done = team.wait(PROCESS_TIMEOUT_S, agent_timeout_s=0.0)
        assert done.exit_codes["emulator"] == 0
        run_a = int(done.emulator_stats["run"], 16)
        assert all(team.agent(r).poll() is None for r in ROBOTS)
        # run B: the same scenario again, killed mid-run
        team.restart_emulator()
        wait_for(lambda: len(heard.first_clock) == 2, "run B")
        run_b = next(r for r in heard.first_clock if r != run_a)
        wait_for(lambda: max((k for _, k in heard.by_run.get(run_b, {})), default=-1) >= 150, "B")
        team.kill_emulator()
        # run C: realtime, started on the same port
        team.restart_emulator(
            EmulatorOptions(scenario="paper", duration_s=5.0, seed=seed, mode="realtime")
        )
        done = team.wait(PROCESS_TIMEOUT_S, agent_timeout_s=0.0)
        assert done.exit_codes["emulator"] == 0
        run_c = int(done.emulator_stats["run"], 16)
        assert all(team.agent(r).poll() is None for r in ROBOTS)  # still waiting for the next
        team.stop()
        final = team.result()
    stopped = {r: final.exit_codes[f"agent {r}"] for r in ROBOTS}
    assert set(stopped.values()) == {0}, stopped  # SIGTERM: a clean stop
    slots = round(duration / SLOT_S)
    assert_same_estimates(heard.by_run[run_a], in_process(duration, seed), slots)
    # run B, by agents that had run A, starts afresh: the same estimates as run A's
    b = heard.by_run[run_b]
    assert_same_estimates(b, in_process(duration, seed), 150)
    # run C: every robot estimates again within 2 slots of the run's first clock
    k0 = heard.first_clock[run_c]
    for rid in ROBOTS:
        first_estimate = min(k for r, k in heard.by_run[run_c] if r == rid)
        assert first_estimate <= k0 + 1, (rid, k0, first_estimate)
    for rid in ROBOTS:
        stats = final.agent_stats[rid]
        assert stats["runs"] == 3, (rid, stats)
