"""Per-robot range offsets learnt from the team's redundant geometry
(``rfloc_agent/estimator/offsets.py``): known answers on made-up teams, the evidence gate, the
links' excess variance and the chi-square quantile."""

from __future__ import annotations

import numpy as np
import pytest

from rfloc_agent.estimator.offsets import (
    OffsetConfig,
    RangeOffsets,
    _normal_quantile,
    chi2_quantile,
)
from rfloc_agent.estimator.smacof import weighted_smacof

SLOT_S = 0.05
OFFSET_TOLERANCE_M = 0.02
"""How close the learnt offsets must come to the true ones on noise-free ranges [m]."""


def team_positions(seed: int, n: int = 7, size_m: float = 8.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, size_m, (n, 2))


def distances(p: np.ndarray) -> np.ndarray:
    return np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))


def fit_and_learn(learner, G, W, start, step, exchange_var_m2):
    """What the profile does in a slot: correct the distances, fit the positions by SMACOF
    from ``start``, learn from the residuals. Returns the fitted positions."""
    learner.correct(G, W)
    X, _ = weighted_smacof(G, np.where(W > 0, W, 1.0), start)
    learner.update(G, W, X, step * learner.period_s, exchange_var_m2=exchange_var_m2)
    return X


def learn(offsets_true, steps=200, moving=True, noise_m=0.0, config=None, seed=0):
    """Run the learner on a team whose ranges read ``d + o_i + o_j`` (+ noise): each step a
    new shape (``moving``) or the same one, positions fitted by SMACOF to the corrected
    distances, as the profile does."""
    n = len(offsets_true)
    rng = np.random.default_rng(seed)
    learner = RangeOffsets(n, config or OffsetConfig(evidence=None), SLOT_S)
    p = team_positions(seed, n)
    X = None
    for step in range(steps):
        if moving:
            p = p + rng.normal(0.0, 0.3, p.shape)
        z = distances(p) + offsets_true[:, None] + offsets_true[None, :]
        z += np.triu(rng.normal(0.0, noise_m, (n, n)), 1)
        z = np.triu(z, 1) + np.triu(z, 1).T
        G = z.copy()
        W = np.full((n, n), 0.01)
        np.fill_diagonal(W, 0.0)
        X = fit_and_learn(learner, G, W, p if X is None else X, step, 0.01)
    return learner


def test_offsets_of_a_moving_team_are_learnt_from_its_shapes():
    true = np.array([0.17, 0.12, 0.27, 0.62, 0.19, 0.30, 0.07])  # like the TIERS robots'
    learner = learn(true)
    np.testing.assert_allclose(learner.o_m, true, atol=OFFSET_TOLERANCE_M)
    assert learner.weight == 1.0 and learner.updates == 200
    # the posterior has narrowed from the prior's 0.5 m for every robot, least for those at
    # the team's edge, whose links point one way (an offset then looks like a move)
    sd = np.sqrt(np.diag(learner.P_m2))
    assert np.all(sd < 0.15) and np.median(sd) < 0.08


def test_a_common_offset_is_not_a_scale_and_is_learnt_too():
    true = np.full(6, 0.2)  # every range 0.4 m long: no change of shape explains it
    learner = learn(true)
    assert np.mean(learner.o_m) == pytest.approx(0.2, abs=0.01)
    np.testing.assert_allclose(learner.o_m, true, atol=2 * OFFSET_TOLERANCE_M)


def test_corrected_distances_are_the_true_ones_once_learnt():
    true = np.array([0.3, 0.1, 0.4, 0.2, 0.0])
    learner = learn(true)
    p = team_positions(9, 5)
    G = distances(p) + true[:, None] + true[None, :]
    np.fill_diagonal(G, 0.0)
    W = np.full((5, 5), 0.01)
    np.fill_diagonal(W, 0.0)
    W0 = W.copy()
    learner.correct(G, W)
    np.testing.assert_allclose(G, distances(p), atol=2 * OFFSET_TOLERANCE_M)
    np.testing.assert_array_equal(W, W0)  # no excess configured: the variances as they were
    # what is left of the offsets is handed on, shared by the links of a robot:
    # cov(z_ij, z_kl) = M_ik + M_il + M_jk + M_jl
    (i, j), S = learner.shared_link_errors()
    M = learner.error_cov_m2
    np.testing.assert_allclose(np.diag(S), M[i, i] + M[j, j] + 2 * M[i, j], rtol=1e-12)
    k, h = 0, int(np.flatnonzero((i == i[0]) & (j != j[0]))[0])  # two links of one robot
    assert S[k, h] == pytest.approx(M[i[k], i[h]] + M[i[k], j[h]] + M[j[k], i[h]] + M[j[k], j[h]])
    assert np.linalg.eigvalsh(S).min() > -1e-12


