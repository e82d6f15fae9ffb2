"""The agent session driven event by event, with no Zenoh and no processes (as h11 tests its
connection with no sockets); and a team of sessions wired to the emulator's medium through an
in-memory lockstep link, which must reproduce the in-process simulator exactly."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from radio_emulator.medium import Exchange, Medium
from radio_emulator.scenarios import build_runs
from radio_emulator.simulation import Simulation
from rfloc_agent.config import AgentConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.messages import Clock, Estimate, OutOfPlaceError, RangeReply, Row, RxFrame
from rfloc_agent.session import (
    EARLY_QUERY_WAIT_S,
    AgentSession,
    PublishEstimate,
    PublishRow,
    SendRangeQuery,
    Stop,
    Warn,
)
from rfloc_agent.tdma import SLOT_S, Schedule

TEAM = (1, 2, 3)
SCHEDULE = Schedule(TEAM)
TIMEOUT_S = 2.0
SAME = 1e-12  # m, m^2: the session adds no arithmetic of its own


def clock(slot: int, end: bool = False, team: tuple[int, ...] = TEAM) -> Clock:
    return Clock(slot, slot * SLOT_S, Schedule(team).owner(slot), team, end)


def frame(src: int, slot: int, rssi: float = -50.0) -> RxFrame:
    d = {1: [0.0, 3.0, 4.0], 2: [3.0, 0.0, 5.0], 3: [4.0, 5.0, 0.0]}[src]
    var = [0.0 if k == src else 0.4 for k in TEAM]
    return RxFrame(Row(src, slot, TEAM, d, var), rssi)


def reply(slot: int, src: int, dst: int, tof_m: float = 3.3, rssi: float = -52.0) -> RangeReply:
    return RangeReply(slot, src, dst, tof_m, rssi)


def kinds(actions) -> list[str]:
    return [type(a).__name__ for a in actions]


def session(robot: int, **kwargs) -> AgentSession:
    return AgentSession(robot, AgentConfig(profile="paper"), seed=1, **kwargs)


# ---------------------------------------------------------------------------- one session
def test_the_owner_of_the_next_slot_sends_its_query_one_slot_early():
    s = session(2)
    actions = s.on_clock(clock(0))  # slot 0 is robot 1's, slot 1 robot 2's
    assert actions == [SendRangeQuery(0, 1, SCHEDULE.ranging_target(1), TIMEOUT_S + 10.0)]
    assert EARLY_QUERY_WAIT_S == 10.0 and s.stats.slots == 1


def test_a_robot_that_just_joined_in_its_own_slot_ranges_before_anything_else():
    s = session(1)
    actions = s.on_clock(clock(0))
    assert actions == [SendRangeQuery(0, 0, SCHEDULE.ranging_target(0), TIMEOUT_S)]
    assert s.on_range_reply(0, reply(0, 1, 2)) == []
    (row,) = s.on_range_end(0)
    assert isinstance(row, PublishRow) and row.row.src == 1 and row.row.slot == 0
    assert np.isfinite(row.row.var_m2[1]) and row.row.var_m2[2] == np.inf
    assert (s.stats.ranging_ok, s.stats.ranging_lost) == (1, 0)


def test_the_exchange_is_applied_after_the_slots_prediction_as_in_the_simulator():
    """Robot 2's query of slot 1 goes out at clock(0); its reply arrives after clock(1). The
    row equals that of a core to which the exchange is applied after start_slot(1)."""
    s = session(2)
    (early,) = s.on_clock(clock(0))
    s.on_frame(frame(1, 0))
    actions = s.on_clock(clock(1))
    assert kinds(actions) == ["PublishEstimate"]  # of slot 0; the row waits for the exchange
    assert actions[0].estimate.ids == (2,)  # alone: it cannot estimate yet
    s.on_range_reply(early.query, reply(1, 2, early.target))
    (row,) = s.on_range_end(early.query)
    by_hand = AgentCore(2, TEAM, AgentConfig(profile="paper"), seed=1)
    by_hand.start_slot(0, 0.0)
    by_hand.on_row(frame(1, 0).row, -50.0)
    by_hand.finish_slot()
    by_hand.start_slot(1, SLOT_S)
    by_hand.on_range(early.target, 3.3, -52.0)
    want = by_hand.own_row()
    np.testing.assert_allclose(row.row.d_m, want.d_m, rtol=0, atol=SAME)
    np.testing.assert_allclose(row.row.var_m2, want.var_m2, rtol=0, atol=SAME)


def test_a_lost_exchange_still_sends_the_row():
    s = session(1)
    (query,) = s.on_clock(clock(0))
    (row,) = s.on_range_end(query.query)  # the emulator stayed silent
    assert isinstance(row, PublishRow) and np.all(row.row.var_m2[1:] == np.inf)
    assert (s.stats.ranging_ok, s.stats.ranging_lost) == (0, 1)


def test_what_arrives_while_the_row_waits_is_handled_after_it_in_order():
    s = session(1)
    (query,) = s.on_clock(clock(0))
    assert s.on_frame(frame(2, 0)) == []
    assert s.on_clock(clock(1)) == []  # waits too: the row of slot 0 goes first
    assert s.core.slot == 0 and s.core.row_slot[1] == -1
    actions = s.on_range_end(query.query)
    assert kinds(actions) == ["PublishRow", "PublishEstimate"]
    assert actions[1].estimate.slot == 0
    assert s.core.slot == 1 and s.core.row_slot[1] == 0  # the frame, then clock(1)


def test_only_the_first_reply_of_the_querys_own_slot_counts():
    s = session(1)
    (query,) = s.on_clock(clock(0))
    saturated = -35.0  # skipped by the filter: the distance is the ToF's alone
    s.on_range_reply(query.query, reply(7, 1, 2, 99.0, saturated))  # another slot: ignored
    s.on_range_reply(query.query, reply(0, 1, 2, 3.3, saturated))
    s.on_range_reply(query.query, reply(0, 1, 2, 50.0, saturated))  # a second one: ignored
    (row,) = s.on_range_end(query.query)
    assert row.row.d_m[1] == pytest.approx(3.3 - AgentConfig().ranging.tof_bias_m, abs=SAME)
    assert s.on_range_end(query.query) == []  # ended once


def test_the_estimate_of_each_slot_is_published_at_the_next_clock():
    s = session(3)
    assert s.on_clock(clock(0)) == []
    s.on_frame(frame(1, 0))
    est, early = s.on_clock(clock(1))  # the estimate first: the early query must not delay it
    assert isinstance(est, PublishEstimate) and isinstance(early, SendRangeQuery)
    assert est.estimate.slot == 0 and est.estimate.ids == (3,) and early.slot == 2
    s.on_frame(frame(2, 1))
    (est,) = s.on_clock(clock(2))  # its own slot: the row waits for the exchange
    assert est.estimate.slot == 1 and est.estimate.ids == TEAM


def test_clocks_out_of_place_are_refused_and_change_nothing():
    s = session(2)
    s.on_clock(clock(3))
    with pytest.raises(OutOfPlaceError, match="clock 3 does not advance"):
        s.on_clock(clock(3))
    with pytest.raises(OutOfPlaceError, match="clock 1 does not advance"):
        s.on_clock(clock(1))
    with pytest.raises(OutOfPlaceError, match="robot 2 is not in the clock's team"):
        s.on_clock(clock(4, team=(1, 3, 4)))
    assert s.core.slot == 3 and s.stats.slots == 1
    assert kinds(s.on_clock(clock(4))) == ["PublishEstimate"]


def test_a_clock_of_another_team_starts_afresh():
    s = session(2)
    s.on_clock(clock(3))
    old = s.core
    actions = s.on_clock(clock(1, team=(2, 5)))  # need not advance: another team
    assert kinds(actions)[0] == "Warn" and "team changed" in actions[0].message
    assert "PublishEstimate" not in kinds(actions)  # the old team's slot is not finished
    assert s.core is not old and s.core.team == (2, 5) and s.core.slot == 1


def test_the_final_clock_publishes_the_last_estimate_then_stops():
    s = session(3)
    s.on_clock(clock(0))
    actions = s.on_clock(clock(1, end=True))
    assert kinds(actions) == ["PublishEstimate", "Stop"] and s.ended
    assert s.on_clock(clock(2)) == [] and s.on_frame(frame(1, 1)) == []


def test_the_emulator_gone_ends_the_outstanding_exchange():
    s = session(1)
    assert s.on_emulator_seen() == [] and s.emulator_present
    (query,) = s.on_clock(clock(0))
    actions = s.on_emulator_gone()
    assert isinstance(actions[0], Warn) and "emulator left" in actions[0].message
    assert kinds(actions[1:]) == ["PublishRow"] and s.stats.ranging_lost == 1
    assert not s.emulator_present
    assert s.on_range_end(query.query) == []  # Zenoh's own end, later, changes nothing


def test_a_stray_emulator_token_that_comes_and_goes_ends_nothing():
    s = session(1)
    s.on_emulator_seen()
    (query,) = s.on_clock(clock(0))
    s.on_emulator_seen()  # another client's token under alive/emulator/
    assert s.on_emulator_gone() == [] and s.emulator_present
    assert kinds(s.on_emulator_gone()) == ["Warn", "PublishRow"]  # the last one goes
    assert s.on_range_end(query.query) == []
    assert s.on_emulator_gone() == []  # more departures than arrivals change nothing


def test_an_early_query_of_a_slot_that_never_comes_is_abandoned():
    s = session(2)
    (early,) = s.on_clock(clock(0))  # for slot 1
    actions = s.on_clock(clock(4))  # slots 1-3 never came (robot 2 owns 4: a new query)
    assert kinds(actions) == ["SendRangeQuery", "PublishEstimate"]
    assert actions[0].slot == 4 and actions[0].timeout_s == TIMEOUT_S
    assert s.on_range_reply(early.query, reply(1, 2, early.target)) == []
    assert s.on_range_end(early.query) == []  # the row of slot 4 still waits for its own
    (row,) = s.on_range_end(actions[0].query)
    assert row.row.slot == 4


# ------------------------------------------------------------- a team over an in-memory link
class LockstepLink:
    """Sessions and a medium wired as the emulator wires them in lockstep: clock(k) to every
    agent, the held queries answered after it, the owner's row relayed, then clock(k + 1).
    Actions are delivered in the order they are produced (one FIFO link)."""

    def __init__(self, medium: Medium, sessions: dict[int, AgentSession]) -> None:
        self.medium = medium
        self.sessions = sessions
        self.estimates: dict[tuple[int, int], Estimate] = {}
        self.stopped: set[int] = set()
        self._pending: deque = deque()

    def run(self, slots: int) -> None:
        for k in range(slots):
            clock, released = self.medium.start_slot(k)
            self._deliver_clock(clock, released)
        clock, released = self.medium.finish()
        self._deliver_clock(clock, released)

    def _deliver_clock(self, clock: Clock, released) -> None:
        for rid, s in self.sessions.items():
            self._pending.extend((rid, a) for a in s.on_clock(clock))
        self._flush()
        for outcome in released:
            self._answer(outcome)
        self._flush()

    def _answer(self, outcome) -> None:
        rid, query = outcome.handle
        s = self.sessions[rid]
        if outcome.exchange is Exchange.ANSWERED:
            s.on_range_reply(query, outcome.reply)
        if outcome.exchange is not Exchange.HELD:
            self._pending.extend((rid, a) for a in s.on_range_end(query))

    def _flush(self) -> None:
        while self._pending:
            rid, action = self._pending.popleft()
            if isinstance(action, SendRangeQuery):
                outcome = self.medium.range_query(
                    rid, action.target, action.slot, (rid, action.query)
                )
                self._answer(outcome)
            elif isinstance(action, PublishRow):
                assert self.medium.check_row(rid, action.row)
                for dst, rssi in self.medium.deliveries(action.row):
                    s = self.sessions[dst]
                    self._pending.extend((dst, a) for a in s.on_frame(RxFrame(action.row, rssi)))
            elif isinstance(action, PublishEstimate):
                e = action.estimate
                assert (e.src, e.slot) not in self.estimates
                self.estimates[(e.src, e.slot)] = e
            elif isinstance(action, Stop):
                self.stopped.add(rid)
            else:
                raise AssertionError(f"unexpected {action}")


@pytest.mark.parametrize("profile", ["paper", "improved"])
def test_sessions_over_the_medium_reproduce_the_simulator(profile):
    spec = build_runs("paper", 1, 15.0, seed=3)[0]
    config = AgentConfig(profile=profile)
    team = spec.trajectory.ids
    sessions = {rid: AgentSession(rid, config, spec.seed) for rid in team}
    link = LockstepLink(Medium(spec, live=team), sessions)
    link.run(spec.slots)
    sim = Simulation(spec, config)
    reference = {(e.src, e.slot): e for k in range(spec.slots) for e in sim.step(k)}
    assert link.stopped == set(team)
    assert len(link.estimates) == spec.slots * len(team)
    for key, got in link.estimates.items():
        want = reference.get(key)
        if want is None:
            assert got.ids == (key[0],), key  # alone, before the robot can estimate
            continue
        assert got.ids == want.ids, key
        np.testing.assert_allclose(got.pos_m, want.pos_m, rtol=0, atol=SAME)
        np.testing.assert_allclose(got.cov_m2, want.cov_m2, rtol=0, atol=SAME)
    assert len(reference) > 0.9 * len(link.estimates)
    lost = sum(s.stats.ranging_lost for s in sessions.values())
    ok = sum(s.stats.ranging_ok for s in sessions.values())
    assert ok + lost == spec.slots and 0 < lost < 0.15 * spec.slots
