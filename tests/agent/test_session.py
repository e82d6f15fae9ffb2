"""The agent session driven event by event, with no Zenoh and no processes (as h11 tests its
connection with no sockets); and a team of sessions wired to the emulator's medium through an
in-memory lockstep link, which must reproduce the in-process simulator exactly."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from radio_emulator.evaluation.link import LockstepLink
from radio_emulator.evaluation.simulation import Simulation
from radio_emulator.world.medium import Medium
from radio_emulator.world.scenarios import build_runs
from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.session.actions import Log, PublishEstimate, PublishRow, SendRangeQuery
from rfloc_agent.session.agent import AgentSession
from rfloc_agent.session.claim import CLAIM_WINDOW_S
from rfloc_agent.session.slots import EARLY_QUERY_WAIT_S
from rfloc_agent.wire.messages import Clock, Estimate, OutOfPlaceError, RangeReply, Row, RxFrame
from rfloc_agent.wire.tdma import SLOT_S, Schedule

TEAM = (1, 2, 3)
SCHEDULE = Schedule(TEAM)
TIMEOUT_S = 2.0
SAME = 1e-12  # m, m^2: the session adds no arithmetic of its own
RUN = 0x5EED_0000_0000_0001
"""The run of the emulator that every test session sees live."""
OTHER_RUN = 0x0B0E_0000_0000_0002
SLOTS = 100
"""Length of the test runs [slots]."""


def clock(
    slot: int,
    end: bool = False,
    team: tuple[int, ...] = TEAM,
    run: int = RUN,
    slots: int = SLOTS,
    lockstep: bool = True,
) -> Clock:
    if end:
        slot = slots
    owner = Schedule(team).owner(slot)
    return Clock(slot, slot * SLOT_S, owner, team, end, slots=slots, lockstep=lockstep, run=run)


def frame(src: int, slot: int, rssi: float = -50.0, run: int = RUN) -> RxFrame:
    d = {1: [0.0, 3.0, 4.0], 2: [3.0, 0.0, 5.0], 3: [4.0, 5.0, 0.0]}[src]
    var = [0.0 if k == src else 0.4 for k in TEAM]
    return RxFrame(Row(src, slot, TEAM, d, var), rssi, run=run)


def reply(
    slot: int, src: int, dst: int, tof_m: float = 3.3, rssi: float = -52.0, run: int = RUN
) -> RangeReply:
    return RangeReply(slot, src, dst, tof_m, rssi, run=run)


def kinds(actions) -> list[str]:
    return [type(a).__name__ for a in actions if not isinstance(a, Log)]


def logs(actions, level: int | None = None) -> list[str]:
    return [a.message for a in actions if isinstance(a, Log) and level in (None, a.level)]


def step(s: AgentSession, c: Clock, received_s: float = 0.0) -> list:
    """``s.on_clock(c)``'s actions without its info-level logs ("following run ...")."""
    return [
        a for a in s.on_clock(c, received_s) if not (isinstance(a, Log) and a.level == logging.INFO)
    ]


def session(robot: int, **kwargs) -> AgentSession:
    """A session that has seen the liveliness token of run :data:`RUN`'s emulator."""
    s = AgentSession(robot, AgentConfig(profile="paper"), seed=1, **kwargs)
    assert s.on_emulator_seen(RUN) == []
    return s


# ---------------------------------------------------------------------------- one session
def test_the_owner_of_the_next_slot_sends_its_query_one_slot_early():
    s = session(2)
    actions = step(s, clock(0))  # slot 0 is robot 1's, slot 1 robot 2's
    assert actions == [SendRangeQuery(0, 1, SCHEDULE.ranging_target(1), TIMEOUT_S + 10.0)]
    assert EARLY_QUERY_WAIT_S == 10.0 and s.stats.slots == 1


def test_a_robot_that_just_joined_in_its_own_slot_ranges_before_anything_else():
    s = session(1)
    actions = step(s, clock(0))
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
    (early,) = step(s, clock(0))
    s.on_frame(frame(1, 0))
    actions = step(s, clock(1))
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
    (query,) = step(s, clock(0))
    (row,) = s.on_range_end(query.query)  # the emulator stayed silent
    assert isinstance(row, PublishRow) and np.all(row.row.var_m2[1:] == np.inf)
    assert (s.stats.ranging_ok, s.stats.ranging_lost) == (0, 1)


