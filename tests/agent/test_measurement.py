"""The slot's measurement kernels: the ``improved`` measurement, its folds, and its efficiency
against the Cramér-Rao bound."""

import numpy as np
from helpers import distance_matrix, inverse_variance_weights, random_points

from rfloc_agent.estimator.alignment import align_least_squares, rotation_matrix
from rfloc_agent.estimator.covariance import fisher_covariance
from rfloc_agent.estimator.mds import classical_mds
from rfloc_agent.estimator.measurement import (
    FOLD_MAX_ROBOTS,
    fold_spread_kernel,
    improved_measurement_kernel,
)
from rfloc_agent.estimator.smacof import v_pinv_kernel, weighted_smacof

CRB_TOLERANCE = 0.1

"""Weighted SMACOF's error covariance is within 10 % of the bound at small noise."""


MC_TRIALS = 1500


# --------------------------------------------------------------------------------- the folds
def _fold_case(w_self_r):
    # self S, A and B on a vertical line, r just right of it: reflected, r is just left of it
    X = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [7.0, 1.0]])
    G = distance_matrix(X)
    W = np.full((4, 4), 0.01)
    np.fill_diagonal(W, 0.0)
    W[0, 3] = W[3, 0] = w_self_r
    w = inverse_variance_weights(W)
    out = np.zeros((6, 6))
    fold_spread_kernel(G, w, v_pinv_kernel(w), X - X.mean(0), 0.0, 0, 1.0, out)
    return out


def _fold_case_in_a_team(robots):
    """:func:`_fold_case`'s ambiguous robot in a team of ``robots``: the others far off, on a
    line, with links that say next to nothing (as uncertain as self's link to r)."""
    X = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [7.0, 1.0]])
    far = np.column_stack([np.full(robots - 4, -40.0), 7.0 * np.arange(robots - 4)])
    X = np.vstack([X, far])
    G = distance_matrix(X)
    W = np.full((robots, robots), 1e4)
    W[:4, :4] = 0.01
    np.fill_diagonal(W, 0.0)
    W[0, 3] = W[3, 0] = 1e4
    w = inverse_variance_weights(W)
    out = np.zeros((2 * (robots - 1), 2 * (robots - 1)))
    fold_spread_kernel(G, w, v_pinv_kernel(w), X - X.mean(0), 0.0, 0, 1.0, out)
    return out


def test_teams_beyond_the_fold_limit_are_not_searched_for_folds():
    at_limit = _fold_case_in_a_team(FOLD_MAX_ROBOTS)
    r = slice(4, 6)  # robot r's block: self is row 0, so r is the third of the others
    assert np.trace(at_limit[r, r]) > 1.0  # m^2: r may sit on either side of A-B
    assert not _fold_case_in_a_team(FOLD_MAX_ROBOTS + 1).any()


def test_weighted_smacof_reaches_the_bound_where_classical_mds_does_not(rng):
    p = random_points(rng, 5)
    p -= p[0]
    G = distance_matrix(p)
    sigma = 0.05
    W = np.full((5, 5), sigma**2)
    np.fill_diagonal(W, 0.0)
    bound = np.trace(fisher_covariance(p, W, 0))
    err_w, err_c = [], []
    iu = np.triu_indices(5, 1)
    for _ in range(MC_TRIALS):
        noisy = G.copy()
        noisy[iu] += rng.normal(0, sigma, iu[0].size)
        noisy[(iu[1], iu[0])] = noisy[iu]
        M = classical_mds(noisy)
        X, _ = weighted_smacof(noisy, W, M)
        err_w.append((align_least_squares(X, p, 0).positions - p)[1:].reshape(-1))
        err_c.append((align_least_squares(M, p, 0).positions - p)[1:].reshape(-1))
    ratio_w = np.trace(np.cov(np.array(err_w).T)) / bound
    ratio_c = np.trace(np.cov(np.array(err_c).T)) / bound
    assert abs(ratio_w - 1.0) < CRB_TOLERANCE
    assert ratio_c > ratio_w


def test_a_fold_the_links_cannot_rule_out_widens_the_covariance():
    spread = _fold_case(w_self_r=1e4)  # self's link to r says next to nothing
    r_block = spread[4:6, 4:6]
    # the fold moves r by about 2 m along x, weighted about 1/2
    assert r_block[0, 0] > 1.0
    assert abs(r_block[1, 1]) < 0.2 * r_block[0, 0]


def test_a_fold_the_links_rule_out_adds_nothing():
    assert np.abs(_fold_case(w_self_r=0.01)).max() == 0.0


def test_improved_measurement_aligns_to_the_reference_and_has_a_bound(rng):
    p = random_points(rng, 5)
    p -= p[2]
    G = distance_matrix(p)
    W = np.full((5, 5), 0.04)
    np.fill_diagonal(W, 0.0)
    angle = 0.7
    seen = p @ rotation_matrix(angle) * np.array([-1.0, 1.0])  # a rotated mirror image
    use = np.ones(5, dtype=bool)
    use[2] = False
    measured, Q, stress = improved_measurement_kernel(G, W, seen, use, 2, 100, 1e-9, 0.5, 0.0)
    np.testing.assert_allclose(measured, seen, atol=1e-6)
    assert stress < 1e-10
    prior = 0.25 * np.mean(G[np.triu_indices(5, 1)] ** 2)  # (0.5 x RMS distance)^2
    assert Q.shape == (8, 8) and np.all(np.isfinite(Q))
    np.testing.assert_allclose(
        np.trace(Q), np.trace(fisher_covariance(seen, W, 2, prior_var_m2=prior)), rtol=1e-9
    )
