"""The team's distance and variance rows (Eq. 1-2) and their symmetrisation (Eq. 3-4)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def symmetrise(
    D: NDArray[np.float64], V: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Symmetric distance and variance matrices from the team's rows (Eq. 3-4).

    ``G(i, j) = D(i, j)`` and ``W(i, j) = V(i, j)`` if ``V(i, j) < V(j, i)``, otherwise the
    ``(j, i)`` entries: each link takes the direction measured with the smaller variance.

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
    D = np.asarray(D, dtype=float)
    V = np.asarray(V, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1] or D.shape != V.shape:
        raise ValueError(f"D and V must be square and of one shape, got {D.shape} and {V.shape}")
    take_row = V < V.T
    G = np.where(take_row, D, D.T)
    W = np.where(take_row, V, V.T)
    np.fill_diagonal(G, 0.0)
    np.fill_diagonal(W, 0.0)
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
    unknown = ~np.isfinite(W)
    selected = np.ones(W.shape[0], dtype=bool)
    while True:
        missing = unknown & selected[:, None] & selected[None, :]
        if not missing.any():
            return selected
        counts = missing.sum(axis=1)
        counts[self_index] = -1  # an unknown link of self is also one of the other robot's
        worst = int(np.flatnonzero(counts == counts.max())[-1])
        selected[worst] = False