def test_what_arrives_while_the_row_waits_is_handled_after_it_in_order():
    s = session(1)
    (query,) = step(s, clock(0))
    assert s.on_frame(frame(2, 0)) == []
    assert step(s, clock(1)) == []  # waits too: the row of slot 0 goes first
    assert s.core.slot == 0 and s.core.row_slot[1] == -1
    actions = s.on_range_end(query.query)
    assert kinds(actions) == ["PublishRow", "PublishEstimate"]
    assert actions[1].estimate.slot == 0
    assert s.core.slot == 1 and s.core.row_slot[1] == 0  # the frame, then clock(1)


def test_only_the_first_reply_of_the_querys_own_slot_counts():
    s = session(1)
    (query,) = step(s, clock(0))
    saturated = -35.0  # skipped by the filter: the distance is the ToF's alone
    s.on_range_reply(query.query, reply(7, 1, 2, 99.0, saturated))  # another slot: ignored
    s.on_range_reply(query.query, reply(0, 1, 2, 3.3, saturated))
    s.on_range_reply(query.query, reply(0, 1, 2, 50.0, saturated))  # a second one: ignored
    (row,) = s.on_range_end(query.query)
    assert row.row.d_m[1] == pytest.approx(3.3 - AgentConfig().ranging.tof_bias_m, abs=SAME)
    assert s.on_range_end(query.query) == []  # ended once


def test_the_estimate_of_each_slot_is_published_at_the_next_clock():
    s = session(3)
    assert step(s, clock(0)) == []
    s.on_frame(frame(1, 0))
    est, early = step(s, clock(1))  # the estimate first: the early query must not delay it
    assert isinstance(est, PublishEstimate) and isinstance(early, SendRangeQuery)
    assert est.estimate.slot == 0 and est.estimate.ids == (3,) and early.slot == 2
    s.on_frame(frame(2, 1))
    (est,) = step(s, clock(2))  # its own slot: the row waits for the exchange
    assert est.estimate.slot == 1 and est.estimate.ids == TEAM


def test_clocks_out_of_place_are_refused_and_change_nothing():
    s = session(2)
    step(s, clock(3))
    with pytest.raises(OutOfPlaceError, match="clock 3 does not advance"):
        step(s, clock(3))
    with pytest.raises(OutOfPlaceError, match="clock 1 does not advance"):
        step(s, clock(1))
    with pytest.raises(OutOfPlaceError, match=r"the team of run .* is \[1, 2, 3\]"):
        step(s, clock(4, team=(1, 2, 4)))  # a run's team does not change
    with pytest.raises(OutOfPlaceError, match="has 100 slots in lockstep, not 500 in lockstep"):
        step(s, clock(4, slots=500))
    with pytest.raises(OutOfPlaceError, match="not 100 in realtime"):
        step(s, clock(4, lockstep=False))
    assert s.core.slot == 3 and s.stats.slots == 1
    assert kinds(step(s, clock(4))) == ["PublishEstimate"]


def test_in_lockstep_a_clock_that_skips_a_slot_is_dropped_not_adopted():
    s = session(3)
    step(s, clock(10), received_s=100.0)
    with pytest.raises(OutOfPlaceError, match="clock 99 is 89 slots ahead of clock 10"):
        step(s, clock(99), received_s=100.01)  # a forged far-ahead clock
    with pytest.raises(OutOfPlaceError, match="clock 100 is 90 slots ahead"):
        step(s, clock(0, end=True), received_s=100.01)  # a forged final clock
    with pytest.raises(OutOfPlaceError, match="2 slots ahead"):
        step(s, clock(12), received_s=160.0)  # however long it took: one slot at a time
    assert s.core.slot == 10 and s.stats.clock_gaps == 0
    assert kinds(step(s, clock(11), received_s=160.0)) == ["PublishEstimate"]


