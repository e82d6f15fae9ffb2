"""Covariances: the Monte-Carlo perturbation and sample covariance (Eq. 16-17), and the
Fisher-information covariance (docs/design.md §6)."""

import math

import numpy as np
import pytest
from helpers import distance_matrix, random_points
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator.alignment import align_least_squares, rotation_matrix
from rfloc_agent.estimator.covariance import (
    correlated_link_covariance,
    fisher_covariance,
    fisher_traces,
    perturbed_distances,
    sample_covariance,
)
from rfloc_agent.estimator.mds import classical_mds

TIGHT = 1e-12


# ------------------------------------------------------------------------- Fisher covariance
def _reference_bound(X, W, self_index):
    """J^+ straight from the definition of docs/design.md §6, with numpy's pseudo-inverse."""
    m = X.shape[0]
    others = [i for i in range(m) if i != self_index]
    col = {r: 2 * k for k, r in enumerate(others)}
    J = np.zeros((2 * (m - 1), 2 * (m - 1)))
    for i in range(m):
        for j in range(i + 1, m):
            u = (X[i] - X[j]) / np.linalg.norm(X[i] - X[j])
            a = np.zeros(2 * (m - 1))
            if i in col:
                a[col[i] : col[i] + 2] = u
            if j in col:
                a[col[j] : col[j] + 2] = -u
            J += np.outer(a, a) / W[i, j]
    return np.linalg.pinv(J, rcond=1e-10)


@given(st.integers(0, 2**31), st.integers(3, 7), st.integers(0, 6))
def test_fisher_covariance_is_the_pseudo_inverse_of_design_6(seed, n, s):
    rng = np.random.default_rng(seed)
    s = s % n
    X = random_points(rng, n)
    W = rng.uniform(0.05, 1.0, (n, n))
    W = np.triu(W, 1) + np.triu(W, 1).T
    C = fisher_covariance(X, W, s)
    np.testing.assert_allclose(C, _reference_bound(X, W, s), atol=1e-8, rtol=1e-6)
    np.testing.assert_allclose(C, C.T, atol=1e-12)
    assert np.linalg.eigvalsh(C).min() > -1e-10


@given(st.integers(0, 2**31), st.floats(-math.pi, math.pi), st.floats(0.1, 10.0))
def test_fisher_covariance_rotates_with_the_geometry_and_scales_with_w(seed, angle, k):
    rng = np.random.default_rng(seed)
    X = random_points(rng, 5)
    X -= X[1]
    W = rng.uniform(0.05, 1.0, (5, 5))
    W = np.triu(W, 1) + np.triu(W, 1).T
    C = fisher_covariance(X, W, 1)
    R = rotation_matrix(angle)  # row vectors: x R
    big = np.kron(np.eye(4), R)
    np.testing.assert_allclose(fisher_covariance(X @ R, W, 1), big.T @ C @ big, atol=1e-9)
    np.testing.assert_allclose(fisher_covariance(X, k * W, 1), k * C, rtol=1e-8, atol=1e-12)


def test_fisher_covariance_prior_bounds_unseen_directions():
    # four robots on a line: the links see nothing across it
    X = np.array([[0.0, 0.0], [2.0, 0.0], [5.0, 0.0], [9.0, 0.0]])
    W = np.full((4, 4), 0.1)
    C = fisher_covariance(X, W, 0, prior_var_m2=4.0)
    across = C[1::2, 1::2].diagonal()  # y variances
    assert np.all(across > 0.5) and np.all(across <= 4.0 + TIGHT)
    along = C[0::2, 0::2].diagonal()
    assert np.all(along < 0.5)


def test_fisher_traces_batch_matches_single(rng):
    X = np.stack([random_points(rng, 4) for _ in range(3)])
    W = np.full((3, 4, 4), 0.2)
    out = fisher_traces(X, W, 2)
    for k in range(3):
        C = fisher_covariance(X[k], W[k], 2)
        np.testing.assert_allclose(out[k], C.diagonal().reshape(-1, 2).sum(1), atol=1e-12)


def test_perturbed_distances_are_symmetric_clipped_and_zero_on_diagonal(rng):
    G = distance_matrix(random_points(rng, 5, spread=1.0))
    W = np.full((5, 5), 4.0)
    a = rng.normal(size=(50, 10))
    out = perturbed_distances(G, W, a)
    np.testing.assert_array_equal(out, out.transpose(0, 2, 1))
    assert np.all(out >= 0)
    assert np.all(out[:, range(5), range(5)] == 0)
    iu = np.triu_indices(5, 1)
    unclipped = G[iu] + 2.0 * a
    np.testing.assert_allclose(out[:, iu[0], iu[1]], np.maximum(unclipped, 0))


