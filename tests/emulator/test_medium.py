"""The emulator's medium without Zenoh or processes: the clock, what a ranging query gives
(answered, lost, held, ended, refused), who receives a row and with what RSSI, membership."""

from __future__ import annotations

import numpy as np
import pytest

from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.medium import Exchange, Medium
from radio_emulator.world.scenarios import build_runs
from radio_emulator.world.trajectory import separation_m
from rfloc_agent.wire.messages import Clock, Estimate, OutOfPlaceError, Row

SPEC = build_runs("paper", 1, 2.0, seed=4)[0]  # 40 slots of 50 ms, robots 1-5
RUN = 0xFEED_0000_0000_0003


def medium(**kwargs) -> Medium:
    return Medium(SPEC, live=SPEC.trajectory.ids, **kwargs)


def row_of(m: Medium, slot: int) -> Row:
    src = m.schedule.owner(slot)
    n = len(m.team)
    return Row(src, slot, m.team, np.ones(n), np.ones(n))


def expected_exchange(m: Medium, slot: int):
    src, dst = m.schedule.owner(slot), m.schedule.ranging_target(slot)
    d = separation_m(m.truth_m[slot], m.index[src], m.index[dst])
    return m.channel.ranging(slot, src, dst, d)


def test_the_clock_of_each_slot_and_the_final_clock():
    m = medium()
    clock, released = m.start_slot(0)
    want = Clock(0, 0.0, 1, (1, 2, 3, 4, 5), False, slots=m.slots, run=m.run)
    assert clock == want and released == []
    clock, _ = m.start_slot(7)
    assert (clock.slot, clock.owner, clock.end) == (7, 3, False)
    assert clock.t == pytest.approx(7 * SPEC.slot_s, abs=1e-12)
    with pytest.raises(ValueError, match="cannot start"):
        m.start_slot(7)
    final, _ = m.finish()
    assert (final.slot, final.end, final.slots) == (m.slots, True, m.slots) and m.ended
    truth = m.truth(7)
    assert truth.ids == SPEC.trajectory.ids
    np.testing.assert_array_equal(truth.pos_m, SPEC.trajectory.at_slots(m.slots, SPEC.slot_s)[7])


def test_a_query_sent_one_slot_early_is_held_and_answered_as_its_slot_starts():
    m = medium()
    twin = medium()  # a second medium that gets each query in its slot instead
    answered = lost = 0
    m.start_slot(0)
    for slot in range(1, 30):
        src, dst = m.schedule.owner(slot), m.schedule.ranging_target(slot)
        early = m.range_query(src, dst, slot, handle=("early", slot))
        assert early.exchange is Exchange.HELD and early.handle == ("early", slot)
        _, released = m.start_slot(slot)
        assert [r.handle for r in released] == [("early", slot)]
        twin.start_slot(slot)
        in_slot = twin.range_query(src, dst, slot)
        want = expected_exchange(m, slot)
        for outcome in (released[0], in_slot):
            if want is None:
                assert outcome.exchange is Exchange.LOST and outcome.reply is None
            else:
                assert outcome.exchange is Exchange.ANSWERED
                r = outcome.reply
                assert (r.slot, r.src, r.dst, r.tof_m, r.rssi_dbm) == (slot, src, dst, *want)
        answered += want is not None
        lost += want is None
    assert answered > 0 and lost > 0  # both delivered and lost exchanges were seen


def test_queries_out_of_turn_are_refused():
    m = medium()
    for k in range(11):
        m.start_slot(k)
    s = m.schedule
    with pytest.raises(OutOfPlaceError, match="may not range in slot 12"):
        m.range_query(s.owner(12), s.ranging_target(12), 12)  # two slots early
    with pytest.raises(OutOfPlaceError, match="may not range in slot 11"):
        m.range_query(s.owner(12), s.ranging_target(11), 11)  # not the owner
    with pytest.raises(OutOfPlaceError, match="may not range in slot 9"):
        m.range_query(s.owner(9), s.ranging_target(9), 9)  # stale
    with pytest.raises(OutOfPlaceError, match="not a team mate"):
        m.range_query(s.owner(10), s.owner(10), 10)
    with pytest.raises(OutOfPlaceError, match="not a team mate"):
        m.range_query(s.owner(10), 99, 10)
    assert m.release_all() == []  # nothing was held