def drive(s: AgentSession, slots: int, lockstep: bool, waits_s: dict[int, float]) -> list:
    """Run ``s`` through clocks 0 .. ``slots - 1``, one slot apart, with every team mate's
    frame in its own slot and the session's own exchanges lost; clock ``k`` is handed to the
    session ``waits_s.get(k, 0)`` s after its reception. Returns the estimates published."""
    estimates, queries = [], {}

    def carry_out(actions):
        for a in actions:
            if isinstance(a, SendRangeQuery):
                queries[a.slot] = a.query
            elif isinstance(a, PublishEstimate):
                estimates.append(a.estimate)

    for k in range(slots):
        received = k * SLOT_S
        carry_out(s.on_clock(clock(k, lockstep=lockstep), received, received + waits_s.get(k, 0)))
        owner = SCHEDULE.owner(k)
        if owner != s.robot_id:
            carry_out(s.on_frame(frame(owner, k)))
        elif k in queries:
            carry_out(s.on_range_end(queries.pop(k)))
    return estimates


BEHIND_S = 0.5 * SLOT_S
"""How long a clock may wait in the agent before the agent counts as behind real time (the
session's BEHIND_SLOTS of one slot)."""


@pytest.mark.parametrize("wait_s", [0.0, 0.9 * BEHIND_S])
def test_a_clock_handled_within_half_a_slot_of_its_arrival_finishes_a_measured_slot(wait_s):
    estimates = drive(session(3), 8, lockstep=False, waits_s={7: wait_s})
    assert estimates[-1].slot == 6 and estimates[-1].measured == TEAM


def test_in_realtime_an_agent_behind_real_time_finishes_its_slot_with_a_prediction_only():
    """Clock 7 waited more than half a slot in the agent: slot 6's estimate is the tracker's
    prediction (no robot measured, covariances grown by the process noise), the next clock on
    time measures again, and the stats count the one predicted estimate."""
    on_time = drive(session(3), 9, lockstep=False, waits_s={})
    s = session(3)
    late = drive(s, 9, lockstep=False, waits_s={7: 1.1 * BEHIND_S})
    assert [e.slot for e in late] == [e.slot for e in on_time]
    predicted, measured = late[-2], late[-1]
    assert predicted.slot == 6 and predicted.measured == () and on_time[-2].measured == TEAM
    assert measured.slot == 7 and measured.measured == TEAM
    before = late[-3]  # slot 5, measured: the prediction starts from it and only grows
    assert before.measured == TEAM
    for i, rid in enumerate(predicted.ids):
        if rid != 3:  # self sits at the origin, without covariance
            assert np.trace(predicted.cov_m2[i]) > np.trace(before.cov_m2[i])
    assert s.stats.predicted_only == 1


def test_in_lockstep_a_clock_that_waited_still_finishes_a_measured_slot():
    """Lockstep is deterministic: how long a clock waited changes nothing."""
    s = session(3)
    estimates = drive(s, 8, lockstep=True, waits_s={7: 10 * SLOT_S})
    assert estimates[-1].slot == 6 and estimates[-1].measured == TEAM
    assert s.stats.predicted_only == 0


def test_in_realtime_a_gap_that_the_elapsed_time_explains_is_accepted_and_logged():
    s = session(3)
    step(s, clock(10, lockstep=False), received_s=100.0)
    with pytest.raises(OutOfPlaceError, match="clock 99 is 89 slots ahead"):
        step(s, clock(99, lockstep=False), received_s=100.05)
    # after 15 s without a clock (a link down): 300 slots went by
    actions = step(s, clock(310, lockstep=False), received_s=115.0)
    assert kinds(actions) == ["PublishEstimate", "SendRangeQuery"] and s.core.slot == 310
    assert logs(actions, logging.WARNING) == ["clock gap: 299 slot(s) after 10 missed"]
    assert s.stats.clock_gaps == 1
    with pytest.raises(OutOfPlaceError, match="ahead"):
        step(s, clock(313, lockstep=False), received_s=115.05)  # one slot's time: 2, not 3
    actions = step(s, clock(312, lockstep=False), received_s=115.05)
    assert [a.estimate.slot for a in actions if isinstance(a, PublishEstimate)] == [310]


