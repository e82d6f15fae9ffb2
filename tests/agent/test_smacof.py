"""Weighted SMACOF (``improved``): exact recovery, monotone stress, weights, input errors."""

import numpy as np
import pytest
from helpers import distance_matrix, inverse_variance_weights, random_points
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator.mds import classical_mds
from rfloc_agent.estimator.smacof import (
    smacof_kernel,
    stress_kernel,
    v_pinv_kernel,
    weighted_smacof,
)


# ------------------------------------------------------------------------------------ SMACOF
@given(st.integers(0, 2**31), st.integers(3, 8))
def test_smacof_recovers_exact_distances(seed, n):
    rng = np.random.default_rng(seed)
    p = random_points(rng, n)
    G = distance_matrix(p)
    W = np.where(np.eye(n, dtype=bool), 0.0, rng.uniform(0.1, 2.0, (n, n)))
    W = np.maximum(W, W.T)
    X, stress = weighted_smacof(G, W, classical_mds(G))
    np.testing.assert_allclose(distance_matrix(X), G, atol=1e-5)
    assert stress < 1e-8


@given(st.integers(0, 2**31))
def test_smacof_never_raises_the_stress(seed):
    rng = np.random.default_rng(seed)
    n = 6
    G = distance_matrix(random_points(rng, n)) + np.triu(rng.normal(0, 0.5, (n, n)), 1)
    G = np.abs(np.triu(G, 1) + np.triu(G, 1).T)
    W = np.where(np.eye(n, dtype=bool), 0.0, 0.3)
    w = inverse_variance_weights(W)
    Vp = v_pinv_kernel(w)
    X = rng.normal(0, 5, (n, 2))
    last = stress_kernel(G, w, X, np.empty((n, n)))
    for _ in range(30):
        now = smacof_kernel(G, w, Vp, X, 1, 0.0)
        assert now <= last * (1 + 1e-12)
        last = now


GUTTMAN_SAME = 1e-9  # m; rounding differences only


@given(st.integers(0, 2**31), st.integers(3, 9), st.integers(1, 12))
def test_smacof_is_the_guttman_transform_and_returns_its_iterates_stress(seed, n, steps):
    # X <- V^+ B(X) X (de Leeuw), written out with numpy; the kernel computes each iterate's
    # distances once, for its stress and for the next transform
    rng = np.random.default_rng(seed)
    G = distance_matrix(random_points(rng, n)) + np.triu(rng.uniform(0, 1.0, (n, n)), 1)
    G = np.triu(G, 1) + np.triu(G, 1).T
    W = np.where(np.eye(n, dtype=bool), 0.0, rng.uniform(0.1, 2.0, (n, n)))
    w = inverse_variance_weights(np.maximum(W, W.T))
    V = np.diag(w.sum(axis=1)) - w
    X = rng.normal(0, 5, (n, 2))
    expected = X.copy()
    for _ in range(steps):
        d = distance_matrix(expected)
        B = -np.divide(w * G, d, out=np.zeros_like(d), where=d > 1e-12)
        B[np.diag_indices(n)] = -B.sum(axis=1)
        expected = np.linalg.pinv(V) @ B @ expected
    stress = smacof_kernel(G, w, v_pinv_kernel(w), X, steps, 0.0)
    np.testing.assert_allclose(X, expected, atol=GUTTMAN_SAME)
    assert stress == stress_kernel(G, w, X, np.empty((n, n)))


def test_smacof_weights_follow_the_variances():
    # four robots on a square; one link reads 3 m too long but with a huge variance
    p = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
    G = distance_matrix(p)
    G[0, 2] = G[2, 0] = G[0, 2] + 3.0
    W = np.full((4, 4), 0.01)
    np.fill_diagonal(W, 0.0)
    W[0, 2] = W[2, 0] = 1e6
    X, _ = weighted_smacof(G, W, classical_mds(G))
    D = distance_matrix(X)
    off = ~np.eye(4, dtype=bool)
    off[0, 2] = off[2, 0] = False
    np.testing.assert_allclose(D[off], distance_matrix(p)[off], atol=1e-3)


def test_smacof_input_errors():
    with pytest.raises(ValueError, match="finite and > 0"):
        weighted_smacof(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        weighted_smacof(np.zeros((3, 3)), np.ones((3, 3)), np.zeros((4, 2)))
