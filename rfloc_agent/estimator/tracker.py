"""Kalman filter over the team's relative positions (Eq. 10-15).

State (Eq. 10): the stacked 2-D positions ``[p_1 ... p_n]'`` [m] in the estimating robot's frame.
The estimating robot sits at the origin with zero covariance in every measurement, so its block
decouples exactly from the rest; it is held fixed at ``(0, 0)`` instead of being filtered.

* Prediction (Eq. 11): random walk, ``P(k) = P(k-1) + w(k)``, ``w ~ N(0, R)``, with the paper's
  heuristic ``R`` (Eq. 13-15) built from the link variances ``W``.
* Measurement (Eq. 12): the aligned MDS output ``P_bar(k) = P(k) + v(k)``, ``v ~ N(0, Q)``, with
  ``Q`` from the Monte-Carlo runs (Eq. 16-17).

The paper names the process noise ``R`` and the measurement noise ``Q``, the reverse of the usual
convention; the code says ``process_var`` and ``measurement_cov``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

_S_FLOOR_M2 = 1e-9
"""Added to the innovation covariance's diagonal so that it is always invertible [m^2]: the
Monte-Carlo ``Q`` is singular along the rotation that the alignment removes, and the prior can be
too (collinear robots give ``R = 0`` across their line)."""


@njit
def paper_process_variance_kernel(positions, known, W, n_team, out):
    n = positions.shape[0]
    for i in range(n):
        rx = 0.0
        ry = 0.0
        if known[i]:
            for j in range(n):
                if j == i or not known[j] or not math.isfinite(W[i, j]):
                    continue
                dx = positions[i, 0] - positions[j, 0]
                dy = positions[i, 1] - positions[j, 1]
                norm = math.hypot(dx, dy)
                if norm > 0.0:
                    rx += W[i, j] * abs(dx) / norm
                    ry += W[i, j] * abs(dy) / norm
        out[i, 0] = rx / n_team
        out[i, 1] = ry / n_team


def paper_process_variance(
    positions: NDArray[np.float64],
    known: NDArray[np.bool_],
    W: NDArray[np.float64],
    n_team: int,
) -> NDArray[np.float64]:
    """Per-robot random-walk variance ``r_i`` of Eq. 13-14.

    ``r_i = 1/n sum_{j != i} W(i, j) (|u_ij^x|, |u_ij^y|)`` with ``u_ij`` the unit vector from
    ``p_j(k-1)`` to ``p_i(k-1)`` (Eq. 13). Terms whose link is unknown (``W = inf``), whose other
    robot has no position yet, or whose two positions coincide are left out.

    Parameters
    ----------
    positions : ndarray of shape (n, 2)
        Positions at ``k - 1`` [m].
    known : ndarray of shape (n,), bool
        Robots that have a position.
    W : ndarray of shape (n, n)
        Symmetric link variances [m^2].
    n_team : int
        ``n`` of Eq. 14.

    Returns
    -------
    ndarray of shape (n, 2)
        ``(r_i^x, r_i^y)`` [m^2]; the diagonal of ``R`` (Eq. 15) is its flattening.
    """
    out = np.empty((positions.shape[0], 2))
    paper_process_variance_kernel(
        np.ascontiguousarray(positions, dtype=float),
        np.ascontiguousarray(known, dtype=np.bool_),
        np.ascontiguousarray(W, dtype=float),
        int(n_team),
        out,
    )
    return out


@njit
def _motion_variance_kernel(unmeasured, step_m, out):
    for i in range(unmeasured.shape[0]):
        a = unmeasured[i]
        v = step_m * step_m * (2 * a - 1) if a > 0 else 0.0
        out[i, 0] = v
        out[i, 1] = v


def motion_variance(
    unmeasured: NDArray[np.int64], step_m: float, out: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Per-slot growth of the position variance of robots not measured lately (``improved``).

    A robot last measured ``a`` slots ago may have moved ``a * step_m`` since (``step_m`` =
    speed x slot); its variance has grown by ``(a step_m)^2`` per axis in all, i.e. by
    ``step_m^2 (2 a - 1)`` in slot ``a``.

    Parameters
    ----------
    unmeasured : ndarray of shape (n,), int
        Slots since each robot was last measured, this one included (0: not growing).
    step_m : float
        Distance a robot may move in one slot [m].
    out : ndarray of shape (n, 2), optional

    Returns
    -------
    ndarray of shape (n, 2)
        Variance to add per axis [m^2].
    """
    if out is None:
        out = np.empty((unmeasured.shape[0], 2))
    _motion_variance_kernel(np.ascontiguousarray(unmeasured, dtype=np.int64), float(step_m), out)
    return out