def test_after_a_reconnection_the_runs_next_clock_may_be_any_number_of_slots_ahead():
    s = session(2)
    step(s, clock(10))
    s.on_emulator_gone(RUN)  # the link to the router broke
    with pytest.raises(OutOfPlaceError, match="whose emulator is not live"):
        step(s, clock(11))  # while it is gone, nothing of the run is followed
    s.on_emulator_seen(RUN)  # reconnected: the emulator went on without this robot
    with pytest.raises(OutOfPlaceError, match="does not advance"):
        step(s, clock(10))  # refused: it leaves the reconnection's allowance
    actions = step(s, clock(75))
    assert kinds(actions) == ["PublishEstimate", "SendRangeQuery"] and s.core.slot == 75
    assert logs(actions, logging.WARNING) == ["clock gap: 64 slot(s) after 10 missed"]
    with pytest.raises(OutOfPlaceError, match="2 slots ahead"):
        step(s, clock(77))  # then lockstep's rule again


def test_a_clock_of_a_run_without_a_live_emulator_is_dropped():
    s = AgentSession(2, AgentConfig(profile="paper"))
    with pytest.raises(OutOfPlaceError, match="whose emulator is not live"):
        step(s, clock(0))
    assert s.run is None and s.core is None
    s.on_emulator_seen(RUN)
    step(s, clock(1))
    assert s.run == RUN and s.stats.runs == 1


def test_a_second_emulator_is_reported_once_and_its_clocks_change_nothing():
    s = session(3)
    step(s, clock(0))
    s.on_frame(frame(1, 0))
    s.on_emulator_seen(OTHER_RUN)
    actions = step(s, clock(0, run=OTHER_RUN))
    assert kinds(actions) == [] and s.stats.foreign_clocks == 1
    (error,) = logs(actions, logging.ERROR)
    assert "two emulators" in error and f"{RUN:016x}" in error and f"{OTHER_RUN:016x}" in error
    with pytest.raises(OutOfPlaceError, match="while run"):
        step(s, clock(1, run=OTHER_RUN))  # said once; then dropped as any bad message
    with pytest.raises(OutOfPlaceError, match="frame of run 0b0e"):
        s.on_frame(frame(2, 0, run=OTHER_RUN))  # the other run's frames: dropped
    assert s.core.row_slot[2] == -1
    est, _ = step(s, clock(1))  # the run followed goes on (then robot 3's early query)
    assert est.estimate.slot == 0 and est.run == RUN and s.run == RUN


def test_when_the_emulator_is_gone_a_new_run_starts_afresh_and_estimates_at_once():
    s = session(3)
    for k in range(5):
        step(s, clock(k))
    old = s.core
    assert logs(s.on_emulator_gone(RUN), logging.WARNING)  # the emulator was SIGKILLed
    s.on_emulator_seen(OTHER_RUN)  # and started again: a new run from slot 0
    actions = s.on_clock(clock(0, run=OTHER_RUN))
    assert any("following run" in m for m in logs(actions, logging.INFO))
    assert "PublishEstimate" not in kinds(actions)  # the old run's slot is not finished
    assert s.run == OTHER_RUN and s.core is not old and s.core.slot == 0
    est, _ = step(s, clock(1, run=OTHER_RUN))  # its estimate a slot after the first clock
    assert est.estimate.slot == 0 and est.run == OTHER_RUN
    with pytest.raises(OutOfPlaceError, match="which has ended"):
        step(s, clock(6))  # the old run, should it come back, is over for this session
    assert s.stats.runs == 2


def test_the_final_clock_publishes_the_last_estimate_then_waits_for_the_next_run():
    s = session(3)
    step(s, clock(SLOTS - 1))
    actions = s.on_clock(clock(0, end=True))
    assert kinds(actions) == ["PublishEstimate"] and not s.stopped
    assert "waiting for the next run" in logs(actions, logging.INFO)[0]
    with pytest.raises(OutOfPlaceError, match="after its end"):
        step(s, clock(3))  # the ended run's clocks: dropped
    assert s.on_frame(frame(1, 1)) == []
    s.on_emulator_seen(OTHER_RUN)  # the next run, with its emulator still up from the last
    step(s, clock(0, run=OTHER_RUN))
    assert s.run == OTHER_RUN and s.core.slot == 0 and s.stats.runs == 2


