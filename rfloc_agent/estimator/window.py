"""The windowed positions stage: the team's trajectory over the last seconds, fitted jointly to
every ranging exchange the agent holds (``docs/design.md`` §4.11).

Per slot, :class:`TrajectoryWindow` solves one sliding-window least-squares problem over

* the positions of all ``n`` robots at ``K = ceil(window_s / step) + 1`` keyframes
  ``t_k = k step`` (the newest at or just after the slot's time ``t``, the oldest
  ``(K - 1) step`` before it): ``X`` (K, n, 2) [m];
* each robot's range offset ``o`` (n,) [m], with the prior ``N(0, sd_own^2 I + sd_common^2 1 1')``
  of ``docs/design.md`` §4.10 (a part of its own and a part common to the team's radios);
* each link's persistent error ``c`` (L,) [m], ``L = n (n - 1) / 2``, constant over the window,
  with the prior ``N(0, sigma_c^2)``: the error that repeated exchanges of one link share
  (multipath, the robots' bodies) is counted once, not averaged away;

against these factors:

* **ranges**: exchange ``e`` of robots ``a`` and ``b`` at time ``t_e`` (between keyframes ``k``
  and ``k + 1``, ``u = (t_e - t_k) / step``), with its configured bias removed::

      z_e = |p_a(t_e) - p_b(t_e)| + o_a + o_b + c_ab + v_e,   p(t_e) = (1 - u) x_k + u x_(k+1)

  with ``var(v_e)`` the variance of one exchange and a Huber kernel of ``huber_k`` standard
  deviations (iteratively reweighted) for non-line-of-sight ranges;
* **motion**: white acceleration of spectral density ``q`` per axis, as second differences of
  each robot's keyframes, ``x_(k+1) - 2 x_k + x_(k-1) ~ N(0, (2/3) q step^3 I)`` (the variance of
  the second difference of a Wiener-velocity path sampled every ``step``; neighbouring
  differences, which share an interval, are correlated by 1/4 in that model and are taken as
  independent here, so the ``q`` tuned is the prior's own, not the path's);
* **speed**: ``x_(k+1) - x_k ~ N(0, (speed_sd step)^2 I)``, a weak prior: no factor above sees a
  velocity common to the team;
* **gauge**: a weak prior on the oldest keyframe's positions at their current estimate, of
  variance ``position_prior_var_m2`` (:meth:`TrajectoryWindow.initialise`): relative ranges see
  neither translation nor rotation.

Gauss-Newton, warm-started from the previous slot's solution shifted by the keyframes that
elapsed (a new keyframe extrapolated at constant velocity), ``max_iterations`` steps per slot.
The normal equations are an arrowhead: the positions' information ``A`` is banded (second
differences span three keyframes: lower bandwidth ``4 n``), bordered by the ``n + L`` offsets
and links. They are solved by a banded Cholesky factorisation of ``A`` and the Schur complement
``S = F - E' A^-1 E`` onto the border. With the newest two keyframes ordered last, their
marginal covariance is ``(L22 L22')^-1 + Y S^-1 Y'``: ``L22`` the trailing block of ``A``'s
factor, ``Y`` the trailing rows of ``A^-1 E`` (what the offsets' and links' errors add). The
positions at ``t`` are interpolated
between them, with their covariance.

Between windows, the offsets' posterior is handed over. Every ``handover_every_s`` the
offsets' and links' posterior is kept: their mean and the Schur complement ``S`` (the
information the window's exchanges and priors give them, the positions marginalised out). Once
the window's start has passed the time it was kept at, so that the window holds none of the
exchanges it was fitted to, the newest such posterior becomes the offsets' prior. Its
covariance is grown by a random walk of ``offset_walk_m2_s`` per second up to the hand-over.
The links' errors start again from their configured prior unless ``link_walk_m2_s`` is set.
The exchanges never count twice: a window's prior comes only from exchanges before its start.
The links' prior does count once per window, and that is a model, not a bookkeeping detail. The
ranges see only ``o_a + o_b + c_ab``, so whatever tells the offsets from the links comes from
the links' prior. Starting the links afresh says that a link's persistent error renews from
one window to the next. On a moving team that is about right: the TIERS links' errors, as 5-s
medians against the truth, vary by 0.1-0.18 m, about their prior's 0.14 m. On a team that
stands still it is not (those errors hold to 0.01 m): there the chain grows more confident of
the offsets than its data allow, down to where the offsets' walk holds it. Handing the links
over as well (``link_walk_m2_s``) is the model without that assumption. It was less accurate
on the tuning half (``docs/design.md`` §10).
The positions carry nothing from one window to the next
but the warm start and the gauge prior's anchor (the oldest keyframe's estimate, held with a
standard deviation of metres: a frame, not data): dropped keyframes are not marginalised into a
prior as a fixed-lag smoother would, so no position is frozen at an old linearisation.

:attr:`TrajectoryWindow.misfit` is the median absolute residual of the exchanges of the last
``misfit_s``, before the slot's step, in standard deviations of one exchange. It is below 1
for a fit that follows the team (0.67 for Gaussian residuals of the assumed variance). It is far
above 1 for a fit that folded (a robot mirrored across the line of two others, a minimum the
ranges of the next slots do not pull it out of) or for a robot carried away. Above
``misfit_max`` the profile starts the window again from the slot's shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, cho_solve, cholesky_banded, solve_triangular
from scipy.linalg.lapack import dtbtrs


@dataclass(frozen=True)
class WindowConfig:
    """Tuning of the windowed positions stage (:class:`TrajectoryWindow`)."""

    window_s: float = 10.0
    """Length of the window [s]: how far back the exchanges reach."""
    step_s: float | None = None
    """Time between keyframes [s]; None: one TDMA round (``n`` slots), so that about ``n``
    exchanges fall between two keyframes."""
    accel_psd_m2_s3: float = 0.05
    """Spectral density ``q`` of each robot's acceleration, per axis [m^2/s^3]."""
    speed_sd_m_s: float = 1.0
    """Prior standard deviation of each robot's speed along each axis [m/s], as first
    differences of its keyframes: ranges and second differences see no velocity common to
    the team (a gauge, like the translation); robots do not outrun it."""
    exchange_sd_m: float | None = None
    """Standard deviation of one exchange's noise ``v`` [m]; None: the ranging filters' ToF
    noise, scaled to their innovations."""
    min_robots: int = 4
    """Fewest robots the window is fitted for; a smaller team keeps the slot's shape. Three
    robots have no redundant link (``docs/design.md`` §4.10): the window can learn neither
    their offsets nor their links' errors, and its fit of their trajectory was less accurate
    than the slot's shape on the tuning half (§10)."""
    huber_k: float = 3.0
    """Huber threshold, in standard deviations of one exchange."""
    max_iterations: int = 1
    """Gauss-Newton steps per slot (warm-started; the window moves one slot at a time)."""
    tolerance_m: float = 1e-4
    """Stop iterating when no position moves more than this [m]."""
    misfit_s: float = 1.0
    """The newest exchanges whose fit is checked [s] (:attr:`TrajectoryWindow.misfit`)."""
    misfit_max: float = 2.0
    """Largest median absolute residual of those exchanges, in standard deviations of one
    exchange, before the fit is taken for a fold and the profile restarts the window (a
    guard: no tuning variant reaches it, ``docs/design.md`` §10)."""
    handover_every_s: float | None = 2.5
    """How often the offsets' and links' posterior is kept [s], to become the prior of a later
    window once that window holds none of the exchanges it was fitted to; None: every window
    starts from the configured priors."""
    offset_walk_m2_s: float = 1e-4
    """Random walk of each robot's offset between a kept posterior and the window it is
    handed to [m^2/s]; chosen on the tuning half of the held-out variants
    (``docs/design.md`` §10)."""
    link_walk_m2_s: float | None = None
    """Random walk of each link's persistent error between a kept posterior and the window it
    is handed to [m^2/s]; None: the links' errors are not handed over (each window starts
    them from their prior)."""

    def __post_init__(self) -> None:
        if not self.window_s > 0:
            raise ValueError(f"WindowConfig.window_s must be > 0, got {self.window_s}")
        if self.step_s is not None and not self.step_s > 0:
            raise ValueError(f"WindowConfig.step_s must be > 0 or None, got {self.step_s}")
        if not self.accel_psd_m2_s3 > 0:
            raise ValueError(
                f"WindowConfig.accel_psd_m2_s3 must be > 0, got {self.accel_psd_m2_s3}"
            )
        if self.exchange_sd_m is not None and not self.exchange_sd_m > 0:
            raise ValueError(f"WindowConfig.exchange_sd_m must be > 0, got {self.exchange_sd_m}")
        if self.min_robots < 3:
            raise ValueError(f"WindowConfig.min_robots must be >= 3, got {self.min_robots}")
        if not self.speed_sd_m_s > 0:
            raise ValueError(f"WindowConfig.speed_sd_m_s must be > 0, got {self.speed_sd_m_s}")
        if not self.huber_k > 0:
            raise ValueError(f"WindowConfig.huber_k must be > 0, got {self.huber_k}")
        if self.max_iterations < 1:
            raise ValueError(f"WindowConfig.max_iterations must be >= 1, got {self.max_iterations}")
        if not self.tolerance_m >= 0:
            raise ValueError(f"WindowConfig.tolerance_m must be >= 0, got {self.tolerance_m}")
        if not self.misfit_s > 0:
            raise ValueError(f"WindowConfig.misfit_s must be > 0, got {self.misfit_s}")
        if not self.misfit_max > 0:
            raise ValueError(f"WindowConfig.misfit_max must be > 0, got {self.misfit_max}")
        if self.handover_every_s is not None and not self.handover_every_s > 0:
            raise ValueError(
                f"WindowConfig.handover_every_s must be > 0 or None, got {self.handover_every_s}"
            )
        if not self.offset_walk_m2_s >= 0:
            raise ValueError(
                f"WindowConfig.offset_walk_m2_s must be >= 0, got {self.offset_walk_m2_s}"
            )
        if self.link_walk_m2_s is not None and not self.link_walk_m2_s >= 0:
            raise ValueError(
                f"WindowConfig.link_walk_m2_s must be >= 0 or None, got {self.link_walk_m2_s}"
            )


