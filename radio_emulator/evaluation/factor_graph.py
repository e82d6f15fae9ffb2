"""The factor-graph peer: a fixed-lag smoother of the team's trajectory from two-way ranging.

This is the estimator a robotics engineer would write with a factor-graph library (GTSAM's
``BatchFixedLagSmoother`` and a Huber noise model) to localise a team of ``n`` robots in 2-D from
UWB two-way-ranging exchanges alone. It is the benchmark's reference, so it implements exactly
the model below, with numpy/scipy in place of GTSAM.

Model
-----
Variables, in the smoother's window of the last ``lag_s`` seconds:

* ``x_r(k)`` [m], the 2-D position of robot ``r`` at keyframe ``k``, at times ``k * step_s`` on a
  regular grid; an exchange stamped ``t`` attaches to its nearest keyframe
  ``k(t) = floor(t / step_s + 1/2)``;
* ``o_r`` [m], one constant range offset per robot.

Factors (``sigma = range_sd_m``, ``dt = step_s``):

* range, one per exchange of pair ``(i, j)`` stamped ``t`` with measured range ``z``::

      e = (|x_i(k) - x_j(k)| + o_i + o_j - z) / sigma,        cost rho(e)

  with the Huber kernel ``rho(e) = e^2 / 2`` for ``|e| <= huber_k`` and
  ``huber_k |e| - huber_k^2 / 2`` beyond, minimised by iteratively re-weighted least squares
  (IRLS weight ``min(1, huber_k / |e|)``);
* motion, a random walk between successive keyframes of each robot::

      x_r(k + 1) - x_r(k) ~ N(0, q_m2_s * dt * I2);

* offset prior ``o_r ~ N(0, offset_sd_m^2)``, present from the start;
* gauge: ranges and the isotropic motion prior are invariant to one rigid motion of the whole
  window, so the normal equations are singular in three directions. A prior
  ``w |G0' (x(k0) - x0_ref)|^2 / 2`` (``w = 1 / sigma^2``) on the oldest keyframe ``k0`` fixes
  them: ``G0`` holds the orthonormal translation and rotation directions of the reference
  configuration ``x0_ref``, the linearisation point of the marginal prior below (at first the
  MDS initialisation), so the prior holds the oldest keyframe's centroid and orientation where
  they were. The cost is gauge invariant, so this picks the frame and biases nothing.

Fixed-lag smoother
------------------
For each output time ``t`` (in order): the exchanges stamped in ``(t_prev, t]`` are added, the
keyframes up to ``k(t)`` are created (a new keyframe starts at the previous keyframe's
positions), the window is solved, ``(t, X, C)`` is output with ``X`` the positions at keyframe
``k(t)``, and then the keyframes older than ``k(t) - round(lag_s / step_s)`` are marginalised.
The estimate at ``t`` therefore uses only exchanges stamped ``<= t``.

*Marginalisation* (not a sliding batch): the oldest keyframe is eliminated by the Schur
complement of its information. The factors touching it (its range factors with their IRLS
weights, its motion factor to the next keyframe and the current prior) are linearised at the
current estimate, giving the information ``H`` and gradient ``g`` over ``(x(k0), x(k0 + 1), o)``;
``H' = H_kk - H_kd H_dd^-1 H_dk`` and ``g' = g_k - H_kd H_dd^-1 g_d`` (``d = x(k0)``,
``k = (x(k0 + 1), o)``) become a linear Gaussian prior
``g'.dy + dy' H' dy / 2`` on ``y = (x(k0 + 1), o)``, ``dy = y - y_lin``, with the linearisation
point ``y_lin`` fixed at marginalisation time (first-estimate Jacobians, as in GTSAM's linear
container factor). The prior is thus always a dense Gaussian on the oldest keyframe of the
window and the offsets; ``H_dd`` is invertible because of the motion factor. The gauge prior
takes no part in marginalisation.

*Solver*: Gauss-Newton on the IRLS normal equations, with Levenberg-Marquardt damping
(``H + lambda diag(H)``) only when a step does not lower the robust cost. The variables are
ordered keyframe by keyframe, so the position block is banded (half-bandwidth ``2n``) and the
offsets form an arrow: the position block is factorised by a banded Cholesky (LAPACK, one BLAS
thread) and the offsets are solved by their Schur complement. *Stopping rule*: stop after the
first accepted step ``d`` whose Newton decrement ``-d'g`` (``= d' H d``, twice the predicted
decrease of the cost: the step's squared length in units of the estimate's own uncertainty) is
below ``1e-4`` (``_DECREMENT_TOL``) or whose largest component is below 0.1 mm
(``_STEP_TOL_M``), or after ``max_iterations`` steps (accepted or rejected). A cost-based rule
rather than one on the step alone, because per-keyframe rigid motions are held only by the
motion prior: along them the information is small, Gauss-Newton converges linearly, and steps
there change neither the cost nor the relative positions. Each solve is warm-started from the
previous one and takes a median of 3 iterations on a 7-robot run; the solver runs only when
exchanges or keyframes were added since the last output, otherwise the previous output is
repeated.

*Initialisation*: once every pair of the team has an exchange in the window (or, after a full
lag without that, once the exchanges connect the team, missing pairs filled with shortest-path
distances), the positions of every keyframe in the window start at the classical MDS
configuration of the latest range of each pair, the offsets at 0. Output times before that get
no output. (A gross outlier among those latest ranges spoils the start: the Huber kernel acts
from the first solve on, not on the initialisation.)

Covariance
----------
``C`` is the covariance of the latest keyframe's positions, all other variables (earlier
keyframes, offsets) marginalised, in the gauge "relative positions": with ``H~`` the
information with the gauge prior, ``Sigma`` the latest keyframe's block of ``H~^-1`` and
``P = I - G G'`` the projector off the orthonormal rigid-motion directions ``G`` (translations
in x and y, rotation about the centroid) of the latest keyframe's estimated configuration,
``C = P Sigma P``: rank ``2n - 3``, ``C G = 0``. Were the gauge-free information exactly
singular along the rigid motion, ``H~^-1`` would be a generalised inverse of it and ``C`` the
Moore-Penrose inverse of the latest keyframe's marginal information, whatever the gauge prior;
the motion and marginal priors (linear factors whose residuals are not zero) give it a little
curvature along a rotation, and the two then differ at the per-mille level. ``C`` uses the
IRLS weights of the last linearisation.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded, solve
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

try:  # one BLAS thread: the factorisations are small, and threads contend on a busy machine
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - threadpoolctl is optional
    threadpool_limits = None

__all__ = ["PeerConfig", "smooth"]

_STEP_TOL_M = 1e-4
"""Stopping rule: a solve ends after an accepted step whose largest component [m] is below
this."""

_DECREMENT_TOL = 1e-4
"""Stopping rule: a solve ends after an accepted step ``d`` with ``-d'g`` (``= d' H d`` for a
Gauss-Newton step: its squared length in the estimate's own uncertainty) below this."""