def test_with_exit_at_end_the_final_clock_stops_the_session():
    s = session(3, exit_at_end=True)
    step(s, clock(SLOTS - 1))
    actions = step(s, clock(0, end=True))
    assert kinds(actions) == ["PublishEstimate", "Stop"] and actions[-1].status == 0
    assert s.stopped
    assert step(s, clock(0, run=RUN + 1)) == [] and s.on_frame(frame(1, 1)) == []


def test_a_robot_outside_the_runs_team_stops_with_status_2_naming_the_team():
    s = session(4)
    (stop,) = step(s, clock(0))
    assert stop.status == 2 and "robot 4 is not in the team [1, 2, 3]" in stop.message
    assert s.stopped and s.core is None


def test_replies_of_another_run_do_not_count():
    s = session(1)
    (query,) = step(s, clock(0))
    with pytest.raises(OutOfPlaceError, match="ranging reply of run 0b0e"):
        s.on_range_reply(query.query, reply(0, 1, 2, run=OTHER_RUN))
    (row,) = s.on_range_end(query.query)
    assert row.run == RUN and s.stats.ranging_lost == 1


def test_the_emulator_gone_ends_the_outstanding_exchange():
    s = session(1)
    assert s.emulator_present
    (query,) = step(s, clock(0))
    actions = s.on_emulator_gone(RUN)
    assert "emulator of run" in logs(actions, logging.WARNING)[0]
    assert kinds(actions) == ["PublishRow"] and s.stats.ranging_lost == 1
    assert not s.emulator_present
    assert s.on_range_end(query.query) == []  # Zenoh's own end, later, changes nothing


def test_a_stray_emulator_token_that_comes_and_goes_ends_nothing():
    s = session(1)
    (query,) = step(s, clock(0))
    s.on_emulator_seen(RUN)  # another client's token under the same key
    assert s.on_emulator_gone(RUN) == [] and s.emulator_present
    assert s.on_emulator_gone(OTHER_RUN) == []  # never seen: changes nothing
    assert kinds(s.on_emulator_gone(RUN)) == ["PublishRow"]  # the last one goes
    assert s.on_range_end(query.query) == []
    assert s.on_emulator_gone(RUN) == []  # more departures than arrivals change nothing


def test_of_two_agents_started_at_once_for_one_robot_the_larger_session_yields():
    small, large = session(2, session_id="0a"), session(2, session_id="ff01")
    small.on_token_declared(10.0)
    large.on_token_declared(10.3)
    assert small.on_agent_seen("0a", 10.0) == [] and large.on_agent_seen("ff01", 10.3) == []
    (stop,) = large.on_agent_seen("0a", 10.3)  # their own tokens change nothing; a rival's
    assert stop.status == 2 and "another agent claims robot 2 (session 0a)" in stop.message
    assert large.stopped and step(large, clock(0)) == []
    actions = small.on_agent_seen("ff01", 10.4)
    assert kinds(actions) == [] and "should yield" in logs(actions, logging.ERROR)[0]
    assert small.on_agent_seen("ff01", 10.5) == []  # said once
    assert not small.stopped and small.on_agent_gone("ff01") == []


def test_a_token_claiming_the_robot_later_stops_no_running_agent():
    s = session(2, session_id="ff01")
    s.on_token_declared(10.0)
    step(s, clock(0))
    actions = s.on_agent_seen("01", 10.0 + CLAIM_WINDOW_S + 0.1)  # forged, or a late starter
    assert kinds(actions) == [] and not s.stopped
    assert "another agent claims robot 2 (session 01)" in logs(actions, logging.ERROR)[0]
    assert kinds(step(s, clock(1))) == ["PublishEstimate"]


def test_an_early_query_of_a_slot_that_never_comes_is_abandoned():
    s = session(2)
    (early,) = step(s, clock(0, lockstep=False))  # for slot 1
    # realtime, 0.2 s later: slots 1-3 never came (robot 2 owns 4: a new query)
    gap, *actions = step(s, clock(4, lockstep=False), received_s=0.2)
    assert gap == Log(logging.WARNING, "clock gap: 3 slot(s) after 0 missed")
    assert kinds(actions) == ["SendRangeQuery", "PublishEstimate"]
    assert actions[0].slot == 4 and actions[0].timeout_s == TIMEOUT_S
    assert s.on_range_reply(early.query, reply(1, 2, early.target)) == []
    assert s.on_range_end(early.query) == []  # the row of slot 4 still waits for its own
    (row,) = s.on_range_end(actions[0].query)
    assert row.row.slot == 4


