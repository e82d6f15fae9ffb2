import numpy as np
import pytest

from rfloc_agent.wire.tdma import AUTO_NEEDIEST_FROM, Schedule, resolve_schedule


def test_owner_cycles_through_sorted_team():
    s = Schedule((5, 1, 3))
    assert s.team == (1, 3, 5)
    assert [s.owner(k) for k in range(7)] == [1, 3, 5, 1, 3, 5, 1]


def test_round_robin_targets_ascending_next_each_own_slot():
    s = Schedule((1, 2, 3, 4, 5))
    # robot 1 owns slots 0, 5, 10, 15, 20: ranges 2, 3, 4, 5, then 2 again
    assert [s.ranging_target(k) for k in (0, 5, 10, 15, 20)] == [2, 3, 4, 5, 2]
    # robot 3 owns slots 2, 7, 12, 17: ranges 1, 2, 4, 5
    assert [s.ranging_target(k) for k in (2, 7, 12, 17)] == [1, 2, 4, 5]


def test_slot_time():
    assert Schedule((1, 2)).slot_time(20) == pytest.approx(1.0)


@pytest.mark.parametrize("team, message", [((1,), "at least 2"), ((1, 1), "unique")])
def test_bad_team(team, message):
    with pytest.raises(ValueError, match=message):
        Schedule(team)


INF = float("inf")


def test_the_neediest_target_is_the_mate_with_the_largest_need():
    s = Schedule((1, 2, 3, 4, 5))
    # slot 0 belongs to robot 1; the owner's own entry never counts, however large
    assert s.neediest_target(0, np.array([99.0, 1.0, 4.0, 2.0, 3.0])) == 3
    assert s.neediest_target(0, np.array([0.0, 1.0, INF, 2.0, INF])) == 3  # unknown links first
    # slot 7 belongs to robot 3, whose round-robin target is 2
    assert s.neediest_target(7, np.array([5.0, 1.0, 0.0, 5.0, 1.0])) == 4


def test_equal_needs_give_the_round_robin_target():
    s = Schedule((1, 2, 3, 4, 5))
    for slot in range(40):
        tie = s.neediest_target(slot, np.zeros(5))
        assert tie == s.ranging_target(slot)
        # of the tied ones, the first from the round-robin target on, in team order
        need = np.zeros(5)
        others = [k for k in range(5) if s.team[k] != s.owner(slot)]
        need[others] = 1.0
        need[s.team.index(s.ranging_target(slot))] = 0.0
        start = s.team.index(s.ranging_target(slot))
        after = [k % 5 for k in range(start + 1, start + 5)]
        following = next(k for k in after if s.team[k] != s.owner(slot))
        assert s.neediest_target(slot, need) == s.team[following]


def test_auto_is_round_robin_below_10_robots_and_neediest_from_10():
    assert AUTO_NEEDIEST_FROM == 10
    assert [resolve_schedule("auto", n) for n in (2, 5, 9, 10, 20)] == (
        ["round-robin"] * 3 + ["neediest"] * 2
    )
    for named in ("round-robin", "neediest"):  # a named schedule is kept at any size
        assert {resolve_schedule(named, n) for n in (2, 9, 10, 20)} == {named}