_DIST_FLOOR_M = 1e-9
"""Below this separation [m] a range factor's direction is taken as +x."""

_LM_LAMBDA_START = 1e-4
"""Levenberg-Marquardt damping after the first rejected step (relative to diag(H))."""

_LM_LAMBDA_MAX = 1e8
"""Largest Levenberg-Marquardt damping."""


@dataclass(frozen=True)
class PeerConfig:
    """Settings of the factor-graph peer.

    Attributes
    ----------
    lag_s : float
        Length of the smoother's window [s].
    step_s : float
        Keyframe spacing [s].
    q_m2_s : float
        Random-walk intensity of the motion prior [m^2/s]: the step between keyframes ``dt``
        apart has covariance ``q_m2_s * dt * I2``. The peer's one tuned setting.
    range_sd_m : float
        Standard deviation of a range measurement [m].
    huber_k : float
        Huber threshold [standard deviations].
    offset_sd_m : float
        Standard deviation of the zero-mean prior on each robot's range offset [m].
    max_iterations : int
        Most Gauss-Newton / Levenberg-Marquardt steps per solve.
    """

    lag_s: float = 10.0
    step_s: float = 0.25
    q_m2_s: float = 0.1
    range_sd_m: float = 0.1
    huber_k: float = 1.345
    offset_sd_m: float = 1.0
    max_iterations: int = 30

    def __post_init__(self) -> None:
        for name in ("lag_s", "step_s", "q_m2_s", "range_sd_m", "huber_k", "offset_sd_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"PeerConfig.{name} must be finite and > 0, got {value!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ValueError(
                f"PeerConfig.max_iterations must be an integer >= 1, got {self.max_iterations!r}"
            )


def _huber_weights(e: NDArray[np.float64], k: float) -> NDArray[np.float64]:
    """IRLS weights ``min(1, k / |e|)`` of whitened residuals ``e`` (shape (m,))."""
    a = np.abs(e)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def _huber_cost(e: NDArray[np.float64], k: float) -> float:
    """Sum of the Huber kernel over whitened residuals ``e`` (shape (m,))."""
    a = np.abs(e)
    return float(np.sum(np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)))


def _gauge_directions(X: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orthonormal rigid-motion directions of a configuration.

    Parameters
    ----------
    X : ndarray of shape (n, 2)
        Positions [m].

    Returns
    -------
    ndarray of shape (2n, 3)
        Translation in x, translation in y and rotation about the centroid, as columns over the
        coordinates ``(x0, y0, x1, y1, ...)``, orthonormalised.
    """
    n = X.shape[0]
    c = X - X.mean(axis=0)
    G = np.zeros((2 * n, 3))
    G[0::2, 0] = 1.0
    G[1::2, 1] = 1.0
    G[0::2, 2] = -c[:, 1]
    G[1::2, 2] = c[:, 0]
    q, _ = np.linalg.qr(G)
    return q


def _classical_mds(D: NDArray[np.float64]) -> NDArray[np.float64]:
    """Classical (Torgerson) MDS in 2-D.

    Parameters
    ----------
    D : ndarray of shape (n, n)
        Symmetric distances [m].

    Returns
    -------
    ndarray of shape (n, 2)
        Positions [m], centred, in the frame of the two leading eigenvectors.
    """
    n = D.shape[0]
    J = np.eye(n) - 1.0 / n
    B = -0.5 * J @ (D * D) @ J
    vals, vecs = np.linalg.eigh(0.5 * (B + B.T))
    top = np.argsort(vals)[::-1][:2]
    return vecs[:, top] * np.sqrt(np.maximum(vals[top], 0.0))


class _FixedLagSmoother:
    """State of the fixed-lag smoother (see the module docstring).

    Parameters
    ----------
    n : int
        Team size.
    config : PeerConfig
        Settings.
    """

    def __init__(self, n: int, config: PeerConfig) -> None:
        self.n = n
        self.config = config
        self.lag_keyframes = max(1, round(config.lag_s / config.step_s))
        self.motion_info = 1.0 / (config.q_m2_s * config.step_s)
        self.gauge_weight = 1.0 / config.range_sd_m**2
        self.initialised = False
        self.k_first = 0
        self.positions = np.zeros((0, n, 2))
        self.offsets = np.zeros(n)
        # range factors in the window: keyframe, robot indices, measured range [m], time [s]
        self.fk = np.zeros(0, dtype=np.int64)
        self.fa = np.zeros(0, dtype=np.int64)
        self.fb = np.zeros(0, dtype=np.int64)
        self.fz = np.zeros(0)
        self.ft = np.zeros(0)
        # linear prior on (positions of the oldest keyframe, offsets)
        self.prior_info = np.zeros((3 * n, 3 * n))
        self.prior_grad = np.zeros(3 * n)
        self.prior_lin = np.zeros(3 * n)
        self.gauge_dirs = np.zeros((2 * n, 3))
        u = 2 * n
        self._tri_r, self._tri_c = np.triu_indices(u)
        self._pq = np.triu_indices(4)

    # ---- bookkeeping ---------------------------------------------------------------------

    def add_exchanges(
        self,
        k: NDArray[np.int64],
        a: NDArray[np.int64],
        b: NDArray[np.int64],
        z: NDArray[np.float64],
        t: NDArray[np.float64],
    ) -> bool:
        """Append range factors (keyframe ``k``, robots ``a``, ``b``, range ``z`` [m], time
        ``t`` [s]); return whether there were any."""
        if k.size == 0:
            return False
        self.fk = np.concatenate([self.fk, k])
        self.fa = np.concatenate([self.fa, a])
        self.fb = np.concatenate([self.fb, b])
        self.fz = np.concatenate([self.fz, z])
        self.ft = np.concatenate([self.ft, t])
        return True

    def _keep_factors(self, keep: NDArray[np.bool_]) -> None:
        self.fk, self.fa, self.fb = self.fk[keep], self.fa[keep], self.fb[keep]
        self.fz, self.ft = self.fz[keep], self.ft[keep]

    def forget_before(self, k_min: int) -> None:
        """Before initialisation: drop the exchanges attached to keyframes ``< k_min``."""
        if self.fk.size and self.fk[0] < k_min:
            self._keep_factors(self.fk >= k_min)

    def try_initialise(self, k_now: int, t_now: float) -> bool:
        """Initialise the window ending at keyframe ``k_now`` by classical MDS if the
        exchanges in it allow; return whether the smoother is initialised."""
        n = self.n
        if self.fk.size == 0:
            return False
        lo, hi = np.minimum(self.fa, self.fb), np.maximum(self.fa, self.fb)
        code = lo * n + hi
        # latest exchange of each pair: first occurrence in the reversed order
        uniq, first_rev = np.unique(code[::-1], return_index=True)
        last = code.size - 1 - first_rev
        D = np.full((n, n), np.inf)
        np.fill_diagonal(D, 0.0)
        r, c = uniq // n, uniq % n
        z = np.maximum(self.fz[last], 0.0)
        D[r, c] = z
        D[c, r] = z
        if uniq.size < n * (n - 1) // 2:
            window_full = t_now - self.ft[0] >= self.config.lag_s
            graph = coo_matrix((z + 1e-12, (r, c)), shape=(n, n)).tocsr()
            n_comp, _ = connected_components(graph, directed=False)
            if not (window_full and n_comp == 1):
                return False
            D = shortest_path(graph, directed=False)
        X0 = _classical_mds(D)
        self.k_first = int(self.fk.min())
        W = k_now - self.k_first + 1
        self.positions = np.repeat(X0[None], W, axis=0)
        self.offsets = np.zeros(n)
        info = np.zeros((3 * n, 3 * n))
        info[2 * n :, 2 * n :] = np.eye(n) / self.config.offset_sd_m**2
        self._set_prior(info, np.zeros(3 * n), X0, np.zeros(n))
        self.initialised = True
        return True

    def _set_prior(
        self,
        info: NDArray[np.float64],
        grad: NDArray[np.float64],
        X0: NDArray[np.float64],
        o: NDArray[np.float64],
    ) -> None:
        """Set the linear prior on (oldest keyframe's positions, offsets): information ``info``
        (3n, 3n), gradient ``grad`` (3n,) at the linearisation point ``X0`` (n, 2) [m], ``o``
        (n,) [m]; the gauge prior anchors the oldest keyframe's centroid and rotation at
        ``X0``."""
        self.prior_info = 0.5 * (info + info.T)
        self.prior_grad = grad
        self.prior_lin = np.concatenate([X0.reshape(-1), o])
        self.gauge_dirs = _gauge_directions(X0)

    def extend_to(self, k_now: int) -> bool:
        """Create the keyframes up to ``k_now``, each at the previous keyframe's positions;
        return whether any was created."""
        k_last = self.k_first + self.positions.shape[0] - 1
        if k_now <= k_last:
            return False
        new = np.repeat(self.positions[-1:], k_now - k_last, axis=0)
        self.positions = np.concatenate([self.positions, new], axis=0)
        return True

    # ---- cost and linearisation ------------------------------------------------------------

    def _range_residuals(
        self, P: NDArray[np.float64], o: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Whitened range residuals ``e`` and unit vectors ``(ux, uy)`` from ``b`` to ``a``."""
        s = self.fk - self.k_first
        pa, pb = P[s, self.fa], P[s, self.fb]
        d = pa - pb
        dist = np.hypot(d[:, 0], d[:, 1])
        small = dist < _DIST_FLOOR_M
        safe = np.where(small, 1.0, dist)
        ux = np.where(small, 1.0, d[:, 0] / safe)
        uy = np.where(small, 0.0, d[:, 1] / safe)
        e = (dist + o[self.fa] + o[self.fb] - self.fz) / self.config.range_sd_m
        return e, ux, uy

    def cost(self, P: NDArray[np.float64], o: NDArray[np.float64]) -> float:
        """Robust cost of the window at positions ``P`` (W, n, 2) [m] and offsets ``o`` (n,)
        [m] (dimensionless, up to a constant)."""
        n = self.n
        e, _, _ = self._range_residuals(P, o)
        total = _huber_cost(e, self.config.huber_k)
        diff = P[1:] - P[:-1]
        total += 0.5 * self.motion_info * float(np.sum(diff * diff))
        dy = np.concatenate([P[0].reshape(-1), o]) - self.prior_lin
        total += float(self.prior_grad @ dy + 0.5 * dy @ self.prior_info @ dy)
        rg = self.gauge_dirs.T @ dy[: 2 * n]
        total += 0.5 * self.gauge_weight * float(rg @ rg)
        return total

    def linearise(self, P: NDArray[np.float64], o: NDArray[np.float64]) -> dict:
        """IRLS normal equations of the window, gauge prior included.

        Returns
        -------
        dict
            ``band`` (2n + 1, 2nW): upper banded form of the position block ``H_xx`` (diagonal
            in the last row); ``Hxo`` (2nW, n); ``Hoo`` (n, n); ``gx`` (2nW,); ``go`` (n,):
            the gradient. Positions are ordered keyframe by keyframe, robot by robot, x then y.
        """
        n, cfg = self.n, self.config
        W = P.shape[0]
        u = 2 * n
        Nx = 2 * n * W
        sd = cfg.range_sd_m
        x = P.reshape(-1)
        band = np.zeros((u + 1) * Nx)
        Hxo = np.zeros(Nx * n)
        Hoo = np.zeros(n * n)
        gx = np.zeros(Nx)
        go = np.zeros(n)

        # range factors
        if self.fk.size:
            e, ux, uy = self._range_residuals(P, o)
            w = _huber_weights(e, cfg.huber_k)
            s = self.fk - self.k_first
            ia = 2 * (n * s + self.fa)
            ib = 2 * (n * s + self.fb)
            pc = np.stack([ia, ia + 1, ib, ib + 1], axis=1)
            Jp = np.stack([ux, uy, -ux, -uy], axis=1) / sd
            p, q = self._pq
            r_, c_ = pc[:, p], pc[:, q]
            lo, hi = np.minimum(r_, c_), np.maximum(r_, c_)
            vals = w[:, None] * Jp[:, p] * Jp[:, q]
            band += np.bincount(
                ((u + lo - hi) * Nx + hi).ravel(), vals.ravel(), minlength=band.size
            )
            wj = (w[:, None] * Jp / sd).ravel()
            pcr = pc.ravel()
            Hxo += np.bincount(pcr * n + np.repeat(self.fa, 4), wj, minlength=Hxo.size)
            Hxo += np.bincount(pcr * n + np.repeat(self.fb, 4), wj, minlength=Hxo.size)
            wo = w / sd**2
            fa, fb = self.fa, self.fb
            Hoo += np.bincount(
                np.concatenate([fa * n + fa, fb * n + fb, fa * n + fb, fb * n + fa]),
                np.tile(wo, 4),
                minlength=n * n,
            )
            we = w * e
            gx += np.bincount(pcr, (we[:, None] * Jp).ravel(), minlength=Nx)
            go += np.bincount(fa, we / sd, minlength=n) + np.bincount(fb, we / sd, minlength=n)

        band2 = band.reshape(u + 1, Nx)
        # motion factors
        a = self.motion_info
        if W > 1:
            band2[u, : Nx - u] += a
            band2[u, u:] += a
            band2[0, u:] -= a
            diff = x[u:] - x[: Nx - u]
            gx[: Nx - u] -= a * diff
            gx[u:] += a * diff

        # marginal prior on (x(k0), o) and the gauge prior on x(k0)
        dy = np.concatenate([x[:u], o]) - self.prior_lin
        gp = self.prior_grad + self.prior_info @ dy
        G0 = self.gauge_dirs
        gp[:u] += self.gauge_weight * (G0 @ (G0.T @ dy[:u]))
        Hp_xx = self.prior_info[:u, :u] + self.gauge_weight * (G0 @ G0.T)
        tr, tc = self._tri_r, self._tri_c
        band2[u + tr - tc, tc] += Hp_xx[tr, tc]
        Hxo2 = Hxo.reshape(Nx, n)
        Hxo2[:u] += self.prior_info[:u, u:]
        Hoo2 = Hoo.reshape(n, n) + self.prior_info[u:, u:]
        gx[:u] += gp[:u]
        go += gp[u:]
        return {"band": band2, "Hxo": Hxo2, "Hoo": Hoo2, "gx": gx, "go": go}

    @staticmethod
    def factorise(system: dict, lam: float) -> dict:
        """Factorise ``H + lam diag(H)``: banded Cholesky of the position block, the offsets'
        Schur complement ``S`` and ``Y = H_xx^-1 [g_x, H_xo]``. Raises LinAlgError if it is
        not positive definite."""
        band, Hxo, Hoo = system["band"], system["Hxo"], system["Hoo"]
        if lam > 0.0:
            band = band.copy()
            band[-1] *= 1.0 + lam
            Hoo = Hoo + lam * np.diag(np.diag(Hoo))
        chol = cholesky_banded(band, lower=False, check_finite=False)
        Y = cho_solve_banded(
            (chol, False), np.column_stack([system["gx"], Hxo]), check_finite=False
        )
        S = Hoo - Hxo.T @ Y[:, 1:]
        S = 0.5 * (S + S.T)
        return {"chol": chol, "Y": Y, "S": S}

    @staticmethod
    def step(system: dict, fac: dict) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Gauss-Newton step ``(dx, do)`` solving ``H [dx; do] = -g``."""
        Y, S, Hxo = fac["Y"], fac["S"], system["Hxo"]
        d_o = solve(S, Hxo.T @ Y[:, 0] - system["go"], assume_a="pos", check_finite=False)
        d_x = -(Y[:, 0] + Y[:, 1:] @ d_o)
        return d_x, d_o

    # ---- solve, covariance, marginalisation --------------------------------------------------

    def solve(self) -> dict:
        """Minimise the window's cost from the current estimate (see the stopping rule in the
        module docstring); return a factorisation of the undamped information at the result,
        for :meth:`covariance`."""
        P, o = self.positions, self.offsets
        cost = self.cost(P, o)
        lam = 0.0
        system = self.linearise(P, o)
        fac_at_solution: dict | None = None
        for _ in range(self.config.max_iterations):
            try:
                fac = self.factorise(system, lam)
                d_x, d_o = self.step(system, fac)
            except LinAlgError:
                lam = min(max(10.0 * lam, _LM_LAMBDA_START), _LM_LAMBDA_MAX)
                continue
            P_new = P + d_x.reshape(P.shape)
            o_new = o + d_o
            cost_new = self.cost(P_new, o_new)
            if cost_new <= cost + 1e-12 * abs(cost):
                P, o, cost = P_new, o_new, cost_new
                decrement = -float(d_x @ system["gx"] + d_o @ system["go"])
                largest = max(np.abs(d_x).max(initial=0.0), np.abs(d_o).max())
                if decrement < _DECREMENT_TOL or largest < _STEP_TOL_M:
                    if lam == 0.0:
                        fac_at_solution = {"system": system, **fac}
                    break
                lam = 0.0 if lam <= 1e-6 else 0.1 * lam
                system = self.linearise(P, o)
            else:
                lam = min(max(10.0 * lam, _LM_LAMBDA_START), _LM_LAMBDA_MAX)
        self.positions, self.offsets = P, o
        if fac_at_solution is None:
            system = self.linearise(P, o)
            lam = 0.0
            while fac_at_solution is None:
                try:
                    fac_at_solution = {"system": system, **self.factorise(system, lam)}
                except LinAlgError:
                    if lam >= _LM_LAMBDA_MAX:
                        raise
                    lam = max(10.0 * lam, 1e-9)
        return fac_at_solution

    def covariance(self, fac: dict) -> NDArray[np.float64]:
        """Covariance (2n, 2n) [m^2] of the latest keyframe's positions, other variables
        marginalised, rigid-motion directions projected out."""
        n = self.n
        u = 2 * n
        chol, Y, S = fac["chol"], fac["Y"], fac["S"]
        Nx = chol.shape[1]
        E = np.zeros((Nx, u))
        E[Nx - u :, :] = np.eye(u)
        Z = cho_solve_banded((chol, False), E, check_finite=False)[Nx - u :]
        YL = Y[Nx - u :, 1:]
        Sigma = Z + YL @ solve(S, YL.T, assume_a="pos", check_finite=False)
        G = _gauge_directions(self.positions[-1])
        Pi = np.eye(u) - G @ G.T
        C = Pi @ Sigma @ Pi
        return 0.5 * (C + C.T)

    def marginalise_before(self, k_min: int) -> None:
        """Eliminate the keyframes older than ``k_min`` into the prior (Schur complement)."""
        n, cfg = self.n, self.config
        u = 2 * n
        sd = cfg.range_sd_m
        a = self.motion_info
        while self.k_first < k_min and self.positions.shape[0] > 1:
            P, o = self.positions, self.offsets
            # local variables: z = (x(k0) [2n], x(k0 + 1) [2n], o [n])
            N = 5 * n
            H = np.zeros((N, N))
            g = np.zeros(N)
            # prior on (x(k0), o)
            idx = np.concatenate([np.arange(u), 4 * n + np.arange(n)])
            dy = np.concatenate([P[0].reshape(-1), o]) - self.prior_lin
            H[np.ix_(idx, idx)] += self.prior_info
            g[idx] += self.prior_grad + self.prior_info @ dy
            # motion factor between x(k0) and x(k0 + 1)
            diff = (P[1] - P[0]).reshape(-1)
            ar = np.arange(u)
            H[ar, ar] += a
            H[u + ar, u + ar] += a
            H[ar, u + ar] -= a
            H[u + ar, ar] -= a
            g[:u] -= a * diff
            g[u : 2 * u] += a * diff
            # range factors of keyframe k0
            mine = self.fk == self.k_first
            if np.any(mine):
                e, ux, uy = self._range_residuals(P, o)
                e, ux, uy = e[mine], ux[mine], uy[mine]
                w = _huber_weights(e, cfg.huber_k)
                fa, fb = self.fa[mine], self.fb[mine]
                cols = np.stack([2 * fa, 2 * fa + 1, 2 * fb, 2 * fb + 1, 4 * n + fa, 4 * n + fb], 1)
                ones = np.ones_like(ux)
                J = np.stack([ux, uy, -ux, -uy, ones, ones], axis=1) / sd
                vals = w[:, None, None] * J[:, :, None] * J[:, None, :]
                flat = cols[:, :, None] * N + cols[:, None, :]
                H += np.bincount(flat.ravel(), vals.ravel(), minlength=N * N).reshape(N, N)
                g += np.bincount(cols.ravel(), ((w * e)[:, None] * J).ravel(), minlength=N)
                self._keep_factors(~mine)
            # Schur complement of x(k0)
            Hdd, Hdk, Hkk = H[:u, :u], H[:u, u:], H[u:, u:]
            L = np.linalg.cholesky(0.5 * (Hdd + Hdd.T))
            A = np.linalg.solve(L, np.column_stack([Hdk, g[:u]]))
            info = Hkk - A[:, :-1].T @ A[:, :-1]
            self._set_prior(info, g[u:] - A[:, :-1].T @ A[:, -1], P[1], o)
            self.positions = P[1:]
            self.k_first += 1


def _as_ids(values: NDArray, name: str) -> NDArray[np.int64]:
    arr = np.asarray(values)
    if arr.dtype.kind in "iu":
        return arr.astype(np.int64)
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return arr.astype(np.int64)
    raise ValueError(f"{name} must hold integer robot ids, got dtype {arr.dtype}")


def smooth(
    ids: tuple[int, ...],
    t_s: NDArray[np.float64],
    i: NDArray[np.int64],
    j: NDArray[np.int64],
    range_m: NDArray[np.float64],
    out_t_s: NDArray[np.float64],
    config: PeerConfig = PeerConfig(),
) -> list[tuple[float, NDArray[np.float64], NDArray[np.float64]]]:
    """Run the fixed-lag smoother over a run's exchanges and report at the output times.

    Parameters
    ----------
    ids : tuple of int
        The team, sorted ids (3 or more robots).
    t_s : ndarray of shape (m,)
        Exchange times [s], non-decreasing.
    i, j : ndarray of shape (m,)
        Robot ids of each exchange (``i != j``, both in ``ids``).
    range_m : ndarray of shape (m,)
        Measured ranges [m].
    out_t_s : ndarray of shape (k,)
        Output times [s], increasing.
    config : PeerConfig
        Settings.

    Returns
    -------
    list of (float, ndarray of shape (n, 2), ndarray of shape (2n, 2n))
        For each output time ``t`` once initialised: ``(t, X, C)`` with ``X`` the positions at
        ``t`` (the keyframe nearest ``t``) in the smoother's frame [m], rows in the order of
        ``ids``, and ``C`` their covariance [m^2] over ``(x0, y0, x1, y1, ...)`` with the
        rigid-motion gauge projected out. Only exchanges with ``t_s <= t`` are used.

    Raises
    ------
    ValueError
        For a team that is not sorted, unique and of at least 3 robots; arrays of mismatched
        lengths or not 1-D; unknown ids or ``i == j``; non-finite values; decreasing exchange
        times or output times that are not increasing.

    Notes
    -----
    Runs with one BLAS thread (through threadpoolctl, when installed). A 64-s run of 7 robots
    with 20 exchanges/s and an output every 0.05 s takes about 4-5 s on one core.
    """
    ids_t = tuple(int(r) for r in ids)
    n = len(ids_t)
    if n < 3:
        raise ValueError(f"the team needs at least 3 robots, got {n}")
    if any(b <= a for a, b in itertools.pairwise(ids_t)):
        raise ValueError(f"ids must be sorted and unique, got {ids_t}")
    t_arr = np.asarray(t_s, dtype=float)
    z_arr = np.asarray(range_m, dtype=float)
    out = np.asarray(out_t_s, dtype=float)
    i_arr = _as_ids(i, "i")
    j_arr = _as_ids(j, "j")
    for name, arr in (("t_s", t_arr), ("i", i_arr), ("j", j_arr), ("range_m", z_arr)):
        if arr.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if out.ndim != 1:
        raise ValueError(f"out_t_s must be 1-D, got shape {out.shape}")
    m = t_arr.size
    if not (i_arr.size == j_arr.size == z_arr.size == m):
        raise ValueError(
            "t_s, i, j and range_m must have the same length, got "
            f"{m}, {i_arr.size}, {j_arr.size}, {z_arr.size}"
        )
    for name, arr in (("t_s", t_arr), ("range_m", z_arr), ("out_t_s", out)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if np.any(np.diff(t_arr) < 0.0):
        raise ValueError("t_s must be non-decreasing")
    if np.any(np.diff(out) <= 0.0):
        raise ValueError("out_t_s must be increasing")
    id_arr = np.array(ids_t, dtype=np.int64)
    a_idx = np.searchsorted(id_arr, i_arr)
    b_idx = np.searchsorted(id_arr, j_arr)
    a_idx_c = np.minimum(a_idx, n - 1)
    b_idx_c = np.minimum(b_idx, n - 1)
    unknown = (id_arr[a_idx_c] != i_arr) | (id_arr[b_idx_c] != j_arr)
    if np.any(unknown):
        named = set(i_arr[unknown].tolist()) | set(j_arr[unknown].tolist())
        bad = sorted(named - set(ids_t))
        raise ValueError(f"exchanges name robots not in the team {ids_t}: {bad}")
    if np.any(a_idx == b_idx):
        raise ValueError("an exchange has i == j")

    limit = (
        threadpool_limits(limits=1, user_api="blas")
        if threadpool_limits is not None
        else contextlib.nullcontext()
    )
    with limit:
        return _run(n, t_arr, a_idx, b_idx, z_arr, out, config)


def _run(
    n: int,
    t_arr: NDArray[np.float64],
    a_idx: NDArray[np.int64],
    b_idx: NDArray[np.int64],
    z_arr: NDArray[np.float64],
    out: NDArray[np.float64],
    config: PeerConfig,
) -> list[tuple[float, NDArray[np.float64], NDArray[np.float64]]]:
    """The smoother's loop over the output times (arguments validated by :func:`smooth`;
    robots as indices into the team)."""
    step = config.step_s
    k_arr = np.floor(t_arr / step + 0.5).astype(np.int64)
    sm = _FixedLagSmoother(n, config)
    results: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = []
    ptr = 0
    last: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    for t in out:
        end = int(np.searchsorted(t_arr, t, side="right"))
        new = slice(ptr, end)
        ptr = end
        k_now = math.floor(t / step + 0.5)
        changed = sm.add_exchanges(k_arr[new], a_idx[new], b_idx[new], z_arr[new], t_arr[new])
        if not sm.initialised:
            sm.forget_before(k_now - sm.lag_keyframes)
            if not sm.try_initialise(k_now, float(t)):
                continue
            changed = True
        changed |= sm.extend_to(k_now)
        if changed or last is None:
            fac = sm.solve()
            last = (sm.positions[-1].copy(), sm.covariance(fac))
        results.append((float(t), last[0].copy(), last[1].copy()))
        sm.marginalise_before(k_now - sm.lag_keyframes)
    return results
