import pytest

from rfloc_agent.tdma import Schedule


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
