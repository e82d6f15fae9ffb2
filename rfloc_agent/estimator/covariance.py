"""Monte-Carlo measurement covariance of the MDS positions (Eq. 16-17)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit


@njit
def perturb_kernel(G, W, a, out):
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
    perturb_kernel(G, W, a, out)
    return out


@njit
def sample_covariance_kernel(aligned, self_index):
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
    return sample_covariance_kernel(aligned, int(self_index))


@njit
def _fisher_information_kernel(X, W, self_index):
    """Fisher information of the positions of every robot but self (self fixed at the origin)
    from independent Gaussian distance errors of variances ``W`` (``+inf``: no link)."""
    m = X.shape[0]
    d = 2 * (m - 1)
    block = np.empty(m, dtype=np.int64)
    e = 0
    for i in range(m):
        if i == self_index:
            block[i] = -1
        else:
            block[i] = e
            e += 2
    J = np.zeros((d, d))
    for i in range(m):
        for j in range(i + 1, m):
            if not math.isfinite(W[i, j]) or W[i, j] <= 0.0:
                continue
            dx = X[i, 0] - X[j, 0]
            dy = X[i, 1] - X[j, 1]
            norm = math.hypot(dx, dy)
            if norm <= 0.0:
                continue
            u0 = dx / norm
            u1 = dy / norm
            w = 1.0 / W[i, j]
            a00 = w * u0 * u0
            a01 = w * u0 * u1
            a11 = w * u1 * u1
            bi = block[i]
            bj = block[j]
            for b in (bi, bj):
                if b >= 0:
                    J[b, b] += a00
                    J[b, b + 1] += a01
                    J[b + 1, b] += a01
                    J[b + 1, b + 1] += a11
            if bi >= 0 and bj >= 0:
                J[bi, bj] -= a00
                J[bi, bj + 1] -= a01
                J[bi + 1, bj] -= a01
                J[bi + 1, bj + 1] -= a11
                J[bj, bi] -= a00
                J[bj, bi + 1] -= a01
                J[bj + 1, bi] -= a01
                J[bj + 1, bi + 1] -= a11
    return J


@njit
def fisher_covariance_kernel(X, W, self_index, prior_var):
    J = _fisher_information_kernel(X, W, self_index)
    d = J.shape[0]
    # the rotation about self, r_j = (-y_j, x_j): no distance sees it
    r = np.zeros(d)
    e = 0
    for i in range(X.shape[0]):
        if i == self_index:
            continue
        r[e] = -(X[i, 1] - X[self_index, 1])
        r[e + 1] = X[i, 0] - X[self_index, 0]
        e += 2
    norm = math.sqrt(np.sum(r * r))
    if norm > 0.0:
        r /= norm
    if prior_var > 0.0:
        for k in range(d):
            J[k, k] += 1.0 / prior_var
    else:
        J += np.outer(r, r)  # any positive weight: removed again below
    C = np.linalg.inv(J)
    # project the rotation out: it is what the alignment to the reference removes
    P = np.eye(d) - np.outer(r, r)
    return P @ C @ P


def fisher_covariance(
    X: NDArray[np.float64], W: NDArray[np.float64], self_index: int, prior_var_m2: float = 0.0
) -> NDArray[np.float64]:
    """Cramér-Rao covariance of relative positions, self at the origin (docs/design.md §6).

    ``J = sum_{i<j} a_ij a_ij' / W_ij`` with ``a_ij`` holding the unit vector ``u_ij`` from
    ``x_j`` to ``x_i`` in block ``i`` and ``-u_ij`` in block ``j``, over the robots other than
    self (self is the origin, which removes the translation); the bound is the pseudo-inverse
    ``J^+``, which also removes the rotation about self: the same gauge as the least-squares
    alignment about self of the scoring (docs/design.md §6) and of the ``improved`` profile.

    With ``prior_var_m2 > 0``, an isotropic prior of that variance on every position is added
    to ``J`` before inverting (and the rotation projected out after): directions that the links
    do not see at all (collinear or coincident robots) then get the prior's variance instead of
    none. With 0 the geometry must determine every position up to the rotation.

    Parameters
    ----------
    X : ndarray of shape (m, 2)
        Positions [m] (true ones for the bound; estimated ones for an estimate's covariance).
    W : ndarray of shape (m, m)
        Symmetric link variances [m^2]; ``+inf`` where a link is unknown.
    self_index : int
        Row of the robot at the origin.
    prior_var_m2 : float
        Variance of the weak position prior [m^2]; 0 for none (the bound itself).

    Returns
    -------
    ndarray of shape (2 (m - 1), 2 (m - 1))
        Covariance of the stacked positions of the robots other than self [m^2].
    """
    X = np.ascontiguousarray(X, dtype=float)
    W = np.ascontiguousarray(W, dtype=float)
    m = X.shape[0]
    if X.shape != (m, 2) or W.shape != (m, m) or not 0 <= self_index < m:
        raise ValueError(f"need X (m, 2), W (m, m) and 0 <= self_index < m; got {X.shape}")
    return fisher_covariance_kernel(X, W, int(self_index), float(prior_var_m2))


@njit
def _fisher_traces_kernel(X, W, self_index, out):
    """Per-robot trace of the bound for a batch: X (b, m, 2), W (b, m, m) -> out (b, m - 1)."""
    for k in range(X.shape[0]):
        C = fisher_covariance_kernel(X[k], W[k], self_index, 0.0)
        for r in range(out.shape[1]):
            out[k, r] = C[2 * r, 2 * r] + C[2 * r + 1, 2 * r + 1]


def fisher_traces(
    X: NDArray[np.float64], W: NDArray[np.float64], self_index: int
) -> NDArray[np.float64]:
    """Per-robot trace of :func:`fisher_covariance` for a batch of geometries.

    Parameters
    ----------
    X : ndarray of shape (b, m, 2)
        Positions [m].
    W : ndarray of shape (b, m, m)
        Link variances [m^2].
    self_index : int

    Returns
    -------
    ndarray of shape (b, m - 1)
        ``tr`` of each other robot's 2x2 block of the bound [m^2], in robot order.
    """
    X = np.ascontiguousarray(X, dtype=float)
    W = np.ascontiguousarray(W, dtype=float)
    out = np.empty((X.shape[0], X.shape[1] - 1))
    _fisher_traces_kernel(X, W, int(self_index), out)
    return out


def correlated_link_covariance(
    X: NDArray[np.float64],
    W: NDArray[np.float64],
    self_index: int,
    prior_var_m2: float,
    links: tuple[NDArray[np.intp], NDArray[np.intp]],
    link_cov_m2: NDArray[np.float64],
) -> NDArray[np.float64]:
    """What errors shared between links add to :func:`fisher_covariance` (docs/design.md §4.10).

    The weighted-least-squares positions move with the distances as ``dx = K dz``,
    ``K = Pr C A' W^-1``: ``A`` (L, 2 (m - 1)) the distances' Jacobian (rows as in
    :func:`fisher_covariance`), ``C`` the covariance :func:`fisher_covariance` inverts before
    the rotation ``Pr`` is projected out. Errors of covariance ``S`` on the distances that the
    link variances ``W`` do not describe -- such as the unknown part of the robots' range
    offsets, ``S = B M B'``, which every link of a robot shares -- add ``K S K'``.

    Parameters
    ----------
    X : ndarray of shape (m, 2)
        Positions [m].
    W : ndarray of shape (m, m)
        Link variances [m^2] (``+inf``: no link), as the estimate weighed them.
    self_index : int
        Row of the robot at the origin.
    prior_var_m2 : float
        The weak position prior of :func:`fisher_covariance` [m^2] (> 0): the same as the
        estimate's, so that ``K`` is its sensitivity.
    links : tuple of two int arrays of shape (L,)
        The links ``(i, j)`` that ``link_cov_m2`` is over.
    link_cov_m2 : ndarray of shape (L, L)
        Covariance ``S`` of the links' shared errors [m^2].

    Returns
    -------
    ndarray of shape (2 (m - 1), 2 (m - 1))
        ``K S K'`` [m^2], stacked as the robots other than self.
    """
    m = X.shape[0]
    i, j = links
    if X.shape != (m, 2) or W.shape != (m, m) or link_cov_m2.shape != (i.size, i.size):
        raise ValueError(
            f"need X (m, 2), W (m, m) and link_cov_m2 (L, L); got {X.shape}, {W.shape}, "
            f"{link_cov_m2.shape} for {i.size} links"
        )
    if not prior_var_m2 > 0:
        raise ValueError(f"prior_var_m2 must be > 0, got {prior_var_m2}")
    d = 2 * (m - 1)
    block = np.cumsum(np.arange(m) != self_index) * 2 - 2  # the block of each robot but self
    u = X[i] - X[j]
    norm = np.hypot(u[:, 0], u[:, 1])
    v = W[i, j]
    ok = np.isfinite(v) & (v > 0) & (norm > 0)
    w = np.divide(1.0, v, out=np.zeros_like(v), where=ok)
    u = u / np.where(norm > 0, norm, 1.0)[:, None]
    A = np.zeros((i.size, d))
    k = np.flatnonzero(ok)
    for ends, sign in ((i, 1.0), (j, -1.0)):
        mine = k[ends[k] != self_index]
        for axis in range(2):
            A[mine, block[ends[mine]] + axis] = sign * u[mine, axis]
    Aw = A * w[:, None]
    C = np.linalg.inv(A.T @ Aw + np.eye(d) / prior_var_m2)
    r = rotation_about_self(X, self_index)
    K = (C - np.outer(r, r @ C)) @ Aw.T
    return K @ link_cov_m2 @ K.T


def rotation_about_self(X: NDArray[np.float64], self_index: int) -> NDArray[np.float64]:
    """The unit direction of a rotation about self, ``r_j = (-y_j, x_j)`` relative to self for
    every robot but self, stacked: what no distance sees, and what the gauge of
    :func:`fisher_covariance` projects out.

    Parameters
    ----------
    X : ndarray of shape (m, 2)
        Positions [m].
    self_index : int
        Row of the robot at the origin.

    Returns
    -------
    ndarray of shape (2 (m - 1),)
        Unit norm (zero if every robot sits on self).
    """
    m = X.shape[0]
    rel = X[np.arange(m) != self_index] - X[self_index]
    r = np.empty(2 * (m - 1))
    r[0::2], r[1::2] = -rel[:, 1], rel[:, 0]
    norm = float(np.sqrt(r @ r))
    return r / norm if norm > 0 else r