class TrajectoryWindow:
    """The team's recent trajectory, offsets and link errors, fitted to the window's exchanges
    (module docstring).

    Parameters
    ----------
    n : int
        Team size.
    config : WindowConfig
        Its tuning (``window_s``, ``accel_psd_m2_s3``, ``speed_sd_m_s``, ``huber_k``,
        ``max_iterations``, ``tolerance_m``, ``misfit_s``, the hand-over's; ``step_s``,
        ``exchange_sd_m``, ``min_robots`` and ``misfit_max`` are the profile's to apply).
    step_s : float
        Time between keyframes [s].
    offset_prior_m2 : ndarray of shape (n, n)
        Prior covariance of the robots' range offsets [m^2].
    link_prior_m2 : float
        Prior variance of each link's persistent error [m^2].
    capacity : int
        Most exchanges held (the oldest are overwritten): at least the window's slots.

    Attributes
    ----------
    X : ndarray of shape (K, n, 2)
        Keyframe positions [m], oldest first; valid once :attr:`initialised`.
    offsets_m : ndarray of shape (n,)
        Each robot's range offset [m].
    link_errors_m : ndarray of shape (L,)
        Each link's persistent error [m], in ``numpy.triu_indices(n, 1)`` order.
    misfit : float
        The last solve's misfit (module docstring), in standard deviations of one exchange.
    """

    def __init__(
        self,
        n: int,
        config: WindowConfig,
        step_s: float,
        offset_prior_m2: NDArray[np.float64],
        link_prior_m2: float,
        capacity: int,
    ) -> None:
        if n < 3:
            raise ValueError(f"a window needs at least 3 robots, got {n}")
        if not step_s > 0 or not link_prior_m2 > 0 or capacity < 1:
            raise ValueError("step_s and link_prior_m2 must be > 0 and capacity >= 1")
        self.n = n
        self.config = config
        self.step_s = float(step_s)
        self.K = max(3, math.ceil(config.window_s / self.step_s) + 1)
        self.L = n * (n - 1) // 2
        self._pair = np.full((n, n), -1, dtype=np.int64)
        iu = np.triu_indices(n, 1)
        self._pair[iu] = np.arange(self.L)
        self._pair[iu[1], iu[0]] = np.arange(self.L)
        self.border = n + self.L
        """Unknowns besides the positions: the offsets, then the links' errors."""
        self.Np = 2 * n * self.K
        """Position unknowns, keyframe by keyframe (robot, axis within)."""
        self.bandwidth = 4 * n
        """Lower bandwidth of the positions' information (second differences span 3
        keyframes)."""
        # exchanges: a ring of (t, a, b, z)
        self._t = np.full(capacity, -np.inf)
        self._a = np.zeros(capacity, dtype=np.int64)
        self._b = np.zeros(capacity, dtype=np.int64)
        self._z = np.zeros(capacity)
        self._next = 0
        self.count = 0
        """Exchanges held (at most ``capacity``)."""
        self.X = np.zeros((self.K, n, 2))
        self.offsets_m = np.zeros(n)
        self.link_errors_m = np.zeros(self.L)
        self.k_last = 0
        """Index of the newest keyframe: its time is ``k_last * step_s``."""
        self.initialised = False
        self._t_solved = -math.inf
        self._anchor = np.zeros((n, 2))
        self._gauge_information = 0.0
        size = 4 * n  # the trailing block of A's factor in its banded storage
        rows, cols = np.tril_indices(size)  # all within the band: size - 1 < bandwidth
        self._trailing_index = (rows, cols, rows - cols, cols + self.Np - size)
        self._constant_information(np.asarray(offset_prior_m2, float), link_prior_m2)
        self._F_prior = self._F0.copy()
        """The configured priors' information over the offsets and links."""
        self._prior_mean = np.zeros(self.border)
        """The offsets' and links' prior mean [m]: zero, or a handed-over posterior's."""
        self._kept: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = []
        """Kept posteriors of the offsets and links: (time [s], mean, information)."""
        self._prior_t = -math.inf
        self.misfit = 0.0

    # ------------------------------------------------------------------------------ the data
    def add(self, t_s: float, a: int, b: int, range_m: float) -> None:
        """One exchange of robots ``a != b`` (team indices) at ``t_s`` [s], its bias removed
        [m]; a non-finite time or range, or ``a == b``, is ignored."""
        if not (math.isfinite(t_s) and math.isfinite(range_m)) or a == b:
            return  # never fitted: one bad number would poison every keyframe
        k = self._next
        self._t[k], self._a[k], self._b[k], self._z[k] = t_s, a, b, range_m
        self._next = (k + 1) % self._t.size
        self.count = min(self.count + 1, self._t.size)

    def restart(self) -> None:
        """Forget the fitted trajectory (after a failed solve): :meth:`initialise` again."""
        self.initialised = False

    def stale(self, t_s: float) -> bool:
        """Whether the window has not been solved for its whole length before ``t_s`` [s] (a
        gap: no keyframe left to warm-start from; initialise it again)."""
        return t_s - self._t_solved >= (self.K - 1) * self.step_s

    def held(self, since_s: float) -> int:
        """Exchanges stamped at or after ``since_s`` [s]."""
        return int(np.count_nonzero(self._t >= since_s))

    def initialise(self, t_s: float, X: NDArray[np.float64], position_prior_var_m2: float) -> None:
        """Start every keyframe of the window ending at ``t_s`` [s] at positions ``X`` (n, 2)
        [m] (a robot standing still), offsets and link errors at zero; the gauge prior's
        variance ``position_prior_var_m2`` [m^2]."""
        self.k_last = math.ceil(t_s / self.step_s - 1e-9)
        self._t_solved = t_s
        self.X[:] = np.asarray(X, float)[None]
        self.offsets_m[:] = 0.0
        self.link_errors_m[:] = 0.0
        self._anchor = self.X[0].copy()
        self._set_gauge(float(position_prior_var_m2))
        self._F0 = self._F_prior.copy()
        self._prior_mean[:] = 0.0
        self._kept.clear()
        self._prior_t = -math.inf
        self.initialised = True

    # ----------------------------------------------------------------------------- the solve
    def solve(
        self, t_s: float, exchange_var_m2: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Fit the window ending at ``t_s`` [s] and return the positions there.

        Parameters
        ----------
        t_s : float
            The slot's time [s]; not before the last solve's.
        exchange_var_m2 : float
            Variance of one exchange's noise ``v`` [m^2].

        Returns
        -------
        positions : ndarray of shape (n, 2)
            At ``t_s`` [m], in the window's frame.
        covariance : ndarray of shape (2 n, 2 n)
            Their joint covariance [m^2], ``(x_0, y_0, x_1, y_1, ...)``, in the gauge of the
            oldest keyframe's prior.
        """
        if not self.initialised:
            raise RuntimeError("initialise the window first")
        if t_s < self._t_solved:
            raise ValueError(f"solve times must not go back: {t_s} after {self._t_solved}")
        self._t_solved = t_s
        self.misfit = 0.0
        self._advance(math.ceil(t_s / self.step_s - 1e-9))
        n2, m, Np, bw = 2 * self.n, self.border, self.Np, self.bandwidth
        t0 = (self.k_last - self.K + 1) * self.step_s
        self._hand_over(t0, t_s)
        keep = (self._t >= t0 - 1e-9) & (self._t <= t_s + 1e-9)
        t, a, b, z = self._t[keep], self._a[keep], self._b[keep], self._z[keep]
        u = np.clip((t - t0) / self.step_s, 0.0, self.K - 1.0)
        k = np.minimum(u.astype(np.int64), self.K - 2)
        u -= k
        sigma = math.sqrt(exchange_var_m2)
        link = self._pair[a, b]
        # each exchange's unknowns: x, y of a and b at keyframes k and k + 1; o_a, o_b, c_ab
        P = np.empty((t.size, 8), dtype=np.int64)
        for col, (end, dk) in enumerate(((a, 0), (a, 1), (b, 0), (b, 1))):
            P[:, 2 * col] = (k + dk) * n2 + 2 * end
            P[:, 2 * col + 1] = P[:, 2 * col] + 1
        B = np.stack([a, b, self.n + link], axis=1)
        lower = P[:, :, None] >= P[:, None, :]
        flat_A = ((P[:, :, None] - P[:, None, :]) * Np + P[:, None, :])[lower]
        flat_E = (P[:, :, None] * m + B[:, None, :]).ravel()
        flat_F = (B[:, :, None] * m + B[:, None, :]).ravel()
        jac = np.empty((t.size, 8))
        x_p = self.X.reshape(-1)
        for iteration in range(self.config.max_iterations):
            pa = (1 - u)[:, None] * self.X[k, a] + u[:, None] * self.X[k + 1, a]
            pb = (1 - u)[:, None] * self.X[k, b] + u[:, None] * self.X[k + 1, b]
            diff = pa - pb
            dist = np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-9)
            unit = diff / dist[:, None]
            error = dist + self.offsets_m[a] + self.offsets_m[b] + self.link_errors_m[link] - z
            if iteration == 0:  # the misfit of the warm start, before its step
                newest = t > t_s - self.config.misfit_s
                if newest.any():
                    self.misfit = float(np.median(np.abs(error[newest]))) / sigma
            huber = np.minimum(1.0, self.config.huber_k * sigma / np.maximum(np.abs(error), 1e-12))
            weight = huber / exchange_var_m2
            for col, scale in enumerate((1 - u, u, u - 1, -u)):
                jac[:, 2 * col] = scale * unit[:, 0]
                jac[:, 2 * col + 1] = scale * unit[:, 1]
            jw = jac * weight[:, None]
            # the normal equations [[A, E], [E', F]]: A banded over the positions (lower
            # storage), E their coupling to the offsets and links, F over those
            ab = self._A0 + np.bincount(
                flat_A, (jw[:, :, None] * jac[:, None, :])[lower], (bw + 1) * Np
            ).reshape(bw + 1, Np)
            E = np.bincount(flat_E, np.repeat(jw, 3, axis=1).ravel(), Np * m).reshape(Np, m)
            F = self._F0 + np.bincount(flat_F, np.repeat(weight, 9), m * m).reshape(m, m)
            x_b = np.concatenate([self.offsets_m, self.link_errors_m])
            g_p = np.bincount(P.ravel(), (jw * error[:, None]).ravel(), Np) + self._motion @ x_p
            g_p[:n2] += (self.X[0].ravel() - self._anchor.ravel()) * self._gauge_information
            g_b = np.bincount(B.ravel(), np.repeat(weight * error, 3), m) + self._F0 @ (
                x_b - self._prior_mean
            )
            # A = L L' (banded); Z = L^-1 [E, g_p]; the Schur complement S = F - Z_E' Z_E
            chol_A = cholesky_banded(ab, lower=True, check_finite=False)
            Z, info = dtbtrs(chol_A, np.column_stack([E, g_p]), uplo="L")
            if info != 0:
                raise np.linalg.LinAlgError(f"banded triangular solve failed ({info})")
            Z_E, z_g = Z[:, :m], Z[:, m]
            S = F - Z_E.T @ Z_E
            chol_S = cho_factor(S, lower=True, check_finite=False)
            step_b = -cho_solve(chol_S, g_b - Z_E.T @ z_g, check_finite=False)
            step_p, info = dtbtrs(chol_A, z_g + Z_E @ step_b, uplo="L", trans="T")
            if info != 0:
                raise np.linalg.LinAlgError(f"banded triangular solve failed ({info})")
            self.offsets_m += step_b[: self.n]
            self.link_errors_m += step_b[self.n :]
            x_p -= step_p
            if float(np.max(np.abs(step_p))) <= self.config.tolerance_m:
                break
        self._keep(t_s, S)
        # the newest two keyframes are the trailing 4n positions: with M = L22^-1 (the trailing
        # block of A's factor), A^-1 there is M' M, and the offsets and links add
        # Y S^-1 Y' with Y = M' Z_t (Z_t the trailing rows of Z_E)
        M = self._trailing_factor_inverse(chol_A)
        Z_t = Z_E[-2 * n2 :]
        inner = np.eye(2 * n2) + Z_t @ cho_solve(chol_S, Z_t.T, check_finite=False)
        C = M.T @ inner @ M
        u_t = float(np.clip(t_s / self.step_s - (self.k_last - 1), 0.0, 1.0))
        T = np.hstack([(1 - u_t) * np.eye(n2), u_t * np.eye(n2)])
        positions = (1 - u_t) * self.X[-2] + u_t * self.X[-1]
        return positions, T @ C @ T.T

    # ------------------------------------------------------------------------------ internals
    def _keep(self, t_s: float, S: NDArray[np.float64]) -> None:
        """Keep the offsets' and links' posterior (information ``S``, the Schur complement)
        every ``handover_every_s``."""
        every = self.config.handover_every_s
        if every is None:
            return
        last = self._kept[-1][0] if self._kept else self._prior_t
        if t_s - last >= every - 1e-9:
            x_b = np.concatenate([self.offsets_m, self.link_errors_m])
            self._kept.append((t_s, x_b, S.copy()))

    def _hand_over(self, t0: float, t_s: float) -> None:
        """The newest kept posterior fitted only to exchanges before the window's start
        ``t0`` [s] (kept strictly before it: the window holds the exchanges at ``t0``)
        becomes the offsets' (and the links') prior, its covariance grown by their random
        walks up to ``t_s`` [s]."""
        ready = [e for e in self._kept if e[0] < t0 - 1e-9]  # the window holds t >= t0
        if not ready:
            return
        t_k, x_b, S = ready[-1]
        self._kept = [e for e in self._kept if e[0] > t_k]
        self._prior_t = t_k
        c, n = self.config, self.n
        cov = np.linalg.inv(S)
        dt = t_s - t_k
        cov[np.arange(n), np.arange(n)] += c.offset_walk_m2_s * dt
        mean = x_b.copy()
        if c.link_walk_m2_s is None:
            F = self._F_prior.copy()
            F[:n, :n] = np.linalg.inv(cov[:n, :n])
            mean[n:] = 0.0
        else:
            d = np.arange(n, self.border)
            cov[d, d] += c.link_walk_m2_s * dt
            F = np.linalg.inv(cov)
        self._F0 = F
        self._prior_mean = mean

    def _trailing_factor_inverse(self, chol: NDArray[np.float64]) -> NDArray[np.float64]:
        """``L22^-1``: the inverse of the trailing 4n block of ``A``'s lower banded factor."""
        rows, cols, band, band_cols = self._trailing_index
        size = 4 * self.n
        L22 = np.zeros((size, size))
        L22[rows, cols] = chol[band, band_cols]
        return solve_triangular(L22, np.eye(size), lower=True, check_finite=False)

    def _advance(self, k_last: int) -> None:
        """Shift the keyframes so that the newest is ``k_last``; new ones at constant velocity."""
        shift = k_last - self.k_last
        if shift <= 0:
            return
        velocity = self.X[-1] - self.X[-2]
        keep = max(self.K - shift, 0)
        if keep:
            self.X[:keep] = self.X[shift:].copy()
        last = self.X[keep - 1].copy() if keep else self.X[-1].copy()
        for r in range(keep, self.K):
            last = last + velocity
            self.X[r] = last
        self.k_last = k_last
        self._anchor = self.X[0].copy()

    def _set_gauge(self, var_m2: float) -> None:
        """The gauge prior's variance [m^2] on the oldest keyframe's positions, into ``_A0``."""
        self._A0[0, : 2 * self.n] += 1.0 / var_m2 - self._gauge_information
        self._gauge_information = 1.0 / var_m2

    def _constant_information(
        self, offset_prior_m2: NDArray[np.float64], link_prior_m2: float
    ) -> None:
        """The information of the priors and the motion factors, fixed by the team's size, the
        window and the tuning: ``_motion`` (dense, for the gradient) and ``_A0`` (its lower
        banded storage) over the positions, ``_F0`` over the offsets and links (the gauge
        prior's is set by :meth:`initialise`)."""
        n, K = self.n, self.K
        F0 = np.zeros((self.border, self.border))
        F0[:n, :n] = np.linalg.inv(offset_prior_m2)
        d = np.arange(n, self.border)
        F0[d, d] = 1.0 / link_prior_m2
        var = 2.0 / 3.0 * self.config.accel_psd_m2_s3 * self.step_s**3
        D2 = np.zeros((K - 2, K))
        for r in range(K - 2):
            D2[r, r : r + 3] = (1.0, -2.0, 1.0)
        D1 = np.eye(K - 1, K, 1) - np.eye(K - 1, K)
        speed_var = (self.config.speed_sd_m_s * self.step_s) ** 2
        motion = np.kron(D2.T @ D2 / var + D1.T @ D1 / speed_var, np.eye(2 * n))
        A0 = np.zeros((self.bandwidth + 1, self.Np))
        for off in range(self.bandwidth + 1):
            A0[off, : self.Np - off] = np.diagonal(motion, -off)
        self._motion, self._A0, self._F0 = motion, A0, F0
