"""Monte-Carlo measurement covariance of the MDS positions (Eq. 16-17)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def perturbed_distances(
    G: NDArray[np.float64], W: NDArray[np.float64], a: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Monte-Carlo inputs ``G + A o H`` of Eq. 17, clipped at zero.

    ``H = sqrt(W)`` element-wise (Eq. 16). ``A`` is symmetric with independent standard-normal
    entries above the diagonal (``A_ij = A_ji``) and a zero diagonal. The paper writes one scalar
    ``a`` for the whole matrix, which only rescales the formation and underestimates the
    covariance about tenfold; independent entries are what its words ("add random noise to the
    distance inputs") describe.

    Parameters
    ----------
    G : ndarray of shape (n, n)
        Symmetric distances [m].
    W : ndarray of shape (n, n)
        Their variances [m^2], finite.
    a : ndarray of shape (q, n (n - 1) / 2)
        Standard-normal draws, one row per run, in ``numpy.triu_indices(n, 1)`` order.

    Returns
    -------
    ndarray of shape (q, n, n)
        Perturbed symmetric distance matrices [m], zero diagonal, entries >= 0.
    """
    n = G.shape[0]
    iu, ju = np.triu_indices(n, 1)
    q = a.shape[0]
    if a.shape[1] != iu.size:
        raise ValueError(f"a must have shape (q, {iu.size}), got {a.shape}")
    upper = np.maximum(G[iu, ju] + a * np.sqrt(W[iu, ju]), 0.0)
    out = np.zeros((q, n, n))
    out[:, iu, ju] = upper
    out[:, ju, iu] = upper
    return out


def sample_covariance(aligned: NDArray[np.float64], self_index: int) -> NDArray[np.float64]:
    """``Q = cov(M_z)`` over the runs, of the stacked positions of every robot but self.

    Parameters
    ----------
    aligned : ndarray of shape (q, n, 2)
        Monte-Carlo positions aligned to the slot's measurement [m].
    self_index : int
        Row of the estimating robot (always at the origin).

    Returns
    -------
    ndarray of shape (2 (n - 1), 2 (n - 1))
        Sample covariance (``ddof = 1``) [m^2].
    """
    others = np.delete(aligned, self_index, axis=1)
    X = others.reshape(aligned.shape[0], -1)
    Xc = X - X.mean(axis=0)
    return Xc.T @ Xc / (X.shape[0] - 1)
