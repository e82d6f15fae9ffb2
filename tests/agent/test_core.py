"""The agent core as a sans-I/O state machine, driven by hand."""

import numpy as np
import pytest
from helpers import distance_matrix

from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.wire.messages import Row
from rfloc_agent.wire.tdma import AUTO_NEEDIEST_FROM, SLOT_S

TIGHT = 1e-9
FOLLOWED_M = 0.3
"""A team whose shape changed 5 s ago: its distances followed to within this [m]."""


# ---------------------------------------------------------------------------- the whole core
def test_improved_core_by_hand_gives_the_triangle_in_own_frame():
    core = AgentCore(1, (1, 2, 3), AgentConfig(profile="improved"), seed=0)
    bias = core.config.ranging.tof_bias_m
    SATURATED = -35.0  # skipped: the distances come from ToF and the rows alone
    core.start_slot(0, 0.0)
    core.on_range(2, 3.0 + bias, SATURATED)
    core.on_range(3, 4.0 + bias, SATURATED)
    core.on_row(Row(2, 0, (1, 2, 3), [3.0, 0.0, 5.0], [0.4, 0.0, 0.4]), SATURATED)
    core.on_row(Row(3, 0, (1, 2, 3), [4.0, 5.0, 0.0], [0.4, 0.4, 0.0]), SATURATED)
    est = core.finish_slot()
    assert est is not None and est.profile == "improved" and est.ids == (1, 2, 3)
    np.testing.assert_allclose(est.pos_m[0], [0.0, 0.0], atol=TIGHT)
    d = distance_matrix(est.pos_m)
    np.testing.assert_allclose([d[0, 1], d[0, 2], d[1, 2]], [3.0, 4.0, 5.0], atol=0.05)
    assert est.link_var_m2 is not None and est.link_var_m2.shape == (3, 3)
    for c in est.cov_m2[1:]:
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_no_estimate_before_links_are_known():
    core = AgentCore(1, (1, 2, 3))
    core.start_slot(0, 0.0)
    assert core.finish_slot() is None


def test_own_row_reports_unknown_links_as_infinite_variance():
    core = AgentCore(2, (1, 2, 3))
    core.start_slot(1, SLOT_S)
    core.on_range(3, 4.0, -50.0)
    row = core.own_row()
    assert row.src == 2 and row.ids == (1, 2, 3)
    assert row.var_m2[0] == np.inf and row.var_m2[1] == 0.0 and np.isfinite(row.var_m2[2])
    with pytest.raises(ValueError):
        row.d_m[0] = 1.0  # rows are immutable


def test_three_robots_by_hand_give_an_estimate_in_own_frame():
    core = AgentCore(1, (1, 2, 3), seed=1)
    core.start_slot(0, 0.0)
    saturated = -35.0  # skipped by the EKF, so the ranges are exactly the ToF ones
    core.on_range(2, 3.0 + core.config.ranging.tof_bias_m, saturated)
    core.on_range(3, 4.0 + core.config.ranging.tof_bias_m, saturated)
    core.on_row(
        Row(src=2, slot=0, ids=(1, 2, 3), d_m=[3.0, 0, 5.0], var_m2=[0.4, 0, 0.4]), saturated
    )
    est = core.finish_slot()
    assert est is not None and est.ids == (1, 2, 3)
    np.testing.assert_array_equal(est.pos_m[0], [0.0, 0.0])
    np.testing.assert_array_equal(est.cov_m2[0], np.zeros((2, 2)))
    d = np.hypot(*est.pos_m.T)
    np.testing.assert_allclose(d[1:], [3.0, 4.0], atol=1e-6)
    assert np.hypot(*(est.pos_m[1] - est.pos_m[2])) == pytest.approx(5.0, abs=1e-6)
    for c in est.cov_m2[1:]:
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_old_frames_never_replace_newer_rows():
    core = AgentCore(1, (1, 2, 3))
    core.start_slot(10, 0.5)
    core.on_row(Row(2, 9, (1, 2, 3), [1.0, 0, 2.0], [0.1, 0, 0.1]), -50.0)
    core.on_row(Row(2, 4, (1, 2, 3), [9.0, 0, 9.0], [0.1, 0, 0.1]), -50.0)
    assert core.D[1, 0] == 1.0 and core.row_slot[1] == 9


