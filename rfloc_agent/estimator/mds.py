"""Classical multidimensional scaling (Eq. 5).

``M = MDS(G)``: double-centre the squared distances, ``B = -1/2 J (G o G) J`` with
``J = I - 11'/n``, and keep the two largest eigenpairs, ``M = V_2 sqrt(Lambda_2)``. Negative
eigenvalues (distances that no planar point set could have) are clipped to zero.

The eigen-decomposition is cyclic Jacobi on the (n - 1)-dimensional centred subspace for small
teams (n <= 8: exact to rounding and several times faster than a LAPACK call on a 5 x 5 matrix)
and LAPACK's ``syevd`` above.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

JACOBI_MAX_N = 8
"""Largest matrix size decomposed with cyclic Jacobi; larger ones use LAPACK."""


@njit
def _jacobi_eigh_kernel(A: NDArray[np.float64], V: NDArray[np.float64]) -> None:
    """Cyclic Jacobi: on return ``A`` is diagonal (the eigenvalues), ``V`` the eigenvectors.

    ``A`` (n, n) must be symmetric and is overwritten. ``V`` holds the identity on entry and the
    eigenvectors on return. Stops when the off-diagonal norm is below 1e-15 of the total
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
def _centring_basis_kernel(n: int) -> NDArray[np.float64]:
    """An orthonormal basis (n, n - 1) of the vectors orthogonal to ``1``: columns 1..n-1 of the
    Householder reflection that swaps ``e_0`` and ``1 / sqrt(n)``."""
    u = np.full(n, 1.0 / math.sqrt(n))
    u[0] -= 1.0
    uu = 0.0
    for i in range(n):
        uu += u[i] * u[i]
    basis = np.empty((n, n - 1))
    for i in range(n):
        for j in range(1, n):
            basis[i, j - 1] = (1.0 if i == j else 0.0) - 2.0 * u[i] * u[j] / uu
    return basis


@njit
def mds_kernel(G: NDArray[np.float64], dim: int) -> NDArray[np.float64]:
    """Classical MDS of each symmetric (n, n) matrix of ``G`` (b, n, n); returns (b, n, dim).

    ``B = -1/2 J (G o G) J`` has the null vector ``1``; with ``U`` an orthonormal basis of its
    complement, ``B = U C U'`` for the (n - 1) x (n - 1) matrix ``C = -1/2 U' (G o G) U``, so the
    eigenpairs of ``B`` are ``(mu, U w)`` for those ``(mu, w)`` of ``C``. Small problems
    decompose ``C`` by Jacobi; larger ones ``B`` by LAPACK.
    """
    b = G.shape[0]
    n = G.shape[1]
    out = np.zeros((b, n, dim))
    small = n <= JACOBI_MAX_N
    r = n - 1 if small else n
    U = _centring_basis_kernel(n)
    D2 = np.empty((n, n))
    T = np.empty((n, r))
    C = np.empty((r, r))
    W = np.empty((r, r))
    V = np.empty((n, r))
    row = np.empty(n)
    lam = np.empty(r)
    for k in range(b):
        for i in range(n):
            for j in range(n):
                D2[i, j] = G[k, i, j] * G[k, i, j]
        if small:
            # C = -1/2 U' D2 U, then C = W diag(lam) W' by Jacobi and V = U W
            for i in range(n):
                for j in range(r):
                    acc = 0.0
                    for m in range(n):
                        acc += D2[i, m] * U[m, j]
                    T[i, j] = acc
            for i in range(r):
                for j in range(i, r):
                    acc = 0.0
                    for m in range(n):
                        acc += U[m, i] * T[m, j]
                    C[i, j] = C[j, i] = -0.5 * acc
            for i in range(r):
                for j in range(r):
                    W[i, j] = 1.0 if i == j else 0.0
            _jacobi_eigh_kernel(C, W)
            for i in range(r):
                lam[i] = C[i, i]
            for i in range(n):
                for j in range(r):
                    acc = 0.0
                    for m in range(r):
                        acc += U[i, m] * W[m, j]
                    V[i, j] = acc
        else:
            grand = 0.0
            for i in range(n):
                s = 0.0
                for j in range(n):
                    s += D2[i, j]
                row[i] = s / n
                grand += s
            grand /= n * n
            B = np.empty((n, n))
            for i in range(n):
                for j in range(n):
                    B[i, j] = -0.5 * (D2[i, j] - row[i] - row[j] + grand)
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
    return mds_kernel(flat, dim).reshape(*G.shape[:-2], n, dim)
