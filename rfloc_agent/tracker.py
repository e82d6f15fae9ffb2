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

import numpy as np
from numpy.typing import NDArray

_S_FLOOR_M2 = 1e-9
"""Added to the innovation covariance's diagonal so that it is always invertible [m^2]."""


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
    diff = positions[:, None, :] - positions[None, :, :]
    norm = np.hypot(diff[..., 0], diff[..., 1])
    valid = known[:, None] & known[None, :] & np.isfinite(W) & (norm > 0)
    np.fill_diagonal(valid, False)
    safe_norm = np.where(valid, norm, 1.0)
    u_abs = np.abs(diff) / safe_norm[..., None]
    weights = np.where(valid, W, 0.0)
    return (weights[..., None] * u_abs).sum(axis=1) / n_team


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

    @property
    def initialised(self) -> bool:
        """Whether any other robot has a position estimate."""
        return int(self.known.sum()) > 1

    def _others(self, mask: NDArray[np.bool_]) -> NDArray[np.intp]:
        mask = mask.copy()
        mask[self.self_index] = False
        robots = np.flatnonzero(mask)
        return np.stack([2 * robots, 2 * robots + 1], axis=1).reshape(-1)

    def predict(self, process_var: NDArray[np.float64]) -> None:
        """Random-walk prediction (Eq. 11): ``P += diag(R)`` for the known robots.

        Parameters
        ----------
        process_var : ndarray of shape (n, 2)
            Per-robot ``(r^x, r^y)`` [m^2], e.g. from :func:`paper_process_variance`.
        """
        idx = self._others(self.known)
        self.P[idx, idx] += process_var.reshape(-1)[idx]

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
        old = self.known[sel // 2]
        upd, new = sel[old], sel[~old]
        Q_sel = measurement_cov
        if upd.size:
            k_idx = self._others(self.known)
            q_upd = np.flatnonzero(old)
            Q = Q_sel[np.ix_(q_upd, q_upd)]
            P_kk = self.P[np.ix_(k_idx, k_idx)]
            # H selects the updated robots among the known ones.
            h_cols = np.searchsorted(k_idx, upd)
            PHt = P_kk[:, h_cols]
            # S = H P H' + Q, floored: the Monte-Carlo Q is singular along the rotation that
            # the alignment removes, and the prior can be too (collinear robots give R = 0
            # across the line).
            S = PHt[h_cols, :] + Q + _S_FLOOR_M2 * np.eye(upd.size)
            # K = P H' S^-1
            K = np.linalg.solve(S, PHt.T).T
            y = z[upd] - pos[upd]
            pos[k_idx] += K @ y
            # Joseph form: P = (I - K H) P (I - K H)' + K Q K'
            IKH = np.eye(k_idx.size)
            IKH[:, h_cols] -= K
            P_new = IKH @ P_kk @ IKH.T + K @ Q @ K.T
            self.P[np.ix_(k_idx, k_idx)] = 0.5 * (P_new + P_new.T)
        if new.size:
            q_new = np.flatnonzero(~old)
            pos[new] = z[new]
            self.P[new, :] = 0.0
            self.P[:, new] = 0.0
            self.P[np.ix_(new, new)] = measurement_cov[np.ix_(q_new, q_new)]
            self.known[new // 2] = True
        self.positions = pos.reshape(self.n, 2)

    def covariances(self) -> NDArray[np.float64]:
        """Per-robot 2x2 position covariances [m^2], shape (n, 2, 2); zero for self."""
        idx = np.arange(self.n)
        blocks = self.P.reshape(self.n, 2, self.n, 2)
        return blocks[idx, :, idx, :]
