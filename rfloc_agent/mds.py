"""Classical multidimensional scaling (Eq. 5).

``M = MDS(G)``: double-centre the squared distances, ``B = -1/2 J (G o G) J`` with
``J = I - 11'/n``, and keep the two largest eigenpairs, ``M = V_2 sqrt(Lambda_2)``. Negative
eigenvalues (distances that no planar point set could have) are clipped to zero.

The eigen-decomposition is cyclic Jacobi for small teams (n <= 8: exact to rounding and several
times faster than a LAPACK call on a 5 x 5 matrix) and LAPACK's ``syevd`` above.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent._jit import njit

JACOBI_MAX_N = 8
"""Largest matrix size decomposed with cyclic Jacobi; larger ones use LAPACK."""


@njit
def _jacobi_eigh(A: NDArray[np.float64], V: NDArray[np.float64]) -> None:
    """Cyclic Jacobi: on return ``A`` is diagonal (the eigenvalues), ``V`` the eigenvectors.

    ``A`` (n, n) must be symmetric and is overwritten. ``V`` holds the starting rotation on entry
    (the identity, or the eigenvectors of a nearby matrix with ``A`` already rotated into them)
    and the eigenvectors on return. Stops when the off-diagonal norm is below 1e-15 of the total
    (at most 50 sweeps).
    """
    n = A.shape[0]
    for _ in range(50):
        off = 0.0
        total = 0.0
        for i in range(n):
            for j in range(n):
                a2 = A[i, j] * A[i, j]
                total += a2
                if i != j:
                    off += a2
        if off <= 1e-30 * total:
            return
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                # A' = J' A J with J the rotation in the (p, q) plane; A stays symmetric.
                A[p, p] -= t * apq
                A[q, q] += t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                for k in range(n):
                    if k == p or k == q:
                        continue
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = A[p, k] = c * akp - s * akq
                    A[k, q] = A[q, k] = s * akp + c * akq
                for k in range(n):  # V J
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq


@njit
def _rotate_into(B: NDArray[np.float64], V: NDArray[np.float64], T: NDArray[np.float64]) -> None:
    """``B = V' B V`` in place for symmetric ``B``, with ``T`` as scratch (plain loops: BLAS calls
    cost more than they save at this size)."""
    n = B.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += B[i, k] * V[k, j]
            T[i, j] = acc
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for k in range(n):
                acc += V[k, i] * T[k, j]
            B[i, j] = acc
            B[j, i] = acc


@njit
def _mds_batch(G: NDArray[np.float64], dim: int, warm_start: bool) -> NDArray[np.float64]:
    """Classical MDS of each symmetric (n, n) matrix of ``G`` (b, n, n); returns (b, n, dim).

    With ``warm_start``, matrices after the first are perturbations of it (Monte-Carlo runs):
    Jacobi starts from the first matrix's eigenvectors, which needs fewer sweeps for the same
    result.
    """
    b = G.shape[0]
    n = G.shape[1]
    out = np.zeros((b, n, dim))
    B = np.empty((n, n))
    V = np.empty((n, n))
    V0 = np.eye(n)
    T = np.empty((n, n))
    row = np.empty(n)
    lam = np.empty(n)
    for k in range(b):
        grand = 0.0
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += G[k, i, j] * G[k, i, j]
            row[i] = s / n
            grand += s
        grand /= n * n
        # B = -1/2 J (G o G) J
        for i in range(n):
            for j in range(n):
                B[i, j] = -0.5 * (G[k, i, j] * G[k, i, j] - row[i] - row[j] + grand)
        if n <= JACOBI_MAX_N:
            if warm_start and k > 0:
                _rotate_into(B, V0, T)
                V[:, :] = V0
            else:
                V[:, :] = np.eye(n)
            _jacobi_eigh(B, V)
            if warm_start and k == 0:
                V0[:, :] = V
            for i in range(n):
                lam[i] = B[i, i]
        else:
            w, vec = np.linalg.eigh(B)
            lam[:] = w
            V[:, :] = vec
        order = np.argsort(-lam, kind="mergesort")
        for c in range(dim):
            col = order[c]
            # Set the signs of eigenvectors to enforce deterministic output.
            big = 0
            for i in range(1, n):
                if abs(V[i, col]) > abs(V[big, col]):
                    big = i
            sign = -1.0 if V[big, col] < 0.0 else 1.0
            scale = sign * math.sqrt(max(lam[col], 0.0))
            for i in range(n):
                out[k, i, c] = V[i, col] * scale
    return out


def classical_mds(G: NDArray[np.float64], dim: int = 2) -> NDArray[np.float64]:
    """Positions whose pairwise distances best match ``G`` in the classical-MDS sense.

    Deterministic: eigenvalues are taken in descending order and each eigenvector's sign is fixed
    so that its entry of largest magnitude is positive (as scikit-learn's ``svd_flip``).

    Parameters
    ----------
    G : ndarray of shape (..., n, n)
        Symmetric distance matrices [m] with zero diagonal; leading dimensions are a batch.
    dim : int
        Output dimension.

    Returns
    -------
    ndarray of shape (..., n, dim)
        Positions [m], centred on their centroid, up to rotation and reflection.
    """
    G = np.asarray(G, dtype=float)
    if G.ndim < 2 or G.shape[-1] != G.shape[-2]:
        raise ValueError(f"G must be square (..., n, n), got shape {G.shape}")
    n = G.shape[-1]
    if n < dim:
        raise ValueError(f"need at least {dim} points for {dim}-D MDS, got {n}")
    if not np.all(np.isfinite(G)):
        raise ValueError("G must be finite")
    if not np.allclose(G, np.swapaxes(G, -1, -2), rtol=0.0, atol=1e-9):
        raise ValueError("G must be symmetric")
    flat = np.ascontiguousarray(G.reshape(-1, n, n))
    return _mds_batch(flat, dim, False).reshape(*G.shape[:-2], n, dim)