def test_perturbed_distances_shape_error():
    with pytest.raises(ValueError, match="shape"):
        perturbed_distances(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((2, 4)))


def test_sample_covariance_known_answer():
    runs = np.zeros((3, 2, 2))
    runs[:, 1] = [[1.0, 0.0], [2.0, 1.0], [3.0, 2.0]]
    Q = sample_covariance(runs, self_index=0)
    np.testing.assert_allclose(Q, [[1.0, 1.0], [1.0, 1.0]])


def test_independent_noise_gives_a_larger_covariance_than_one_scalar(rng):
    """Why A has independent entries (docs/design.md §4.7): a single scalar only rescales the
    formation."""

    p = random_points(rng, 5)
    p -= p[0]
    G = distance_matrix(p)
    W = np.full((5, 5), 0.4)
    q = 2000
    indep = perturbed_distances(G, W, rng.normal(size=(q, 10)))
    scalar = perturbed_distances(G, W, np.repeat(rng.normal(size=(q, 1)), 10, axis=1))
    trace = []
    for batch in (indep, scalar):
        aligned = align_least_squares(classical_mds(batch), p, 0).positions
        trace.append(np.trace(sample_covariance(aligned, 0)))
    assert trace[0] > 3 * trace[1]


# ------------------------------------------------------------ errors shared between links
TINY_PRIOR_M2 = 1e6
"""A position prior so weak that it changes nothing the links see [m^2] (a tiny weight)."""


@given(st.integers(0, 2**31), st.integers(3, 7), st.integers(0, 6))
def test_independent_link_errors_propagate_to_the_fisher_covariance(seed, n, s):
    """``K S K'`` with ``S`` the links' own variances is the Fisher covariance less what the
    prior adds: with ``C = (A' W^-1 A + I/p)^-1``, ``K W K' = Pr C (C^-1 - I/p) C Pr =
    F - F F / p`` (``F = Pr C Pr``; the rotation is an eigenvector of ``C``)."""
    rng = np.random.default_rng(seed)
    s = s % n
    X = random_points(rng, n)
    W = rng.uniform(0.05, 1.0, (n, n))
    W = np.triu(W, 1) + np.triu(W, 1).T
    iu = np.triu_indices(n, 1)
    prior = 50.0
    shared = correlated_link_covariance(X, W, s, prior, iu, np.diag(W[iu]))
    F = fisher_covariance(X, W, s, prior)
    np.testing.assert_allclose(shared, F - F @ F / prior, atol=1e-9, rtol=1e-7)


@given(st.integers(0, 2**31), st.integers(4, 6), st.integers(0, 5))
def test_k_is_the_least_squares_positions_sensitivity_to_the_distances(seed, n, s):
    """Known answer by finite differences: distances moved by ``±eps dz``, the weighted-least-
    squares positions aligned about self onto the unmoved ones move by ``±eps K dz``; with
    ``S = dz dz'``, ``K S K'`` is the outer product of that move."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    s = s % n
    X = random_points(rng, n)
    X = X - X[s]
    W = rng.uniform(0.05, 1.0, (n, n))
    W = np.triu(W, 1) + np.triu(W, 1).T
    np.fill_diagonal(W, 1.0)
    iu = np.triu_indices(n, 1)
    dz = rng.normal(0.0, 1.0, iu[0].size)
    eps = 1e-5

    def aligned(step: float) -> np.ndarray:
        # the weighted-least-squares optimum to the last digit (SMACOF creeps along a nearly
        # collinear team's soft direction), aligned about self onto the unmoved positions
        z = distance_matrix(X)[iu] + step * dz
        scale = 1.0 / np.sqrt(W[iu])

        def residuals(flat: np.ndarray) -> np.ndarray:
            P = flat.reshape(n, 2)
            return (np.hypot(*(P[iu[0]] - P[iu[1]]).T) - z) * scale

        fit = least_squares(residuals, X.ravel(), xtol=1e-15, ftol=1e-15, gtol=1e-15)
        return align_least_squares(fit.x.reshape(n, 2), X, s, allow_mirror=False).positions

    # a central difference: its error is third order, which a nearly collinear team needs
    others = np.arange(n) != s
    move = ((aligned(eps) - aligned(-eps))[others] / (2 * eps)).ravel()
    shared = correlated_link_covariance(X, W, s, TINY_PRIOR_M2, iu, np.outer(dz, dz))
    np.testing.assert_allclose(shared, np.outer(move, move), atol=1e-3 * np.abs(move).max() ** 2)
