"""Per-robot range offsets learned online from the team's redundant geometry
(``docs/design.md`` §4.10).

A real two-way-ranging radio reads long by an offset of its own (antenna delay, body and mount
of the robot): the range of robots ``i`` and ``j`` is ``z_ij = d_ij + o_i + o_j + v`` with
offsets of tens of centimetres that drift slowly (the TIERS data: +0.07 to +0.6 m per robot).
A team of ``n`` robots measures ``n (n - 1) / 2`` links but has only ``2 n - 3`` degrees of
freedom of shape: what the shape cannot explain is evidence about the offsets. Per update, with
the positions ``X`` fitted to the corrected distances ``z - o_i - o_j``:

* residuals ``r_ij = z_ij - o_i - o_j - |x_i - x_j|``, one per link, each with the variance of
  one exchange ``R`` (the ranging filters' ToF variance) plus ``model_var_m2``;
* ``J`` (L x 2n) the Jacobian of the distances at ``X``, ``B`` (L x n) the offsets' incidence
  (ones at ``i`` and ``j``); whitened by ``R^(-1/2)``, the projector ``Pi = I - J J^+`` removes
  what a change of shape could explain;
* a Kalman update of ``o`` (a random walk) with the information ``B' Pi B`` and the gradient
  ``B' Pi r``: the offsets' part that the shape absorbs stays at its prior until the geometry
  changes and reveals it.

What the data cannot tell stays in the ellipses (``docs/design.md`` §4.10): the offsets start
from a prior (each robot's own part and a part common to the team, :class:`OffsetConfig`),
never zero, and three robots -- as many links as degrees of freedom of shape -- keep it. Their
Kalman covariance ``P`` counts a link's persistent error again at every update; the error
covariance ``P_e`` (:attr:`RangeOffsets.error_P_m2`) takes an update's information only as far
as the geometry changed since the last, so a static team learns its offsets' error once.

The offsets are applied in proportion to the evidence that the radio has them: with
``chi2 = o' P_e^-1 o`` the offsets' distance from zero, the distances are corrected by ``w o``,
``w = max(0, 1 - c / chi2)`` (a positive-part Stein shrinkage whose threshold ``c`` is the
``evidence`` quantile of the chi-square with ``n`` degrees of freedom). What is left of them,
of mean square ``M = P_e + (1 - w)^2 o o'``, every link of a robot shares: the profile hands
its covariance on the links, ``B M B'`` (:meth:`RangeOffsets.shared_link_errors`), to the positions'
covariance (:func:`rfloc_agent.estimator.covariance.correlated_link_covariance`).

The same residuals measure what the links' own variances miss: an error that persists on a
link (the part of a pair's error that the two robots' offsets do not explain) never shows in
the ranging filter's innovations, but it does in the residuals that neither a change of shape
nor any offsets explain (``r - [J B][J B]^+ r``, over its ``L - rank [J B]`` degrees of
freedom: none below 7 robots). Their mean square beyond the links' mean variance, combined
with a prior (``excess_prior_m2`` worth ``excess_prior_dof`` degrees of freedom) and forgotten
over ``excess_time_s``, is the links' excess variance, added to every link's variance
(``excess_var_m2``).

Each update reuses the links' current estimates, which change only as new exchanges come in: the
offsets are updated once per ``L`` slots (``L = n (n - 1) / 2`` links, one exchange per slot:
about one new exchange per link), and each link's residual weighs as that one exchange does
(variance ``R``), not as the link's whole estimate (variance ``W``, far smaller): a link's error
persists from update to update, and weighing it by ``W`` counted the same exchanges again and
again (on the emulated radio the offsets then wandered and cost accuracy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class OffsetConfig:
    """Tuning of the online range offsets (:class:`RangeOffsets`)."""

    prior_var_m2: float = 0.25
    """Prior variance of each robot's own part of its offset [m^2]."""
    prior_common_var_m2: float = 0.0
    """Prior variance of a part common to every robot's offset [m^2]: radios of one make
    share most of their antenna delay, so that their offsets vary together."""
    walk_m2_s: float = 1e-4
    """Random-walk spectral density of each offset [m^2/s]: how fast it may drift."""
    model_var_m2: float = 0.02
    """Variance added to each link's own in an update [m^2]: what the range model
    ``d + o_i + o_j`` leaves out (motion between the ends' exchanges, a distance-dependent
    error)."""
    evidence: float | None = 0.999
    """Quantile of the chi-square with ``n`` degrees of freedom beyond which the offsets are
    applied whole (module docstring); None: always applied whole."""
    period_s: float | None = None
    """Time between updates [s]; None: ``L`` slots, ``L = n (n - 1) / 2`` the team's links."""
    excess_time_s: float | None = None
    """Time constant of the links' excess variance [s] (module docstring); None: none added."""
    excess_prior_m2: float = 0.0
    """The links' excess variance before any residual shows it [m^2]: what a link errs by that
    its innovations cannot show, as the radio is known to (``docs/design.md`` §4.10). It is
    all there is for a team whose residuals cannot show it (fewer than 7 robots)."""
    excess_prior_dof: float = 0.0
    """How many of the residuals' degrees of freedom :attr:`excess_prior_m2` weighs as, against
    the residuals' own summed over about ``excess_time_s`` (forgotten; the prior is not); 0: no
    prior (the excess is the residuals' alone, 0 until they show it)."""
    error_length_m: float = 0.5
    """How far the links must change [m RMS] for their persistent errors to be new ones
    (:attr:`RangeOffsets.error_P_m2`): a static team learns its offsets' error once."""

    def __post_init__(self) -> None:
        if not self.prior_var_m2 > 0:
            raise ValueError(f"OffsetConfig.prior_var_m2 must be > 0, got {self.prior_var_m2}")
        if self.evidence is not None and not 0.0 < self.evidence < 1.0:
            raise ValueError(
                f"OffsetConfig.evidence must be in (0, 1) or None, got {self.evidence}"
            )
        if not self.error_length_m > 0:
            raise ValueError(f"OffsetConfig.error_length_m must be > 0, got {self.error_length_m}")
        if self.period_s is not None and not self.period_s > 0:
            raise ValueError(f"OffsetConfig.period_s must be > 0 or None, got {self.period_s}")
        for name in (
            "walk_m2_s",
            "model_var_m2",
            "excess_prior_m2",
            "excess_prior_dof",
            "prior_common_var_m2",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"OffsetConfig.{name} must be >= 0, got {getattr(self, name)}")


