"""Weighted SMACOF: positions whose distances fit the measured ones in weighted least squares.

Minimises the weighted stress (docs/design.md §4, ``improved`` profile)

    sigma(X) = sum_{i<j} w_ij (||x_i - x_j|| - g_ij)^2,    w_ij = 1 / W_ij,

by the Guttman transform ``X <- V^+ B(X) X`` (de Leeuw's majorisation; every step lowers the
stress), where ``V = sum_{i<j} w_ij (e_i - e_j)(e_i - e_j)'`` and ``B(X)`` has
``b_ij = -w_ij g_ij / d_ij(X)`` off the diagonal (0 where ``d_ij = 0``) and ``b_ii = -sum_j b_ij``.
With weights equal to the inverse link variances, the minimiser is the maximum-likelihood
configuration under independent Gaussian distance errors, whose covariance reaches the
Cramér-Rao bound (:func:`rfloc_agent.estimator.covariance.fisher_covariance`) to first order;
classical MDS
(Eq. 5) weighs every link alike and lands above it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

DEFAULT_MAX_ITERATIONS = 100
DEFAULT_TOLERANCE = 1e-7
"""Stop when the stress drops by less than this fraction in one iteration."""


@njit
def stress_kernel(G, w, X, D):
    """The weighted stress of ``X`` (m, 2); fills the upper triangle of ``D`` (m, m) with its
    distances [m] (SMACOF's next Guttman transform needs them)."""
    m = G.shape[0]
    s = 0.0
    for i in range(m):
        for j in range(i + 1, m):
            # not math.hypot: its care for overflow made it most of SMACOF's time (positions
            # are within 1e6 m, where the plain square root is as accurate, to about an ulp)
            dx = X[i, 0] - X[j, 0]
            dy = X[i, 1] - X[j, 1]
            d = math.sqrt(dx * dx + dy * dy)
            D[i, j] = d
            s += w[i, j] * (d - G[i, j]) ** 2
    return s


@njit
def v_pinv_kernel(w):
    """``V^+`` of the weight Laplacian, ``(V + 11'/m)^-1 - 11'/m`` (the graph is connected)."""
    m = w.shape[0]
    V = np.empty((m, m))
    for i in range(m):
        acc = 0.0
        for j in range(m):
            if j != i:
                V[i, j] = -w[i, j] + 1.0 / m
                acc += w[i, j]
        V[i, i] = acc + 1.0 / m
    Vi = np.linalg.inv(V)
    for i in range(m):
        for j in range(m):
            Vi[i, j] -= 1.0 / m
    return Vi


@njit
def _times_positions_kernel(A, P, out):
    """``out`` (m, 2) = ``A`` (m, m) times positions ``P`` (m, 2); ``out`` is not ``P``.

    Both coordinates in one pass over ``A``: two independent sums, each in the order of the
    columns, as two separate products would add them."""
    m = A.shape[0]
    for i in range(m):
        a0 = 0.0
        a1 = 0.0
        for j in range(m):
            a = A[i, j]
            a0 += a * P[j, 0]
            a1 += a * P[j, 1]
        out[i, 0] = a0
        out[i, 1] = a1


@njit
def smacof_kernel(G, w, Vp, X, max_iterations, tolerance):
    """Run the Guttman transform from ``X`` (m, 2), in place; returns the final stress."""
    # the distances that give an iterate's stress are those its Guttman transform needs: each
    # is computed once per iteration
    m = G.shape[0]
    B = np.empty((m, m))
    BX = np.empty((m, 2))
    D = np.empty((m, m))
    stress = stress_kernel(G, w, X, D)
    for _ in range(max_iterations):
        for i in range(m):
            B[i, i] = 0.0
        for i in range(m):
            for j in range(i + 1, m):
                d = D[i, j]
                b = -w[i, j] * G[i, j] / d if d > 1e-12 else 0.0
                B[i, j] = B[j, i] = b
                B[i, i] -= b
                B[j, j] -= b
        _times_positions_kernel(B, X, BX)
        _times_positions_kernel(Vp, BX, X)
        new = stress_kernel(G, w, X, D)
        done = stress - new <= tolerance * stress
        stress = new
        if done:
            break
    return stress


def weighted_smacof(
    G: NDArray[np.float64],
    W: NDArray[np.float64],
    X0: NDArray[np.float64],
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    tolerance: float = DEFAULT_TOLERANCE,
) -> tuple[NDArray[np.float64], float]:
    """Weighted-stress positions from the start ``X0``.

    Parameters
    ----------
    G : ndarray of shape (m, m)
        Symmetric distances [m], zero diagonal.
    W : ndarray of shape (m, m)
        Their variances [m^2], finite and > 0 off the diagonal; weights are ``1 / W``.
    X0 : ndarray of shape (m, 2)
        Starting positions [m] (e.g. classical MDS, or the previous estimate).
    max_iterations : int
    tolerance : float
        Relative stress decrease below which the iteration stops.

    Returns
    -------
    X : ndarray of shape (m, 2)
        Positions [m], centred on their centroid.
    stress : float
        Final weighted stress [-] (a chi-square: sum of squared normalised residuals).
    """
    G = np.ascontiguousarray(G, dtype=float)
    W = np.asarray(W, dtype=float)
    m = G.shape[0]
    if G.shape != (m, m) or W.shape != (m, m) or np.shape(X0) != (m, 2):
        raise ValueError(f"need G, W of shape (m, m) and X0 of shape (m, 2), got {G.shape}")
    off = ~np.eye(m, dtype=bool)
    if not (np.all(np.isfinite(W[off])) and np.all(W[off] > 0)):
        raise ValueError("W must be finite and > 0 off the diagonal")
    w = np.zeros((m, m))
    w[off] = 1.0 / W[off]
    X = np.array(X0, dtype=float)
    stress = smacof_kernel(G, w, v_pinv_kernel(w), X, int(max_iterations), float(tolerance))
    return X, float(stress)
