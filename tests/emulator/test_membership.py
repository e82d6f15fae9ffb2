"""Who takes part in a run, from liveliness tokens (``radio_emulator/emulator/membership.py``):
robots join and leave with their agents, two agents of one robot and a second emulator are
errors said once, and a robot outside the team is refused."""

from __future__ import annotations

import logging

import pytest

from radio_emulator.emulator.membership import OTHER_EMULATORS_KEPT, Membership
from radio_emulator.world.medium import Medium
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.wire.messages import OutOfPlaceError

RUN = 0xABC


def membership() -> Membership:
    spec = build_runs("paper", 1, 2.0, seed=1)[0]
    return Membership(Medium(spec, run=RUN), RUN)


def test_a_robot_joins_with_its_first_agent_and_leaves_with_its_last():
    m = membership()
    assert m.agent_appeared(3, "aa") == [(logging.INFO, "robot 3 joined")]
    assert 3 in m.medium.live
    (error,) = m.agent_appeared(3, "bb")  # a second agent of robot 3
    assert error[0] == logging.ERROR and "sessions aa, bb" in error[1]
    assert m.agent_left(3, "aa") == []  # robot 3 still has an agent
    assert m.agent_left(3, "zz") == []  # a token never seen to appear changes nothing
    assert m.agent_left(3, "bb") == [(logging.WARNING, "robot 3 left")]
    assert 3 not in m.medium.live


def test_a_robot_outside_the_team_is_refused():
    with pytest.raises(OutOfPlaceError, match="not in the team"):
        membership().agent_appeared(9, "aa")


def test_another_emulator_is_reported_once_and_this_ones_token_not_at_all():
    m = membership()
    assert m.emulator_appeared(RUN) == []
    (error,) = m.emulator_appeared(0x77)
    assert error[0] == logging.ERROR and "another emulator (run" in error[1]
    assert m.emulator_appeared(0x77) == []
    for run in range(1000, 1000 + 2 * OTHER_EMULATORS_KEPT):  # a forger of many runs
        m.emulator_appeared(run)
    assert len(m._emulators) == OTHER_EMULATORS_KEPT  # bounded memory