def test_the_owner_ranges_any_mate_but_once_a_slot():
    m = medium()
    for k in range(11):
        m.start_slot(k)
    s = m.schedule
    owner, turn = s.owner(10), s.ranging_target(10)
    other = next(r for r in m.team if r not in (owner, turn))
    answer = m.range_query(owner, other, 10)  # not the round-robin target: the agent's choice
    assert answer.exchange in (Exchange.ANSWERED, Exchange.LOST)
    if answer.exchange is Exchange.ANSWERED:
        assert (answer.reply.src, answer.reply.dst) == (owner, other)
    with pytest.raises(OutOfPlaceError, match="second time in slot 10"):
        m.range_query(owner, turn, 10)
    mate = next(r for r in m.team if r != s.owner(11))
    early = m.range_query(s.owner(11), mate, 11, "q")  # held, and then it counts as sent
    assert early.exchange is Exchange.HELD
    with pytest.raises(OutOfPlaceError, match="second time in slot 11"):
        m.range_query(s.owner(11), mate, 11)


def test_held_queries_end_without_reply_when_their_slot_never_comes():
    m = medium()
    for k in range(m.slots):
        m.start_slot(k)
    last = m.slots  # the owner cannot know the run ends: well-formed, not an error
    after_last = m.range_query(m.schedule.owner(last), m.schedule.ranging_target(last), last)
    assert after_last.exchange is Exchange.ENDED
    m2 = medium()
    m2.start_slot(5)
    held = m2.range_query(m2.schedule.owner(6), m2.schedule.ranging_target(6), 6, "q")
    assert held.exchange is Exchange.HELD
    _, released = m2.finish()
    assert [(r.exchange, r.handle) for r in released] == [(Exchange.ENDED, "q")]
    assert m2.release_all() == []
    # after the final clock, a query for the slot after the last is ended too
    assert m2.range_query(m2.schedule.owner(6), m2.schedule.ranging_target(6), 6).exchange is (
        Exchange.ENDED
    )


def test_a_robot_without_a_live_agent_does_not_answer_and_receives_nothing():
    m = Medium(SPEC, ChannelConfig(delivery=1.0), live=(1, 2, 4, 5))
    m.start_slot(2)  # robot 3's slot
    assert m.exchange(2, 3, 1) is not None
    assert m.exchange(2, 1, 3) is None  # 3 has no radio to answer
    assert [rid for rid, _ in m.deliveries(row_of(m, 0))] == [2, 4, 5]


def test_deliveries_are_the_channels_keyed_draws_of_the_rows_slot():
    m = medium()
    for k in range(4):
        m.start_slot(k)
    row = row_of(m, 2)  # a late row: geometry and draws of slot 2, not of the current slot 3
    got = m.deliveries(row)
    want = []
    for rid in m.team:
        if rid == row.src:
            continue
        d = separation_m(m.truth_m[2], m.index[row.src], m.index[rid])
        rssi = m.channel.broadcast(2, row.src, rid, d)
        if rssi is not None:
            want.append((rid, rssi))
    assert got == want
    everyone = Medium(SPEC, ChannelConfig(delivery=1.0), live=SPEC.trajectory.ids)
    nobody = Medium(SPEC, ChannelConfig(delivery=0.0), live=SPEC.trajectory.ids)
    assert [r for r, _ in everyone.deliveries(row)] == [1, 2, 4, 5]  # all but robot 3
    assert nobody.deliveries(row) == []


def test_rows_out_of_place_are_refused_and_late_rows_are_told_apart():
    m = medium()
    for k in range(4):
        m.start_slot(k)
    assert m.check_row(4, row_of(m, 3)) is True
    assert m.check_row(3, row_of(m, 2)) is False  # of an earlier slot: late
    with pytest.raises(OutOfPlaceError, match="out of place"):
        m.check_row(5, row_of(m, 4))  # a slot not begun
    with pytest.raises(OutOfPlaceError, match="does not own slot 3"):
        m.check_row(2, Row(2, 3, m.team, np.ones(5), np.ones(5)))
    with pytest.raises(OutOfPlaceError, match="out of place"):
        m.check_row(9, Row(9, 3, (9,), [0.0], [0.0]))


def test_agents_are_counted_so_that_a_restart_before_the_old_one_leaves_keeps_the_robot():
    m = Medium(SPEC)
    assert m.live == set()
    assert m.agent_up(3) is True
    assert m.agent_up(3) is False  # the restarted agent, before the old one is reported gone
    assert m.agent_down(3) is False and m.live == {3}
    assert m.agent_down(3) is True and m.live == set()
    assert m.agent_down(3) is False  # a stray second departure changes nothing
    with pytest.raises(OutOfPlaceError, match="robot 9 is not in the team"):
        m.agent_up(9)