@njit
def _add_process_noise_kernel(P, process_var, known, self_index):
    for i in range(known.shape[0]):
        if known[i] and i != self_index:
            P[2 * i, 2 * i] += process_var[i, 0]
            P[2 * i + 1, 2 * i + 1] += process_var[i, 1]


@njit
def _diagonal_blocks_kernel(P, out):
    for i in range(out.shape[0]):
        for a in range(2):
            for b in range(2):
                out[i, a, b] = P[2 * i + a, 2 * i + b]


@njit
def _cholesky_solve_kernel(S, B):
    """Solve ``S X = B`` for symmetric positive-definite ``S`` (u, u) and ``B`` (u, m)."""
    u = S.shape[0]
    Lc = np.zeros((u, u))
    for i in range(u):
        for j in range(i + 1):
            acc = S[i, j]
            for k in range(j):
                acc -= Lc[i, k] * Lc[j, k]
            if i == j:
                Lc[i, i] = math.sqrt(acc) if acc > 0.0 else 1e-300
            else:
                Lc[i, j] = acc / Lc[j, j]
    X = B.copy()
    m = B.shape[1]
    for c in range(m):
        for i in range(u):  # L y = b
            acc = X[i, c]
            for k in range(i):
                acc -= Lc[i, k] * X[k, c]
            X[i, c] = acc / Lc[i, i]
        for i in range(u - 1, -1, -1):  # L' x = y
            acc = X[i, c]
            for k in range(i + 1, u):
                acc -= Lc[k, i] * X[k, c]
            X[i, c] = acc / Lc[i, i]
    return X


@njit
def _kalman_update_kernel(pos, P, k_idx, h_cols, z, Q, floor):
    """Joseph-form KF update of the states ``k_idx`` measured at ``h_cols`` (in place)."""
    m = k_idx.shape[0]
    u = h_cols.shape[0]
    P_kk = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            P_kk[a, b] = P[k_idx[a], k_idx[b]]
    # S = H P H' + Q (+ floor I)
    S = np.empty((u, u))
    HP = np.empty((u, m))
    for c in range(u):
        for d in range(u):
            S[c, d] = P_kk[h_cols[c], h_cols[d]] + Q[c, d]
        S[c, c] += floor
        for a in range(m):
            HP[c, a] = P_kk[h_cols[c], a]
    # K = P H' S^-1, i.e. K' = S^-1 H P (S and P symmetric)
    Kt = _cholesky_solve_kernel(S, HP)
    y = np.empty(u)
    for c in range(u):
        y[c] = z[c] - pos[k_idx[h_cols[c]]]
    for a in range(m):
        acc = 0.0
        for c in range(u):
            acc += Kt[c, a] * y[c]
        pos[k_idx[a]] += acc
    # Joseph form: P = (I - K H) P (I - K H)' + K Q K'
    A = np.eye(m)
    for a in range(m):
        for c in range(u):
            A[a, h_cols[c]] -= Kt[c, a]
    AP = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for e in range(m):
                acc += A[a, e] * P_kk[e, b]
            AP[a, b] = acc
    KQ = np.zeros((m, u))
    for a in range(m):
        for d in range(u):
            acc = 0.0
            for c in range(u):
                acc += Kt[c, a] * Q[c, d]
            KQ[a, d] = acc
    for a in range(m):
        for b in range(a, m):
            acc = 0.0
            for e in range(m):
                acc += AP[a, e] * A[b, e]
            for d in range(u):
                acc += KQ[a, d] * Kt[d, b]
            P[k_idx[a], k_idx[b]] = acc
            P[k_idx[b], k_idx[a]] = acc


