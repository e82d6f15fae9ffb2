"""Lockstep over Zenoh, one process per robot, reproduces the in-process simulator exactly
(docs/design.md §7); on loopback with a private port and key prefix per test."""

from __future__ import annotations

import numpy as np
import pytest
from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, running_team

from radio_emulator.tools.harness import EmulatorOptions
from radio_emulator.world.scenarios import build_runs


@pytest.mark.parametrize("profile, duration_s, seed", [("paper", 60.0, 3), ("improved", 20.0, 5)])
def test_lockstep_reproduces_the_in_process_simulator(tmp_path, profile, duration_s, seed):
    emulator = EmulatorOptions(scenario="paper", duration_s=duration_s, seed=seed)
    with running_team(tmp_path, emulator, ROBOTS, profile=profile) as (team, heard):
        done = team.wait(PROCESS_TIMEOUT_S)
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert heard.duplicates == 0
    spec = build_runs("paper", 1, duration_s, seed)[0]
    reference = in_process(duration_s, seed, profile)
    assert all(e.profile == profile for e in reference.values())
    assert_same_estimates(heard.estimates, reference, spec.slots)
    s = done.emulator_stats
    assert s["slots"] == spec.slots and s["missing_rows"] == 0 and not s["late_estimates"]
    # the emulator publishes the truth of every slot to whoever subscribes (here the test)
    truth = spec.trajectory.at_slots(spec.slots, spec.slot_s)
    assert sorted(heard.truth) == list(range(spec.slots))
    for k, t in heard.truth.items():
        assert t.ids == ROBOTS and t.t == pytest.approx(spec.slot_s * k, abs=1e-12)
        np.testing.assert_array_equal(t.pos_m, truth[k])
    # each process's CPU time of the run, start-up left out, is part of its whole CPU time
    assert 0 < s["run_cpu_s"] < done.usage["emulator"].cpu_s
    for rid, stats in done.agent_stats.items():
        assert stats["slots"] == spec.slots and sum(stats["drops"].values()) == 0, rid
        assert 0 < stats["run_cpu_s"] < done.usage[f"agent {rid}"].cpu_s, rid