class RangeOffsets:
    """The per-robot range offsets of a team as one robot estimates them.

    Parameters
    ----------
    n : int
        Team size.
    config : OffsetConfig
    slot_s : float
        TDMA slot [s].

    Attributes
    ----------
    o_m : ndarray of shape (n,)
        Offsets [m], team order.
    P_m2 : ndarray of shape (n, n)
        Their covariance [m^2].
    updates : int
        Updates made.
    weight : float
        ``w``: the share of the offsets applied in the latest :meth:`correct`.
    excess_var_m2 : float
        The links' excess variance [m^2] (module docstring).
    threshold : float
        ``c``, the chi-square threshold of the evidence (0: always applied).
    error_P_m2 : ndarray of shape (n, n)
        ``P_e``: what :attr:`o_m` errs by [m^2], counting a link's persistent error once
        (module docstring).
    error_cov_m2 : ndarray of shape (n, n)
        ``M = P_e + (1 - w)^2 o o'``: the mean-square error of the offsets that the latest
        :meth:`correct` left in the distances [m^2].
    """

    def __init__(self, n: int, config: OffsetConfig, slot_s: float) -> None:
        self.n = n
        self.config = config
        self.period_s = (
            n * (n - 1) / 2 * slot_s if config.period_s is None else float(config.period_s)
        )
        """Time between updates [s]."""
        self.o_m = np.zeros(n)
        self.P_m2 = np.eye(n) * config.prior_var_m2 + config.prior_common_var_m2
        self.updates = 0
        self.weight = 0.0
        prior = config.excess_prior_m2 if config.excess_prior_dof > 0 else 0.0
        self.excess_var_m2 = prior if config.excess_time_s is not None else 0.0
        self._excess_sum = 0.0
        """Residual degrees of freedom times their excess, summed with forgetting [m^2]."""
        self._excess_dof = 0.0
        """Residual degrees of freedom, summed with the same forgetting."""
        self.error_P_m2 = self.P_m2.copy()
        """The offsets' covariance [m^2] as far as the links' persistent errors let them be
        known (:meth:`update`): what :attr:`o_m` errs by, where :attr:`P_m2` is the Kalman
        filter's own, which counts a persistent error again at every update."""
        self.error_cov_m2 = self.P_m2.copy()
        """``M``: the mean-square error (n, n) [m^2] of the offsets left in the distances by the
        latest :meth:`correct`, ``P_e + (1 - w)^2 o o'``."""
        self._z_last: NDArray[np.float64] | None = None
        """The links' uncorrected distances at the last update [m]: how far the geometry has
        changed since (:meth:`update`)."""
        self._added = np.zeros((n, n))
        """What :meth:`correct` last added to each link's variance [m^2]."""
        self.threshold = 0.0 if config.evidence is None else chi2_quantile(n, config.evidence)
        self._t_last: float | None = None
        self._iu = np.triu_indices(n, 1)
        links = self._iu[0].size
        self._B = np.zeros((links, n))
        self._B[np.arange(links), self._iu[0]] = 1.0
        self._B[np.arange(links), self._iu[1]] = 1.0

    def correct(self, G: NDArray[np.float64], W: NDArray[np.float64]) -> None:
        """Remove the offsets from the team's link matrices, in place, as far as the evidence
        goes: ``G_ij -= w (o_i + o_j)`` for every link (unknown links stay unknown; ``w = 0``
        leaves ``G`` untouched), and add the links' excess variance to ``W``.

        What is left of the offsets in the distances is not dropped: its mean-square error
        :attr:`error_cov_m2` (the offsets' covariance, plus the share not applied) is shared
        by every link of a robot, and :meth:`shared_link_errors` hands it to the positions'
        covariance (``docs/design.md`` §4.10)."""
        self.weight = self._evidence_weight()
        off = ~np.eye(self.n, dtype=bool)
        if self.excess_var_m2 > 0.0:
            W[off] += self.excess_var_m2
        self._added[off] = self.excess_var_m2
        rest = (1.0 - self.weight) * self.o_m
        self.error_cov_m2 = self.error_P_m2 + np.outer(rest, rest)
        if self.weight == 0.0:
            return
        o = self.o_m * self.weight
        pair = o[:, None] + o[None, :]
        G[off] -= pair[off]
        np.maximum(G, 0.0, out=G)

    def shared_link_errors(
        self, members: NDArray[np.intp] | None = None
    ) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], NDArray[np.float64]]:
        """The links' errors that the offsets left in the distances, shared by every link of a
        robot (:attr:`error_cov_m2` ``M``).

        Parameters
        ----------
        members : ndarray of int, optional
            The team indices of a sub-team, ascending; None: the whole team.

        Returns
        -------
        links : tuple of two int arrays of shape (L,)
            The (sub-)team's links ``(i, j)``, ``i < j``, in its own indices.
        cov : ndarray of shape (L, L)
            ``B M B'`` [m^2]: ``cov(z_ij, z_kl) = M_ik + M_il + M_jk + M_jl``.
        """
        if members is None:
            return self._iu, self._B @ self.error_cov_m2 @ self._B.T
        m = members.size
        links = np.triu_indices(m, 1)
        B = np.zeros((links[0].size, self.n))
        rows = np.arange(links[0].size)
        B[rows, members[links[0]]] = 1.0
        B[rows, members[links[1]]] = 1.0
        return links, B @ self.error_cov_m2 @ B.T

    def _evidence_weight(self) -> float:
        if self.threshold == 0.0:
            return 1.0
        if not self.o_m.any():
            return 0.0
        chi2 = float(self.o_m @ np.linalg.solve(self.error_P_m2, self.o_m))
        return max(0.0, 1.0 - self.threshold / chi2) if chi2 > 0 else 0.0

    def due(self, t_s: float) -> bool:
        """Whether an update is due at time ``t_s`` [s] (one per ``period_s``)."""
        return self._t_last is None or t_s - self._t_last >= self.period_s - 1e-9

    def update(
        self,
        G: NDArray[np.float64],
        W: NDArray[np.float64],
        X: NDArray[np.float64],
        t_s: float,
        exchange_var_m2: float,
        cov_m2: NDArray[np.float64] | None = None,
    ) -> None:
        """Learn from the residuals of the fitted positions ``X`` (n, 2) [m] against the
        distances ``G`` (n, n) [m] as :meth:`correct` left them (``W`` says which links are
        known; the share of the offsets not applied is taken out here), at time ``t_s`` [s],
        each residual with the variance of one exchange ``exchange_var_m2`` [m^2] plus
        ``model_var_m2``.

        ``cov_m2`` (2n, 2n) [m^2], the stacked positions' covariance, corrects each residual
        for the length that errors across a link add to the fitted distance, to second order
        ``E|x_i - x_j| - d_ij = var_perp / (2 d_ij)`` (``var_perp``: the variance of the
        relative position across the link): noisy short links otherwise read as negative
        offsets."""
        c = self.config
        dt = 0.0 if self._t_last is None else t_s - self._t_last
        self._t_last = t_s
        walk = np.eye(self.n) * (c.walk_m2_s * dt)
        P = self.P_m2 + walk
        i, j = self._iu
        u = X[i] - X[j]
        d = np.hypot(u[:, 0], u[:, 1])
        ok = np.isfinite(W[i, j]) & (d > 1e-6)
        # how far the geometry changed since the last update: on the distances as measured,
        # before this filter's own correction (a change of the offsets is no new geometry)
        z = np.where(np.isfinite(W[i, j]), G[i, j] + self.weight * (self.o_m[i] + self.o_m[j]), 0.0)
        novelty = 1.0
        if self._z_last is not None:
            change = float(np.sqrt(np.mean((z - self._z_last) ** 2)))
            novelty = min(1.0, change / c.error_length_m)
        self._z_last = z
        perp = np.zeros(d.size)
        if cov_m2 is not None:
            # var_perp = v' (C_ii + C_jj - C_ij - C_ji) v, v the link's direction turned by 90°
            C = cov_m2.reshape(self.n, 2, self.n, 2)
            rel = C[i, :, i, :] + C[j, :, j, :] - C[i, :, j, :] - C[j, :, i, :]
            v = np.stack([-u[:, 1], u[:, 0]], axis=1) / np.maximum(d, 1e-6)[:, None]
            perp = np.maximum(np.einsum("ki,kij,kj->k", v, rel, v), 0.0)
            ok &= perp < (d / 3.0) ** 2  # where the second-order correction holds
        Ph = self.error_P_m2 + walk
        if np.count_nonzero(ok) <= 2 * self.n - 3:
            self.P_m2, self.error_P_m2 = P, Ph
            return
        u = u[ok] / d[ok, None]
        rows = np.flatnonzero(ok)
        a, b = i[ok], j[ok]
        # the whitened Jacobian of the distances with respect to the positions, (L, 2n)
        s = np.full(rows.size, 1.0 / np.sqrt(exchange_var_m2 + c.model_var_m2))
        J = np.zeros((rows.size, 2 * self.n))
        k = np.arange(rows.size)
        for axis in range(2):
            J[k, 2 * a + axis] = u[:, axis] * s
            J[k, 2 * b + axis] = -u[:, axis] * s
        rest = (1.0 - self.weight) * (self.o_m[a] + self.o_m[b])
        r = (G[a, b] - rest - d[ok] + perp[ok] / (2.0 * d[ok])) * s
        Bw = self._B[rows] * s[:, None]
        # remove what a change of shape explains: Pi = I - J J^+ (J has the 3-dim null space
        # of the rigid motions; lstsq handles it)
        Bp = Bw - J @ np.linalg.lstsq(J, Bw, rcond=None)[0]
        rp = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]
        info = Bw.T @ Bp
        grad = Bw.T @ rp
        R = exchange_var_m2 + c.model_var_m2
        rho = R / (R + self.excess_var_m2)
        Ph_post = np.linalg.inv(np.linalg.inv(Ph) + info * (novelty * rho))
        if c.excess_time_s is not None:
            # what neither a change of shape nor any offsets explain: the links' own errors,
            # whatever the offsets learnt so far (docs/design.md §4.10)
            both = np.hstack([J, Bw])
            fit, _, rank, _ = np.linalg.lstsq(both, r, rcond=None)
            dof = rows.size - int(rank)
            if dof > 0:
                rr = r - both @ fit
                mean_square = float(rr @ rr) / (s[0] ** 2 * dof)
                own = float(np.mean(W[a, b] - self._added[a, b]))
                keep = math.exp(-dt / c.excess_time_s)
                self._excess_sum = keep * self._excess_sum + dof * max(mean_square - own, 0.0)
                self._excess_dof = keep * self._excess_dof + dof
                nu = c.excess_prior_dof
                self.excess_var_m2 = (nu * c.excess_prior_m2 + self._excess_sum) / (
                    nu + self._excess_dof
                )
        Pn = np.linalg.inv(np.linalg.inv(P) + info)
        self.o_m = self.o_m + Pn @ grad
        self.P_m2 = 0.5 * (Pn + Pn.T)
        # what the estimate errs by: the links' errors persist while the geometry stays, so
        # an update teaches as much as the geometry changed since the last, each residual
        # with the links' excess variance too (docs/design.md §4.10)
        self.error_P_m2 = 0.5 * (Ph_post + Ph_post.T)
        self.updates += 1


def chi2_quantile(dof: int, p: float) -> float:
    """The ``p`` quantile of the chi-square with ``dof`` degrees of freedom, by the
    Wilson-Hilferty approximation (within 2 % for ``dof >= 3`` and ``p`` up to 0.999)."""
    z = _normal_quantile(p)
    h = 2.0 / (9.0 * dof)
    return dof * (1.0 - h + z * np.sqrt(h)) ** 3


def _normal_quantile(p: float) -> float:
    """The standard normal's ``p`` quantile (Acklam's rational approximation, relative error
    below 1.2e-9)."""
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)  # fmt: skip
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)  # fmt: skip
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)  # fmt: skip
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)  # fmt: skip
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    low = 0.02425
    if p < low or p > 1.0 - low:
        q = np.sqrt(-2.0 * np.log(min(p, 1.0 - p)))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0
        )
        return float(x if p < low else -x)
    q = p - 0.5
    r = q * q
    return float(
        (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5])
        * q
        / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)
    )
