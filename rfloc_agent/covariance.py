"""Monte-Carlo measurement covariance of the MDS positions (Eq. 16-17)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent._jit import njit


@njit
def _perturb(G, W, a, out):
    q = a.shape[0]
    n = G.shape[0]
    for z in range(q):
        e = 0
        for i in range(n):
            out[z, i, i] = 0.0
            for j in range(i + 1, n):
                v = G[i, j] + a[z, e] * math.sqrt(W[i, j])
                v = v if v > 0.0 else 0.0
                out[z, i, j] = v
                out[z, j, i] = v
                e += 1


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
    G = np.ascontiguousarray(G, dtype=float)
    W = np.ascontiguousarray(W, dtype=float)
    a = np.ascontiguousarray(a, dtype=float)
    n = G.shape[0]
    pairs = n * (n - 1) // 2
    if a.ndim != 2 or a.shape[1] != pairs:
        raise ValueError(f"a must have shape (q, {pairs}), got {a.shape}")
    out = np.empty((a.shape[0], n, n))
    _perturb(G, W, a, out)
    return out


@njit
def _sample_covariance(aligned, self_index):
    q = aligned.shape[0]
    n = aligned.shape[1]
    d = 2 * (n - 1)
    X = np.empty((q, d))
    for z in range(q):
        e = 0
        for i in range(n):
            if i == self_index:
                continue
            X[z, e] = aligned[z, i, 0]
            X[z, e + 1] = aligned[z, i, 1]
            e += 2
    mean = np.zeros(d)
    for z in range(q):
        mean += X[z]
    mean /= q
    Xc = X - mean
    return Xc.T @ Xc / (q - 1)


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
    aligned = np.ascontiguousarray(aligned, dtype=float)
    if aligned.ndim != 3 or aligned.shape[0] < 2 or aligned.shape[2] != 2:
        raise ValueError(f"aligned must have shape (q >= 2, n, 2), got {aligned.shape}")
    return _sample_covariance(aligned, int(self_index))