# ------------------------------------------------------------- a team over an in-memory link
def pipeline(spec, config: AgentConfig) -> dict[tuple[int, int], Estimate]:
    """The paper's per-slot pipeline (Fig. 2) on bare cores, with no session: every core
    starts the slot, the owner ranges the target it chose two slots before, broadcasts its row,
    every core finishes the slot. The reference for the session protocol's early queries,
    held exchanges and backlogs, which must change no estimate."""
    medium = Medium(spec, live=spec.trajectory.ids)
    schedule = medium.schedule
    cores = {r: AgentCore(r, schedule.team, config, seed=spec.seed) for r in schedule.team}
    targets: dict[int, int] = {}
    out = {}
    for k in range(spec.slots):
        clock, _ = medium.start_slot(k)
        for core in cores.values():
            core.start_slot(k, clock.t)
        target = targets.pop(k, schedule.ranging_target(k))
        reply = medium.exchange(k, clock.owner, target)
        if reply is not None:
            cores[clock.owner].on_range(target, reply.tof_m, reply.rssi_dbm)
        row = cores[clock.owner].own_row()
        for rid, rssi in medium.deliveries(row):
            cores[rid].on_row(row, rssi)
        for core in cores.values():
            estimate = core.finish_slot()
            if estimate is not None:
                out[(estimate.src, k)] = estimate
        targets[k + 2] = cores[schedule.owner(k + 2)].ranging_target(k + 2)
    return out


@pytest.mark.parametrize(
    "profile, schedule",
    [("paper", "round-robin"), ("improved", "round-robin"), ("improved", "neediest")],
)
def test_sessions_over_the_medium_reproduce_the_simulator(profile, schedule):
    spec = build_runs("paper", 1, 15.0, seed=3)[0]
    config = AgentConfig(profile=profile, ranging_schedule=schedule)
    team = spec.trajectory.ids
    sessions = {rid: AgentSession(rid, config, spec.seed, exit_at_end=True) for rid in team}
    medium = Medium(spec, live=team, run=RUN)
    link = LockstepLink(medium, sessions)
    targets = {}
    published = []
    for k in range(spec.slots):
        published += link.slot(k)
        targets.update(link.targets)
    published += link.finish()
    targets.update(link.targets)
    estimates = {(e.src, e.slot): e for e in published}
    assert len(estimates) == len(published) == spec.slots * len(team)  # one per robot and slot
    reference = pipeline(spec, config)
    assert set(link.stopped) == set(team) and all(s.status == 0 for s in link.stopped.values())
    for key, got in estimates.items():
        want = reference.get(key)
        if want is None:
            assert got.ids == (key[0],), key  # alone, before the robot can estimate
            continue
        assert got.ids == want.ids, key
        np.testing.assert_array_equal(got.pos_m, want.pos_m)
        np.testing.assert_array_equal(got.cov_m2, want.cov_m2)
    assert sim_estimates(spec, config) == {
        k: (e.ids, e.pos_m.tobytes())
        for k, e in ((k, e) for k, e in estimates.items() if len(e.ids) > 1)
    }
    assert len(reference) > 0.9 * len(estimates)
    lost = sum(s.stats.ranging_lost for s in sessions.values())
    ok = sum(s.stats.ranging_ok for s in sessions.values())
    assert ok + lost == spec.slots and 0 < lost < 0.15 * spec.slots
    assert sorted(targets) == list(range(spec.slots + 1))  # and one for after the end
    out_of_turn = sum(t != medium.schedule.ranging_target(k) for k, t in targets.items())
    if schedule == "round-robin":
        assert out_of_turn == 0
    else:  # the owners chose: the simulator's estimates above hold only if it chose the same
        assert out_of_turn > 0.2 * spec.slots


def sim_estimates(spec, config: AgentConfig) -> dict:
    """The in-process simulator's estimates with team mates: ids and positions' bytes."""
    return {
        (e.src, e.slot): (e.ids, e.pos_m.tobytes()) for e in Simulation(spec, config).estimates()
    }
