"""The agent session's parts on their own: the run following and clock sanity
(``RunFollowing``) and the one-agent-per-robot rule (``RobotClaim``); ``test_session.py``
drives them composed, through ``AgentSession``."""

from __future__ import annotations

import logging

import pytest
from test_session import OTHER_RUN, RUN, SLOT_S, clock

from rfloc_agent.session.actions import Log, SessionStats, Stop
from rfloc_agent.session.claim import CLAIM_WINDOW_S, RobotClaim
from rfloc_agent.session.runs import RunFollowing, Verdict
from rfloc_agent.wire.messages import OutOfPlaceError


def following() -> RunFollowing:
    runs = RunFollowing(SLOT_S, SessionStats())
    runs.emulator_seen(RUN)
    verdict, actions = runs.check(clock(0), 0.0)
    assert (verdict, actions) == (Verdict.NEW, []) and runs.run is None  # judged, not followed
    runs.follow(clock(0), 0.0)
    assert runs.run == RUN and runs.stats.runs == 1
    return runs


def test_a_clock_of_the_run_must_advance_by_one_slot_in_lockstep():
    runs = following()
    assert runs.check(clock(1), 0.05) == (Verdict.SAME, [])
    for bad, why in ((clock(1), "does not advance"), (clock(3), "2 slots ahead")):
        with pytest.raises(OutOfPlaceError, match=why):
            runs.check(bad, 0.1)
    assert runs.check(clock(2), 0.1) == (Verdict.SAME, [])  # the refused ones changed nothing


def test_in_realtime_a_gap_is_allowed_as_far_as_the_wall_time_went():
    runs = RunFollowing(SLOT_S, SessionStats())
    runs.emulator_seen(RUN)
    runs.follow(clock(0, lockstep=False), 0.0)
    with pytest.raises(OutOfPlaceError, match="4 slots ahead"):
        runs.check(clock(4, lockstep=False), 0.1)  # 0.1 s allows two slots
    verdict, (gap,) = runs.check(clock(3, lockstep=False), 0.1)
    assert verdict is Verdict.SAME and gap.level == logging.WARNING
    assert runs.stats.clock_gaps == 1


def test_a_second_emulator_is_reported_once_and_followed_once_the_first_is_gone():
    runs = following()
    runs.emulator_seen(OTHER_RUN)
    verdict, (error,) = runs.check(clock(0, run=OTHER_RUN), 0.0)
    assert verdict is Verdict.DROPPED and "two emulators" in error.message
    with pytest.raises(OutOfPlaceError, match="while run"):
        runs.check(clock(1, run=OTHER_RUN), 0.05)  # reported once
    assert runs.stats.foreign_clocks == 2
    assert runs.emulator_gone(RUN) is True  # the followed run lost its emulator
    verdict, (warning,) = runs.check(clock(2, run=OTHER_RUN), 0.1)
    assert verdict is Verdict.NEW and "is over" in warning.message
    runs.follow(clock(2, run=OTHER_RUN), 0.1)
    with pytest.raises(OutOfPlaceError, match="has ended"):
        runs.check(clock(3), 0.15)  # the first run's stray clocks


def test_after_the_emulator_came_back_any_gap_is_accepted_once():
    runs = following()
    assert runs.emulator_gone(RUN)
    runs.emulator_seen(RUN)
    assert runs.check(clock(40), 0.05)[0] is Verdict.SAME
    with pytest.raises(OutOfPlaceError, match="ahead"):
        runs.check(clock(45), 0.1)


def test_a_clock_unlike_its_run_or_without_its_emulator_is_refused():
    runs = following()
    with pytest.raises(OutOfPlaceError, match="the team of run"):
        runs.check(clock(1, team=(1, 2)), 0.05)
    with pytest.raises(OutOfPlaceError, match="slots in lockstep"):
        runs.check(clock(1, slots=7), 0.05)
    runs.emulator_gone(RUN)
    with pytest.raises(OutOfPlaceError, match="not live"):
        runs.check(clock(1), 0.05)
    with pytest.raises(OutOfPlaceError, match="not live"):
        RunFollowing().check(clock(0), 0.0)  # no emulator at all


def test_two_agents_started_at_once_settle_by_session_id_and_a_late_token_stops_none():
    small, large = RobotClaim(3, "0a"), RobotClaim(3, "ff")
    for claim in (small, large):
        claim.declared(5.0)
    (log,) = small.seen("ff", 5.5)
    assert isinstance(log, Log) and log.level == logging.ERROR and not small.yielded
    (stop,) = large.seen("0a", 5.5)
    assert stop == Stop(2, stop.message) and "yields" in stop.message and large.yielded
    late = RobotClaim(3, "ff")
    late.declared(5.0)
    (log,) = late.seen("0a", 5.0 + CLAIM_WINDOW_S + 0.1)
    assert isinstance(log, Log) and not late.yielded
    assert late.seen("0a", 9.0) == []  # said once
    late.gone("0a")
    assert len(late.seen("0a", 9.5)) == 1  # a token that comes back is news again
    assert late.seen("ff", 9.5) == []  # its own