def test_a_team_without_offsets_is_left_untouched_by_the_evidence_gate():
    """Noise alone does not pass the 0.999 evidence: the distances and their variances are
    left bit for bit as they were (the emulated radio's case)."""
    learner = learn(np.zeros(7), noise_m=0.1, config=OffsetConfig())
    assert learner.threshold == pytest.approx(chi2_quantile(7, 0.999))
    G = distances(team_positions(3))
    W = np.full((7, 7), 0.04)
    np.fill_diagonal(W, 0.0)
    G0, W0 = G.copy(), W.copy()
    learner.correct(G, W)
    assert learner.weight == 0.0
    np.testing.assert_array_equal(G, G0)
    np.testing.assert_array_equal(W, W0)


def test_real_offsets_pass_the_evidence_gate_and_are_applied_whole():
    true = np.array([0.17, 0.12, 0.27, 0.62, 0.19, 0.30, 0.07])
    learner = learn(true, noise_m=0.05, config=OffsetConfig())
    assert learner.weight > 0.9
    np.testing.assert_allclose(learner.o_m, true, atol=0.05)


def test_updates_come_once_per_round_of_the_teams_links():
    learner = RangeOffsets(7, OffsetConfig(), SLOT_S)
    assert learner.period_s == pytest.approx(21 * SLOT_S)  # 21 links, one exchange a slot
    assert learner.due(0.0)
    assert RangeOffsets(7, OffsetConfig(period_s=2.0), SLOT_S).period_s == 2.0


def test_a_static_team_learns_only_what_its_one_shape_shows():
    """Four robots: 6 links, 5 degrees of freedom of shape, 4 offsets: one residual degree
    of freedom per shape, so one combination of the offsets is learnt (and a second a
    little, as the fitted shape moves with the correction); the other two keep their prior
    variance."""
    learner = learn(np.array([0.3, 0.1, 0.2, 0.4]), moving=False, steps=50)
    eig = np.linalg.eigvalsh(learner.P_m2)
    prior = OffsetConfig().prior_var_m2
    assert eig[0] < 0.1 * prior  # one direction learnt
    assert np.all(eig[2:] > 0.95 * prior)  # two not at all


def learn_pair_errors(config: OffsetConfig, n: int = 7) -> RangeOffsets:
    """The learner on a moving team whose links err by constants of their own (0.1 m sd; their
    sample variance 0.0084 m^2), not in their variances of 0.0001 m^2."""
    rng = np.random.default_rng(4)
    pair_error = np.triu(rng.normal(0.0, 0.1, (n, n)), 1)
    pair_error += pair_error.T
    learner = RangeOffsets(n, config, SLOT_S)
    home = team_positions(2, n)
    for step in range(100):
        p = home + rng.normal(0.0, 0.5, home.shape)  # shapes that differ, none degenerate
        G = distances(p) + pair_error
        W = np.full((n, n), 1e-4)
        np.fill_diagonal(W, 0.0)
        fit_and_learn(learner, G, W, p, step, 1e-4)
    return learner


def test_the_links_excess_variance_is_what_the_shape_cannot_explain():
    learner = learn_pair_errors(OffsetConfig(excess_time_s=5.0))
    assert 0.3 * 0.01 < learner.excess_var_m2 < 2.0 * 0.01


@pytest.mark.parametrize(
    ("dof", "p", "table"),
    [(3, 0.999, 16.266), (5, 0.999, 20.515), (7, 0.999, 24.322), (20, 0.999, 45.315)],
)
def test_chi2_quantile_matches_the_tables(dof, p, table):
    assert chi2_quantile(dof, p) == pytest.approx(table, rel=0.02)


def test_normal_quantile_known_values():
    assert _normal_quantile(0.975) == pytest.approx(1.959964, abs=1e-6)
    assert _normal_quantile(0.999) == pytest.approx(3.090232, abs=1e-6)
    assert _normal_quantile(0.01) == pytest.approx(-2.326348, abs=1e-6)
    with pytest.raises(ValueError):
        _normal_quantile(1.0)


def test_bad_tuning_is_refused():
    for bad in (
        {"prior_var_m2": 0.0},
        {"walk_m2_s": -1.0},
        {"evidence": 1.0},
        {"period_s": 0.0},
        {"prior_common_var_m2": -0.1},
        {"excess_prior_m2": -1.0},
        {"error_length_m": 0.0},
    ):
        with pytest.raises(ValueError, match="OffsetConfig"):
            OffsetConfig(**bad)