class PositionTracker:
    """Kalman filter over the relative positions of the whole team (Eq. 10-15).

    Parameters
    ----------
    n : int
        Team size.
    self_index : int
        Index of the estimating robot, fixed at the origin.

    Attributes
    ----------
    positions : ndarray of shape (n, 2)
        Current estimate [m]; rows of unknown robots are zero.
    P : ndarray of shape (2n, 2n)
        Covariance of the stacked positions [m^2]; self's rows and columns are zero.
    known : ndarray of shape (n,), bool
        Robots with a position estimate; self is always known.
    """

    def __init__(self, n: int, self_index: int) -> None:
        self.n = n
        self.self_index = self_index
        self.positions = np.zeros((n, 2))
        self.P = np.zeros((2 * n, 2 * n))
        self.known = np.zeros(n, dtype=bool)
        self.known[self_index] = True
        self._index_cache: dict[bytes | int, NDArray[np.intp]] = {}

    @property
    def initialised(self) -> bool:
        """Whether any other robot has a position estimate."""
        return int(self.known.sum()) > 1

    def _others(self, mask: NDArray[np.bool_]) -> NDArray[np.intp]:
        """State indices ``[2r, 2r + 1, ...]`` of the robots in ``mask`` other than self."""
        key = mask.tobytes()
        idx = self._index_cache.get(key)
        if idx is None:
            mask = mask.copy()
            mask[self.self_index] = False
            robots = np.flatnonzero(mask)
            idx = np.stack([2 * robots, 2 * robots + 1], axis=1).reshape(-1)
            self._index_cache[key] = idx
        return idx

    def predict(self, process_var: NDArray[np.float64]) -> None:
        """Random-walk prediction (Eq. 11): ``P += diag(R)`` for the known robots.

        Parameters
        ----------
        process_var : ndarray of shape (n, 2)
            Per-robot ``(r^x, r^y)`` [m^2], e.g. from :func:`paper_process_variance`.
        """
        _add_process_noise_kernel(self.P, process_var, self.known, self.self_index)

    def update(
        self,
        measured: NDArray[np.float64],
        measurement_cov: NDArray[np.float64],
        selected: NDArray[np.bool_],
    ) -> None:
        """Measurement update with aligned MDS positions (Eq. 12).

        Robots already known get a Kalman update (Joseph form); robots seen for the first time
        are initialised from the measurement with its covariance.

        Parameters
        ----------
        measured : ndarray of shape (n, 2)
            Aligned positions [m]; only rows in ``selected`` are read.
        measurement_cov : ndarray of shape (2m, 2m)
            Covariance of the stacked positions of the ``m`` selected robots other than self, in
            team order [m^2].
        selected : ndarray of shape (n,), bool
            Robots in the measurement.
        """
        sel = self._others(selected)
        if sel.size == 0:
            return
        pos = self.positions.reshape(-1)
        z = measured.reshape(-1)
        k_idx = self._others(self.known)
        if sel is k_idx:  # cached index arrays: the same mask gives the same object
            # The steady state: every known robot measured, and no new one.
            _kalman_update_kernel(
                pos, self.P, k_idx, self._arange(k_idx.size), z[sel], measurement_cov, _S_FLOOR_M2
            )
            return
        old = self.known[sel // 2]
        upd, new = sel[old], sel[~old]
        if upd.size:
            if upd.size == sel.size:
                Q = measurement_cov
            else:
                q_upd = np.flatnonzero(old)
                Q = np.ascontiguousarray(measurement_cov[np.ix_(q_upd, q_upd)])
            h_cols = np.searchsorted(k_idx, upd)
            _kalman_update_kernel(pos, self.P, k_idx, h_cols, z[upd], Q, _S_FLOOR_M2)
        if new.size:
            q_new = np.flatnonzero(~old)
            pos[new] = z[new]
            self.P[new, :] = 0.0
            self.P[:, new] = 0.0
            self.P[np.ix_(new, new)] = measurement_cov[np.ix_(q_new, q_new)]
            self.known[new // 2] = True

    def reset(
        self,
        measured: NDArray[np.float64],
        measurement_cov: NDArray[np.float64],
        selected: NDArray[np.bool_],
    ) -> None:
        """Take the measurement as the state of the selected robots (``improved`` profile).

        Successive measurements share most of their ranging errors (the link filters carry
        them from slot to slot), so fusing them as independent would shrink the covariance
        below the error; the measurement already holds the links' whole history, and it
        replaces the state. Robots not selected keep their state, uncorrelated with the rest.

        Parameters are those of :meth:`update`.
        """
        sel = self._others(selected)
        if sel.size == 0:
            return
        self.positions.reshape(-1)[sel] = measured.reshape(-1)[sel]
        self.P[sel, :] = 0.0
        self.P[:, sel] = 0.0
        self.P[np.ix_(sel, sel)] = measurement_cov
        self.known[sel // 2] = True

    def _arange(self, size: int) -> NDArray[np.intp]:
        found = self._index_cache.get(size)
        if found is None:
            found = self._index_cache[size] = np.arange(size)
        return found

    def covariances(self) -> NDArray[np.float64]:
        """Per-robot 2x2 position covariances [m^2], shape (n, 2, 2); zero for self."""
        out = np.empty((self.n, 2, 2))
        _diagonal_blocks_kernel(self.P, out)
        return out