def test_rows_with_foreign_ids_are_mapped_by_id():
    core = AgentCore(1, (1, 2, 3))
    core.start_slot(0, 0.0)
    core.on_row(Row(3, 0, (99, 2, 1, 3), [7.0, 2.0, 1.5, 0.0], [0.1, 0.2, 0.3, 0.0]), -50.0)
    np.testing.assert_array_equal(core.D[2], [1.5, 2.0, 0.0])
    np.testing.assert_array_equal(core.V[2], [0.3, 0.2, 0.0])


def test_slot_protocol_errors():
    core = AgentCore(1, (1, 2, 3))
    with pytest.raises(RuntimeError, match="start_slot"):
        core.own_row()
    core.start_slot(5, 0.25)
    with pytest.raises(ValueError, match="increase"):
        core.start_slot(5, 0.25)
    core.finish_slot()
    with pytest.raises(RuntimeError, match="already finished"):
        core.finish_slot()
    with pytest.raises(ValueError, match="not a team mate"):
        core.on_range(7, 1.0, -50.0)
    with pytest.raises(ValueError, match="not in the team"):
        AgentCore(9, (1, 2, 3))


def test_unknown_profile_is_rejected():
    with pytest.raises(ValueError, match="unknown profile"):
        AgentConfig(profile="magic")


def test_mates_name_the_ranging_filters_in_order():
    core = AgentCore(5, (9, 5, 2, 7), AgentConfig())
    assert core.mates == (2, 7, 9)
    core.start_slot(0, 0.0)
    core.on_range(7, 4.0 + core.config.ranging.tof_bias_m, -50.0)
    assert core.links.initialised.tolist() == [False, True, False]


def test_the_ranging_target_follows_the_configured_schedule():
    team = (1, 2, 3, 4)  # robot 1 owns slots 0, 4, 8: round robin ranges 2, 3, 4
    cores = {
        name: AgentCore(1, team, AgentConfig(ranging_schedule=name))
        for name in ("round-robin", "neediest")
    }
    for core in cores.values():
        assert core.ranging_target(1) is None  # not its slot
        assert core.ranging_target(0) == 2  # nothing measured yet: every link equally unknown
        core.start_slot(0, 0.0)
        core.on_range(3, 4.0 + core.config.ranging.tof_bias_m, -50.0)  # link 1-3 known
        core.finish_slot()
    assert cores["round-robin"].ranging_target(4) == 3
    # links 1-2 and 1-4 are unknown (infinite variance); of the two, the first from the
    # round-robin target (3) on
    assert cores["neediest"].ranging_target(4) == 4


@pytest.mark.parametrize(
    "n, schedule, target",
    [(AUTO_NEEDIEST_FROM - 1, "round-robin", 3), (AUTO_NEEDIEST_FROM, "neediest", 4)],
)
def test_auto_ranges_round_robin_in_small_teams_and_the_neediest_link_from_10(n, schedule, target):
    team = tuple(range(1, n + 1))  # robot 1 owns slots 0 and n: round robin ranges 2, then 3
    core = AgentCore(1, team, AgentConfig(ranging_schedule="auto"))
    assert core.ranging_schedule == schedule
    core.start_slot(0, 0.0)
    core.on_range(3, 4.0 + core.config.ranging.tof_bias_m, -50.0)  # link 1-3 known
    core.finish_slot()
    # neediest: of the unknown links, the first from the round-robin target (3) on
    assert core.ranging_target(n) == target


def test_an_unknown_ranging_schedule_is_rejected():
    with pytest.raises(ValueError, match="ranging_schedule must be one of round-robin, neediest"):
        AgentConfig(ranging_schedule="random")


# ------------------------------------------------------------------- exchanges in the rows
def test_the_own_row_carries_the_slots_exchange_and_only_that_slots():
    core = AgentCore(2, (1, 2, 3))
    core.start_slot(1, SLOT_S)
    assert core.own_row().exchange is None  # nothing ranged yet (or the exchange was lost)
    core.on_range(3, 4.25, None)
    assert core.own_row().exchange == (3, 4.25)  # as the radio gave it, bias included
    core.finish_slot()
    core.start_slot(4, 4 * SLOT_S)
    assert core.own_row().exchange is None