def test_a_triangle_cannot_tell_its_offsets_and_keeps_their_prior():
    """Three robots: as many links as degrees of freedom of shape, nothing left to learn
    from. The offsets stay at their prior, mean and covariance, and the links' excess
    variance at its prior: what cannot be told stays in the ellipses."""
    config = OffsetConfig(
        prior_var_m2=0.04, prior_common_var_m2=0.05, excess_time_s=10.0,
        excess_prior_m2=0.02, excess_prior_dof=4.0,
    )  # fmt: skip
    learner = learn(np.array([0.3, 0.1, 0.5]), config=config, steps=50)
    assert learner.updates == 0
    np.testing.assert_array_equal(learner.o_m, 0.0)
    # the offsets may drift meanwhile: up to the update before the last correct()
    walked = config.walk_m2_s * 48 * learner.period_s
    expected = (0.04 + walked) * np.eye(3) + 0.05
    np.testing.assert_allclose(learner.error_cov_m2, expected, atol=1e-12)
    assert learner.excess_var_m2 == 0.02


def static_update(learner: RangeOffsets, z: np.ndarray, X: np.ndarray, step: int) -> np.ndarray:
    """One update of a static team whose ranges are always ``z`` (links of variance 1e-3 m^2);
    returns the fitted positions, the next update's start."""
    n = z.shape[0]
    G, W = z.copy(), np.full((n, n), 1e-3)
    np.fill_diagonal(W, 0.0)
    return fit_and_learn(learner, G, W, X, step, 1e-3)


def test_a_static_team_is_not_told_its_offsets_again_by_every_update():
    """Seven static robots whose links err by constants of their own (0.1 m): the Kalman
    filter's covariance shrinks with every update of the same shape, while the error covariance
    stays at what one shape tells; the offsets' actual error is plausible under the latter and
    far outside the former."""
    n = 7
    rng = np.random.default_rng(11)
    true = rng.uniform(0.1, 0.4, n)
    pair_error = np.triu(rng.normal(0.0, 0.1, (n, n)), 1)
    pair_error += pair_error.T
    config = OffsetConfig(evidence=None, excess_time_s=10.0)
    learner = RangeOffsets(n, config, SLOT_S)
    p = team_positions(5, n)
    z = distances(p) + true[:, None] + true[None, :] + pair_error
    np.fill_diagonal(z, 0.0)
    X = p
    for step in range(150):
        X = static_update(learner, z, X, step)
    e = learner.o_m - true
    chi2_fast = float(e @ np.linalg.solve(learner.P_m2, e))
    chi2_error = float(e @ np.linalg.solve(learner.error_P_m2, e))
    assert chi2_error < chi2_quantile(n, 0.99) < chi2_fast
    assert np.trace(learner.error_P_m2) > 5 * np.trace(learner.P_m2)


def test_the_excess_prior_weighs_as_its_degrees_of_freedom_against_the_residuals():
    """The links' excess variance starts at its prior (0.05 m^2, worth 4 degrees of freedom)
    and settles where the prior weighs 4 against the residuals' steady sum, ``3 / (1 - keep)``
    (3 degrees of freedom an update, ``keep = exp(-1.05 s / 5 s)``): about 20 % prior."""
    config = OffsetConfig(excess_time_s=5.0, excess_prior_m2=0.05, excess_prior_dof=4.0)
    assert RangeOffsets(7, config, SLOT_S).excess_var_m2 == 0.05
    learner = learn_pair_errors(config)
    steady = 3.0 / (1.0 - np.exp(-21 * SLOT_S / 5.0))
    share = 4.0 / (4.0 + steady)
    low, high = share * 0.05 + (1 - share) * 0.3 * 0.01, share * 0.05 + (1 - share) * 2.0 * 0.01
    assert low < learner.excess_var_m2 < high


def test_a_sub_team_gets_its_share_of_the_offsets_error():
    """While some robot is left out of a slot's measurement, the sub-team's links share the
    offsets' error as the same links of the whole team do."""
    learner = learn(np.array([0.3, 0.1, 0.4, 0.2, 0.0]), steps=20)
    (i, j), S = learner.shared_link_errors()
    members = np.array([0, 2, 3])
    (a, b), S_sub = learner.shared_link_errors(members)
    full = {(int(p), int(q)): k for k, (p, q) in enumerate(zip(i, j, strict=True))}
    rows = [full[(int(members[p]), int(members[q]))] for p, q in zip(a, b, strict=True)]
    np.testing.assert_array_equal(S_sub, S[np.ix_(rows, rows)])


def test_a_static_team_s_own_corrections_are_no_new_geometry():
    """The offsets' error covariance learns from a change of geometry, not from a change of
    the correction: a static team whose offsets move between updates (here, pushed by hand)
    keeps the error covariance of its one shape."""
    n = 5
    true = np.array([0.2, 0.1, 0.3, 0.15, 0.25])
    learner = RangeOffsets(n, OffsetConfig(evidence=None), SLOT_S)
    p = team_positions(6, n)
    z = distances(p) + true[:, None] + true[None, :]
    X = p
    traces = []
    for step in range(40):
        X = static_update(learner, z, X, step)
        learner.o_m = learner.o_m + 0.05 * (-1) ** step  # the correction moves, the team not
        traces.append(float(np.trace(learner.error_P_m2)))
    assert traces[-1] > 0.9 * traces[1]
