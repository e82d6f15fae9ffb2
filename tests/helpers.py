"""Geometry helpers shared by the numerical tests."""

from __future__ import annotations

import numpy as np


def random_points(rng: np.random.Generator, n: int, spread: float = 10.0) -> np.ndarray:
    """``n`` planar points with no two closer than 0.5 m (shape (n, 2))."""
    while True:
        p = rng.uniform(-spread, spread, size=(n, 2))
        d = np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        if d.min() > 0.5:
            return p


def distance_matrix(p: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances of points (n, 2), shape (n, n)."""
    return np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))


def inverse_variance_weights(W: np.ndarray) -> np.ndarray:
    """SMACOF weights ``1 / W`` off the diagonal, 0 on it (shape (m, m))."""
    m = W.shape[0]
    w = np.zeros((m, m))
    off = ~np.eye(m, dtype=bool)
    w[off] = 1.0 / W[off]
    return w
