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
        learner.correct(G, W)
        X, _ = weighted_smacof(G, np.where(W > 0, W, 1.0), p if X is None else X)
        learner.update(G, W, X, step * learner.period_s, exchange_var_m2=0.01)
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
    learner.correct(G, W)
    np.testing.assert_allclose(G, distances(p), atol=2 * OFFSET_TOLERANCE_M)
    off = ~np.eye(5, dtype=bool)
    assert np.all(W[off] > 0.01)  # grown by the offsets' own variance, never shrunk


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


def test_the_links_excess_variance_is_what_the_shape_cannot_explain():
    """Links with a constant error of their own (0.1 m sd, not in their variances of
    0.0001 m^2): the excess variance comes out of that order."""
    n = 7
    rng = np.random.default_rng(4)
    pair_error = np.triu(rng.normal(0.0, 0.1, (n, n)), 1)
    pair_error += pair_error.T
    config = OffsetConfig(excess_time_s=5.0, excess_dof_share=1.0)
    learner = RangeOffsets(n, config, SLOT_S)
    p = team_positions(2, n)
    for step in range(100):
        p = p + rng.normal(0.0, 0.3, p.shape)
        G = distances(p) + pair_error
        W = np.full((n, n), 1e-4)
        np.fill_diagonal(W, 0.0)
        learner.correct(G, W)
        X, _ = weighted_smacof(G, np.where(W > 0, W, 1.0), p)
        learner.update(G, W, X, step * learner.period_s, exchange_var_m2=1e-4)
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
        {"excess_dof_share": 0.0},
    ):
        with pytest.raises(ValueError, match="OffsetConfig"):
            OffsetConfig(**bad)
