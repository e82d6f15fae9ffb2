"""A robot's agent killed mid-run: the others keep estimating, and the restarted agent
estimates again within two TDMA rounds."""

from __future__ import annotations

from reference import ROBOTS
from teams import PROCESS_TIMEOUT_S, running_team, wait_for

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions
from rfloc_agent.wire.tdma import SLOT_S

SEED = 6


def test_a_robot_dies_and_rejoins(tmp_path):
    duration = 120.0  # room for the restarted process to start (a few seconds of wall time)
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=SEED, deadline_s=0.5)
    with running_team(tmp_path, emulator, ROBOTS) as (team, heard):

        def wait_slot(slot: int) -> None:
            wait_for(lambda: heard.latest_slot() >= slot, f"slot {slot}", timeout_s=120)

        wait_slot(300)
        team.kill(3)
        killed_at = heard.latest_slot()
        wait_slot(killed_at + 100)
        team.start_agent(AgentOptions(3, seed=SEED))
        done = team.wait(PROCESS_TIMEOUT_S)
    assert done.exit_codes["emulator"] == 0 and not done.failed, done.exit_codes
    slots = round(duration / SLOT_S)
    last = slots - 1
    assert done.emulator_stats["slots"] == slots
    for rid in (1, 2, 4, 5):  # the others kept estimating
        assert all((rid, k) in heard.estimates for k in range(killed_at + 1, last + 1)), rid
        late = heard.estimates[(rid, killed_at + 150)]
        assert len(late.ids) >= 4
    rejoined = sorted(k for r, k in heard.estimates if r == 3 and k > killed_at)
    assert rejoined, "robot 3 never came back"
    first = rejoined[0]
    estimating = [k for k in rejoined if len(heard.estimates[(3, k)].ids) >= 3]
    assert estimating and estimating[0] - first <= 2 * len(ROBOTS), (first, estimating[:3])