def test_every_message_of_the_medium_is_of_its_run_and_what_agents_send_must_be_too():
    m = Medium(SPEC, ChannelConfig(delivery=1.0), live=SPEC.trajectory.ids, run=RUN)
    clock, _ = m.start_slot(0)
    assert clock.run == m.truth(0).run == RUN
    s = m.schedule
    answered = m.range_query(s.owner(0), s.ranging_target(0), 0, run=RUN)
    assert answered.exchange is Exchange.ANSWERED and answered.reply.run == RUN
    m.start_slot(1)
    with pytest.raises(
        OutOfPlaceError, match="ranging query of robot 2 is of run 0000000000000007"
    ):
        m.range_query(s.owner(1), s.ranging_target(1), 1, run=7)
    row = Row(2, 1, m.team, np.ones(5), np.ones(5), run=7)
    with pytest.raises(
        OutOfPlaceError, match=f"row of robot 2 is of run .*not of this run \\({RUN:016x}"
    ):
        m.check_row(2, row)
    assert m.check_row(2, Row(2, 1, m.team, np.ones(5), np.ones(5), run=RUN))


def test_an_estimate_must_be_of_the_run_and_of_a_slot_that_has_finished():
    m = Medium(SPEC, live=SPEC.trajectory.ids, run=RUN)
    for k in range(4):
        m.start_slot(k)

    def estimate(slot, run=RUN):
        return Estimate(2, slot, 0.0, (2,), np.zeros((1, 2)), np.zeros((1, 2, 2)), "paper", run=run)

    m.check_estimate(estimate(2))  # estimate(k - 1) follows clock(k)
    with pytest.raises(OutOfPlaceError, match="slot 3, which has not finished"):
        m.check_estimate(estimate(3))  # a forged estimate ahead would shadow the real one
    with pytest.raises(OutOfPlaceError, match="is of run"):
        m.check_estimate(estimate(2, run=RUN + 1))
    m.finish()
    m.check_estimate(estimate(3))  # after the final clock, the last slot's


# ------------------------------------------------------------------- measured ranges (§5.1)
def measured_medium(tmp_path, text: str, duration_s: float = 1.0, live=(1, 2, 3)) -> Medium:
    """A medium of robots 1-3 (truth from t = 0.5 s, 50 ms slots) whose ranging queries take
    the exchanges of ``text``."""
    from radio_emulator.world.ranges import read_ranges
    from radio_emulator.world.spec import RunSpec
    from radio_emulator.world.trajectory import Trajectory

    t = np.array([0.5, 5.0])
    xy = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]] * 2)
    truth = Trajectory((1, 2, 3), t, xy)
    path = tmp_path / "ranges.csv"
    path.write_text(text)
    ranges = read_ranges(path, truth.ids, (0.5, 5.0))
    spec = RunSpec(truth, 0, duration_s, ranges=ranges, range_tolerance_s=0.04)
    return Medium(spec, ChannelConfig(delivery=1.0), live=live)


def test_measured_ranges_answer_the_query_with_the_recording_at_the_slots_time(tmp_path):
    # slot k starts at the truth's first time (0.5 s) + k * 50 ms
    text = "t,i,j,range_m\n0.51,1,2,3.40\n0.65,2,1,3.45\n0.66,1,3,4.30\n"
    m = measured_medium(tmp_path, text)
    m.start_slot(0)  # robot 1's slot at 0.50 s ranges robot 2: the exchange at 0.51 s
    got = m.range_query(1, 2, 0)
    assert got.exchange is Exchange.ANSWERED
    assert (got.reply.tof_m, got.reply.rssi_dbm) == (3.40, None)  # no RSSI in the file
    m.start_slot(3)  # robot 1 at 0.65 s ranges 3: the exchange at 0.66 s
    assert m.range_query(1, 3, 3).reply.tof_m == 4.30
    m.start_slot(6)  # 0.80 s: the pair's exchanges are all further than 0.04 s: lost
    assert m.range_query(1, 2, 6).exchange is Exchange.LOST
    assert (m.playback.answered, m.playback.lost) == (2, 1)
    assert m.spec.measurements.startswith("ToF (recorded: ")


def test_measured_ranges_are_each_used_once_and_held_queries_take_them_too(tmp_path):
    text = "t,i,j,range_m,rssi_dbm\n0.55,1,2,3.1,-60\n"
    m = measured_medium(tmp_path, text)
    m.start_slot(0)
    assert m.range_query(2, 1, 1).exchange is Exchange.HELD  # robot 2's query, a slot early
    _, released = m.start_slot(1)  # answered at its slot's time, 0.55 s
    assert [r.reply.rssi_dbm for r in released] == [-60.0]  # the file's RSSI
    m.start_slot(3)  # robot 1 at 0.65 s: the one exchange is used
    assert m.range_query(1, 2, 3).exchange is Exchange.LOST


def test_with_measured_ranges_frames_carry_no_rssi_and_a_robot_without_agent_no_range(tmp_path):
    m = measured_medium(tmp_path, "t,i,j,range_m\n0.5,1,3,4.0\n", live=(1, 2))
    m.start_slot(0)
    assert m.range_query(1, 3, 0).exchange is Exchange.LOST  # robot 3 has no agent
    assert m.deliveries(row_of(m, 0)) == [(2, None)]
