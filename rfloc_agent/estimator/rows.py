"""The team's distance and variance rows (Eq. 1-2) and their symmetrisation: Eq. 3-4 for the
``paper`` profile, inverse-variance fusion of both directions for ``improved``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit


@njit
def symmetrise_kernel(D, V, G, W):
    n = D.shape[0]
    for i in range(n):
        G[i, i] = 0.0
        W[i, i] = 0.0
        for j in range(i + 1, n):
            if V[i, j] < V[j, i]:
                G[i, j] = G[j, i] = D[i, j]
                W[i, j] = W[j, i] = V[i, j]
            else:
                G[i, j] = G[j, i] = D[j, i]
                W[i, j] = W[j, i] = V[j, i]


@njit
def fuse_kernel(D, V, age_var, G, W):
    n = D.shape[0]
    for i in range(n):
        G[i, i] = 0.0
        W[i, i] = 0.0
        for j in range(i + 1, n):
            v1 = V[i, j] + age_var[i]
            v2 = V[j, i] + age_var[j]
            if not math.isfinite(v1):
                G[i, j] = G[j, i] = D[j, i]
                W[i, j] = W[j, i] = v2
            elif not math.isfinite(v2):
                G[i, j] = G[j, i] = D[i, j]
                W[i, j] = W[j, i] = v1
            else:
                w = v1 * v2 / (v1 + v2) if v1 + v2 > 0.0 else 0.0
                g = (D[i, j] * v2 + D[j, i] * v1) / (v1 + v2) if v1 + v2 > 0.0 else D[i, j]
                G[i, j] = G[j, i] = g
                W[i, j] = W[j, i] = w


@njit
def select_connected_kernel(W, self_index, selected):
    n = W.shape[0]
    for i in range(n):
        selected[i] = True
    counts = np.zeros(n, dtype=np.int64)
    while True:
        worst = -1
        most = 0
        for i in range(n):
            counts[i] = 0
            if not selected[i]:
                continue
            for j in range(n):
                if selected[j] and not math.isfinite(W[i, j]):
                    counts[i] += 1
            # an unknown link of self is also one of the other robot's
            if i != self_index and counts[i] > 0 and counts[i] >= most:
                most = counts[i]
                worst = i
        if worst < 0:
            return
        selected[worst] = False


def symmetrise(
    D: NDArray[np.float64], V: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Symmetric distance and variance matrices from the team's rows (Eq. 3-4).

    ``G(i, j) = D(i, j)`` and ``W(i, j) = V(i, j)`` if ``V(i, j) < V(j, i)``, otherwise the
    ``(j, i)`` entries: each link takes the direction measured with the smaller variance. Eq. 3
    is applied to the upper triangle (``i < j``) and mirrored, so that ties (which Eq. 3 applied
    to both triangles would resolve asymmetrically) take robot ``j``'s entry and ``G`` stays
    symmetric.

    Parameters
    ----------
    D : ndarray of shape (n, n)
        Row ``i`` holds robot ``i``'s distance estimates ``d_ij`` [m] (Eq. 1).
    V : ndarray of shape (n, n)
        Their variances ``s_ij^00`` [m^2] (Eq. 2); ``+inf`` where a link was never measured.

    Returns
    -------
    G : ndarray of shape (n, n)
        Symmetric distances [m], zero diagonal.
    W : ndarray of shape (n, n)
        Symmetric variances [m^2], zero diagonal; ``+inf`` for links unknown in both directions.
    """
    D = np.ascontiguousarray(D, dtype=float)
    V = np.ascontiguousarray(V, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape != V.shape:
        raise ValueError(f"D and V must be square and of one shape, got {D.shape} and {V.shape}")
    G = np.empty_like(D)
    W = np.empty_like(V)
    symmetrise_kernel(D, V, G, W)
    return G, W


def fuse(
    D: NDArray[np.float64], V: NDArray[np.float64], age_var: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Symmetric distances and variances by fusing both directions of each link (``improved``).

    Robots ``i`` and ``j`` estimate their distance with independent measurements (each its own
    ranging exchanges and the RSSI of the other's frames), so the two directions are combined
    by inverse-variance weighting instead of keeping only the better one (Eq. 3-4):
    ``W = v1 v2 / (v1 + v2)``, ``G = (d_ij v2 + d_ji v1) / (v1 + v2)``, with
    ``v1 = V(i, j) + age_var(i)`` and ``v2 = V(j, i) + age_var(j)``. ``age_var`` grows the
    variances of rows received some time ago, whose robots have moved since. A direction never
    measured (``+inf``) leaves the other.

    Parameters
    ----------
    D, V : ndarray of shape (n, n)
        The team's rows of distances [m] and variances [m^2] (Eq. 1-2).
    age_var : ndarray of shape (n,)
        Variance added to every entry of row ``i`` for its age [m^2] (0 for a fresh row).

    Returns
    -------
    G, W : ndarray of shape (n, n)
        Symmetric distances [m] and variances [m^2], zero diagonals.
    """
    D = np.ascontiguousarray(D, dtype=float)
    V = np.ascontiguousarray(V, dtype=float)
    age_var = np.ascontiguousarray(age_var, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape != V.shape:
        raise ValueError(f"D and V must be square and of one shape, got {D.shape} and {V.shape}")
    if age_var.shape != (D.shape[0],) or not np.all(age_var >= 0):
        raise ValueError(f"age_var must be (n,) and >= 0, got {age_var}")
    G = np.empty_like(D)
    W = np.empty_like(V)
    fuse_kernel(D, V, age_var, G, W)
    return G, W


def select_connected(W: NDArray[np.float64], self_index: int) -> NDArray[np.bool_]:
    """Robots that can enter this slot's estimate: every pair among them has a known link.

    While some link among the selected robots is unknown (``W = inf``), the robot other than
    self with the most unknown links is left out (ties: the one with the highest index).

    Parameters
    ----------
    W : ndarray of shape (n, n)
        Symmetric link variances [m^2] from :func:`symmetrise`.
    self_index : int
        The estimating robot, never left out.

    Returns
    -------
    ndarray of shape (n,), bool
        The selected robots.
    """
    W = np.ascontiguousarray(W, dtype=float)
    selected = np.empty(W.shape[0], dtype=bool)
    select_connected_kernel(W, int(self_index), selected)
    return selected