class Exchanges(list):
    """A profile's ``exchange`` calls, recorded."""

    def __call__(self, t_s, a, b, range_m):
        self.append((t_s, a, b, range_m))


def test_exchanges_reach_the_profile_with_their_time_and_bias_removed():
    """Own exchanges at the slot's time, mates' from their rows at the row's slot; every link's
    ToF bias (the radio's and both ends' calibrated offsets) removed; an exchange naming a robot
    outside the team is ignored."""
    config = AgentConfig(profile="uwb", range_offsets_m=((2, 0.1), (3, 0.2)))
    core = AgentCore(1, (1, 2, 3), config)
    seen = Exchanges()
    core.profile.exchange = seen
    b = config.ranging.tof_bias_m
    core.start_slot(3, 3 * SLOT_S)
    core.on_range(2, 5.0, None)
    core.on_row(Row(2, 2, (1, 2, 3), [3.0, 0.0, 5.0], [0.4, 0.0, 0.4], exchange=(3, 6.0)), None)
    core.on_row(Row(3, 1, (1, 3, 9), [3.0, 0.0, 5.0], [0.4, 0.0, 0.4], exchange=(9, 6.0)), None)
    assert seen == [
        (3 * SLOT_S, 0, 1, pytest.approx(5.0 - b - 0.1)),
        (2 * SLOT_S, 1, 2, pytest.approx(6.0 - b - 0.3)),
    ]


def exact_slot(core: AgentCore, slot: int, D: np.ndarray, bias: float):
    """One slot of robot 1's agent in a team whose distances are ``D`` (n, n) [m], every
    exchange exact (plus the radio's ``bias``): its own range and row when it owns the slot,
    else the owner's row with its exchange; the slot's estimate."""
    team = core.team
    owner = core.schedule.owner(slot)
    target = core.schedule.ranging_target(slot)
    z = D[owner - 1, target - 1] + bias
    core.start_slot(slot, slot * SLOT_S)
    if owner == 1:
        core.on_range(target, z, None)
        core.own_row()
    else:
        var = np.where(D[owner - 1] > 0, 0.01, 0.0)
        core.on_row(Row(owner, slot, team, D[owner - 1], var, exchange=(target, z)), None)
    return core.finish_slot()


def test_uwb_fits_its_window_once_it_holds_a_links_worth_of_exchanges():
    """The windowed positions (docs/design.md §4.11) start from the slot's shape once the window
    holds one exchange per link, and from then on give the estimate: a static square whose
    exchanges all reach robot 1 comes out as that square. Three robots keep the slot's shape."""
    assert AgentCore(1, (1, 2, 3), AgentConfig(profile="uwb")).profile.window is None
    team = (1, 2, 3, 4)
    X = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    D = distance_matrix(X)
    core = AgentCore(1, team, AgentConfig(profile="uwb"))
    bias = core.config.ranging.tof_bias_m
    window = core.profile.window
    assert window is not None and not window.initialised
    est = None
    for slot in range(80):
        est = exact_slot(core, slot, D, bias)
    assert window.initialised and window.count == 80
    assert est is not None
    np.testing.assert_allclose(distance_matrix(est.pos_m), D, atol=0.05)


def test_uwb_starts_its_window_again_when_the_newest_exchanges_do_not_fit():
    """A robot that jumps 3 m (a fold of the fit, a robot carried away) leaves the window's
    newest exchanges metres from its trajectory: their misfit passes ``misfit_max`` and the
    window starts again from the slot's shape (docs/design.md §4.11), which follows at once;
    without the check, the motion prior and the robust kernel hold the old shape for seconds."""
    team = (1, 2, 3, 4)
    errors = {}
    for misfit_max in (2.0, 1e9):
        X = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
        core = AgentCore(1, team, AgentConfig(profile="uwb", window={"misfit_max": misfit_max}))
        bias = core.config.ranging.tof_bias_m
        est = None
        for slot in range(200):
            if slot == 100:
                X[3] = [0.0, 6.0]
            D = distance_matrix(X)
            est = exact_slot(core, slot, D, bias)
        assert est is not None
        errors[misfit_max] = float(np.abs(distance_matrix(est.pos_m) - D).max())
    assert errors[2.0] < FOLLOWED_M < errors[1e9]
