"""Per-link ranging EKF fusing time-of-flight and RSSI (docs/design.md §4.1; paper section 3.1,
ref. [13]).

State of the link ``i -> j``::

    x = [d, d_dot, rho0, alpha]

distance [m], its rate [m/s], and the link's log-distance path-loss parameters, learned online:
intercept at 1 m ``rho0`` [dBm] and exponent ``alpha`` [-].

* Predict: constant velocity for ``[d, d_dot]`` driven by white acceleration of spectral density
  ``q_a`` (or, with a rate time constant, a mean-reverting rate: Singer's model); random walks
  for ``rho0`` and ``alpha``.
* ToF update: ``z = d + b + v``, ``H = [1, 0, 0, 0]``, ``R = sigma_d^2``; ``b`` is the radio's
  calibrated bias (configuration, not estimated).
* RSSI update, in the RSSI domain (inverting RSSI to a distance is biased):
  ``z = rho0 - 10 alpha log10(d) + v``, ``H = [-10 alpha / (d ln 10), 0, 1, -10 log10(d)]``,
  ``R = sigma_rho^2 + step^2 / 12``. Saturated readings are skipped.

The filter bank keeps all of an agent's links in arrays so the per-slot prediction is one
vectorised step; updates touch one link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

EMULATED_TOF_BIAS_M = 0.3842 * math.sqrt(0.4)
"""ToF bias of the emulated radio [m]: ``E[a_d] * sigma_d`` from Eq. 20 (about 0.243 m)."""


@dataclass(frozen=True)
class RangingConfig:
    """Tuning of the per-link ranging EKF (docs/design.md §4.1).

    State ``x = [d, d_dot, rho0, alpha]``: distance [m], its rate [m/s], the link's path-loss
    intercept at 1 m [dBm] and its path-loss exponent [-].
    """

    accel_noise_m2_s3: float = 0.5
    """White-acceleration spectral density ``q_a`` of the distance [m^2/s^3]."""
    rate_time_constant_s: float | None = None
    """If set, the distance rate is mean-reverting with this time constant ``tau`` [s] (Singer's
    model: ``d_dot`` an Ornstein-Uhlenbeck process driven by the same ``q_a``, stationary
    variance ``q_a tau / 2``) instead of a random walk (constant velocity, the default). Robots
    turn and stop, so over gaps much longer than ``tau`` the distance spreads like ``q_a tau^2 t``
    rather than ``q_a t^3 / 3``."""
    rho0_walk_dbm2_s: float = 1e-3
    """Random-walk spectral density of ``rho0`` [dBm^2/s]."""
    alpha_walk_1_s: float = 1e-5
    """Random-walk spectral density of ``alpha`` [1/s]."""
    tof_var_m2: float = 0.4
    """ToF measurement variance ``sigma_d^2`` [m^2] (Eq. 20)."""
    tof_bias_m: float = EMULATED_TOF_BIAS_M
    """Calibrated ToF bias ``b`` [m]: ``z = d + b + v``."""
    rssi_var_dbm2: float = 20.0
    """RSSI noise variance ``sigma_rho^2`` [dBm^2] (Eq. 18)."""
    rssi_step_dbm: float = 2.0
    """RSSI quantisation step [dB]; adds ``step^2 / 12`` to the RSSI variance."""
    rssi_saturation_dbm: tuple[float, float] = (-97.0, -35.0)
    """Readings at or beyond these limits [dBm] are saturated and skipped."""
    prior_rho0_dbm: float = -45.0
    prior_rho0_var_dbm2: float = 100.0
    prior_alpha: float = 2.0
    prior_alpha_var: float = 1.0
    prior_rate_var_m2_s2: float = 1.0
    """Prior variance of ``d_dot`` at initialisation [m^2/s^2]."""
    min_distance_m: float = 0.1
    """Distances are clamped to at least this after each update [m]."""
    gate_chi2: float | None = None
    """If set, measurements whose normalised innovation ``y^2/S`` exceeds this are rejected."""
    noise_scale_window: int | None = None
    """If set, the filters' noise (``Q``, and ``R`` of ToF) is scaled by a factor ``lambda``
    fitted online to the last this many ToF innovations of the robot's links, so that they
    match it: ``lambda = median(y^2 / S_1) / 0.4549``, ``S_1 = S / lambda`` the innovation
    variance at scale 1 and 0.4549 the median of a chi-square with one degree of freedom (the
    median: a non-line-of-sight reading does not move it). A real radio's spread and a real
    team's motion are not the configuration's; this fits them without truth
    (``docs/design.md`` §4.1). Until ten innovations are in, ``lambda = 1``."""
    noise_scale_bounds: tuple[float, float] = (0.01, 10.0)
    """Least and largest ``lambda``."""
    rssi_censor_margin_db: float | None = None
    """If set, RSSI readings are skipped whenever the link's predicted RSSI lies within this
    margin [dB] of a saturation limit. Skipping only the saturated readings (the default)
    censors the noise near the limits: close robots then read as farther than they are. The
    choice made from the prediction, not the reading, has no such bias."""

    def __post_init__(self) -> None:
        for name in (
            "accel_noise_m2_s3",
            "rho0_walk_dbm2_s",
            "alpha_walk_1_s",
            "rssi_step_dbm",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"RangingConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in (
            "tof_var_m2",
            "rssi_var_dbm2",
            "prior_rho0_var_dbm2",
            "prior_alpha_var",
            "prior_rate_var_m2_s2",
            "min_distance_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"RangingConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.rssi_censor_margin_db is not None and not self.rssi_censor_margin_db >= 0:
            raise ValueError(
                f"RangingConfig.rssi_censor_margin_db must be >= 0 or None, "
                f"got {self.rssi_censor_margin_db}"
            )
        if self.noise_scale_window is not None and self.noise_scale_window < 10:
            raise ValueError(
                f"RangingConfig.noise_scale_window must be >= 10 or None, "
                f"got {self.noise_scale_window}"
            )
        for name in ("rate_time_constant_s", "gate_chi2"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"RangingConfig.{name} must be > 0 or None, got {value}")

    @property
    def rssi_total_var_dbm2(self) -> float:
        """RSSI measurement variance including quantisation: ``sigma_rho^2 + step^2/12``."""
        return self.rssi_var_dbm2 + self.rssi_step_dbm**2 / 12.0


_LN10 = math.log(10.0)
_CHI2_1_MEDIAN = 0.45493642311957283
"""Median of the chi-square with one degree of freedom."""
_H_TOF = np.array([1.0, 0.0, 0.0, 0.0])


def transition(dt: float, config: RangingConfig) -> tuple[float, float]:
    """The ``[d, d_dot]`` block ``F = [[1, a], [0, b]]`` of the ranging transition over ``dt`` [s].

    Returns
    -------
    a : float
        How far the rate carries the distance [s]: ``dt`` (constant velocity) or, with a rate
        time constant ``tau``, ``tau (1 - exp(-dt / tau))``.
    b : float
        How much of the rate remains [-]: 1 or ``exp(-dt / tau)``.
    """
    tau = config.rate_time_constant_s
    if tau is None:
        return dt, 1.0
    return -tau * math.expm1(-dt / tau), math.exp(-dt / tau)


def _singer_spread(x: float) -> float:
    """``2x - 3 + 4 exp(-x) - exp(-2x)``, by its series where the closed form cancels."""
    if x > 0.5:
        return 2.0 * x - 3.0 + 4.0 * math.exp(-x) - math.exp(-2.0 * x)
    total, term = 0.0, 1.0  # term = (-x)^k / k!, k from 0
    for k in range(1, 16):
        term *= -x / k
        if k >= 3:
            total += (4.0 - 2.0**k) * term
    return total


def process_noise(dt: float, config: RangingConfig) -> NDArray[np.float64]:
    """Discrete process noise of the ranging state over ``dt`` seconds.

    Returns
    -------
    ndarray of shape (4, 4)
        For ``[d, d_dot]``: ``q_a [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (constant velocity) or,
        with a rate time constant ``tau`` and ``x = dt / tau`` (Singer's model),
        ``q_a tau / 2 [[tau^2 (2x - 3 + 4 e^-x - e^-2x), tau (1 - e^-x)^2],
        [tau (1 - e^-x)^2, 1 - e^-2x]]``, which tends to the former as ``tau`` grows. ``q dt`` on
        the diagonal for ``rho0`` and ``alpha``.
    """
    q = config.accel_noise_m2_s3
    tau = config.rate_time_constant_s
    Q = np.zeros((4, 4))
    if tau is None:
        Q[0, 0] = q * dt**3 / 3.0
        Q[0, 1] = Q[1, 0] = q * dt**2 / 2.0
        Q[1, 1] = q * dt
    else:
        x = dt / tau
        half = 0.5 * q * tau
        Q[0, 0] = half * tau**2 * _singer_spread(x)
        Q[0, 1] = Q[1, 0] = half * tau * math.expm1(-x) ** 2
        Q[1, 1] = -half * math.expm1(-2.0 * x)
    Q[2, 2] = config.rho0_walk_dbm2_s * dt
    Q[3, 3] = config.alpha_walk_1_s * dt
    return Q


@njit
def _scalar_update_kernel(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    y: float,
    H: NDArray[np.float64],
    R: float,
    gate_chi2: float,
) -> bool:
    n = x.shape[0]
    PHt = np.zeros(n)
    for i in range(n):
        for j in range(n):
            PHt[i] += P[i, j] * H[j]
    # S = H P H' + R
    S = R
    for i in range(n):
        S += H[i] * PHt[i]
    if gate_chi2 > 0.0 and y * y / S > gate_chi2:
        return False
    # K = P H' / S
    K = PHt / S
    for i in range(n):
        x[i] += K[i] * y
    # Joseph form P = (I - K H) P (I - K H)' + K R K', which stays symmetric positive
    # semi-definite under rounding where the short form (I - K H) P need not.
    A = np.eye(n)
    for i in range(n):
        for j in range(n):
            A[i, j] -= K[i] * H[j]
    AP = A @ P
    P[:, :] = AP @ A.T
    for i in range(n):
        for j in range(n):
            P[i, j] += R * K[i] * K[j]
    return True


def scalar_update(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    y: float,
    H: NDArray[np.float64],
    R: float,
    gate_chi2: float | None = None,
) -> bool:
    """EKF update with one scalar measurement, in place, Joseph form.

    Parameters
    ----------
    x : ndarray of shape (4,)
        State, updated in place.
    P : ndarray of shape (4, 4)
        Covariance, updated in place.
    y : float
        Innovation ``z - h(x)``.
    H : ndarray of shape (4,)
        Measurement Jacobian (one row).
    R : float
        Measurement variance.
    gate_chi2 : float or None
        Reject the measurement when ``y^2 / S`` exceeds this.

    Returns
    -------
    bool
        Whether the measurement was applied.
    """
    return bool(
        _scalar_update_kernel(x, P, float(y), H, float(R), 0.0 if gate_chi2 is None else gate_chi2)
    )


@njit
def _tof_update_kernel(x, P, tof_m, bias_m, var_m2, gate_chi2, min_distance):
    """ToF update ``z = d + b + v``, ``H = [1, 0, 0, 0]``; clamps ``d``. Returns whether used."""
    used = _scalar_update_kernel(x, P, tof_m - (x[0] + bias_m), _H_TOF, var_m2, gate_chi2)
    x[0] = max(x[0], min_distance)
    return used


@njit
def _rssi_update_kernel(x, P, rssi_dbm, var_dbm2, gate_chi2, min_distance):
    """RSSI update ``z = rho0 - 10 alpha log10(d) + v`` in the RSSI domain; clamps ``d``."""
    d = x[0]
    alpha = x[3]
    log_d = math.log10(d)
    y = rssi_dbm - (x[2] - 10.0 * alpha * log_d)
    H = np.empty(4)
    H[0] = -10.0 * alpha / (d * _LN10)
    H[1] = 0.0
    H[2] = 1.0
    H[3] = -10.0 * log_d
    used = _scalar_update_kernel(x, P, y, H, var_dbm2, gate_chi2)
    x[0] = max(x[0], min_distance)
    return used


@njit
def _write_row_kernel(x, P, initialised, skip, d_row, var_row):
    d_row[skip] = 0.0
    var_row[skip] = 0.0
    for k in range(x.shape[0]):
        e = k if k < skip else k + 1
        if initialised[k]:
            d_row[e] = x[k, 0]
            var_row[e] = P[k, 0, 0]
        else:
            d_row[e] = 0.0
            var_row[e] = np.inf


@njit
def _predict_links_kernel(x, P, a, b, Q, min_distance):
    """Prediction of every link, in place: ``x = F x``, ``P = F P F' + Q`` with
    ``F = [[1, a, 0, 0], [0, b, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]`` (:func:`transition`)."""
    for k in range(x.shape[0]):
        x[k, 0] = max(x[k, 0] + a * x[k, 1], min_distance)
        x[k, 1] *= b
        # F P: row 0 += a * row 1, row 1 *= b; then (F P) F' the same on the columns
        for j in range(4):
            P[k, 0, j] += a * P[k, 1, j]
            P[k, 1, j] *= b
        for i in range(4):
            P[k, i, 0] += a * P[k, i, 1]
            P[k, i, 1] *= b
        for i in range(4):
            for j in range(4):
                P[k, i, j] += Q[i, j]


class LinkFilters:
    """The ranging EKFs of one robot: one per team mate.

    Parameters
    ----------
    n_links : int
        Number of links (team mates).
    config : RangingConfig
        Filter tuning.
    bias_m : ndarray of shape (n_links,), optional
        Each link's ToF bias ``b`` [m] (default ``config.tof_bias_m`` for every link): with
        calibrated per-robot offsets, ``tof_bias_m + o_self + o_mate``.

    Attributes
    ----------
    x : ndarray of shape (n_links, 4)
        States ``[d, d_dot, rho0, alpha]``.
    P : ndarray of shape (n_links, 4, 4)
        Covariances.
    initialised : ndarray of shape (n_links,), bool
        A link is initialised by its first ToF measurement; until then it reports no distance.
    """

    def __init__(
        self, n_links: int, config: RangingConfig, bias_m: NDArray[np.float64] | None = None
    ) -> None:
        self.config = config
        self.bias_m = np.full(n_links, config.tof_bias_m) if bias_m is None else np.array(bias_m)
        if self.bias_m.shape != (n_links,) or not np.all(np.isfinite(self.bias_m)):
            raise ValueError(f"bias_m must be {n_links} finite numbers, got {bias_m}")
        self.x = np.zeros((n_links, 4))
        self.P = np.zeros((n_links, 4, 4))
        self.initialised = np.zeros(n_links, dtype=bool)
        self.t: float | None = None
        self.rejected = 0
        self._cached_dt: float | None = None
        self._Q = np.zeros((4, 4))
        self._F = (0.0, 1.0)
        self._gate = 0.0 if config.gate_chi2 is None else float(config.gate_chi2)
        self.noise_scale = 1.0
        """``lambda`` of :attr:`RangingConfig.noise_scale_window` (1 without it)."""
        window = config.noise_scale_window
        self._unit_nis = np.zeros(window or 0)
        """The last ToF innovations' ``y^2 / S_1``, a ring."""
        self._nis_count = 0
        self._rssi_var = config.rssi_total_var_dbm2

    def predict(self, t: float) -> None:
        """Predict every initialised link to time ``t`` [s]."""
        if self.t is None:
            self.t = t
            return
        dt = t - self.t
        if dt < 0:
            raise ValueError(f"cannot predict backwards in time: from {self.t} s to {t} s")
        self.t = t
        if dt == 0 or not self.initialised.any():
            return
        if dt != self._cached_dt:
            self._Q = process_noise(dt, self.config)
            self._F = transition(dt, self.config)
            self._cached_dt = dt
        a, b = self._F
        Q = self._Q if self.noise_scale == 1.0 else self._Q * self.noise_scale
        _predict_links_kernel(self.x, self.P, a, b, Q, self.config.min_distance_m)

    def update_tof(self, link: int, tof_m: float) -> bool:
        """Apply a ToF measurement ``z = d + b + v`` [m] to ``link``; initialises it the first time.

        Returns
        -------
        bool
            Whether the measurement was used.
        """
        c = self.config
        bias = float(self.bias_m[link])
        if not self.initialised[link]:
            self.x[link] = (
                max(tof_m - bias, c.min_distance_m),
                0.0,
                c.prior_rho0_dbm,
                c.prior_alpha,
            )
            self.P[link] = np.diag(
                [c.tof_var_m2, c.prior_rate_var_m2_s2, c.prior_rho0_var_dbm2, c.prior_alpha_var]
            )
            self.initialised[link] = True
            return True
        var = c.tof_var_m2 * self.noise_scale
        if self._unit_nis.size:
            self._fit_noise_scale(tof_m - (self.x[link, 0] + bias), self.P[link, 0, 0] + var)
            var = c.tof_var_m2 * self.noise_scale
        used = _tof_update_kernel(
            self.x[link],
            self.P[link],
            tof_m,
            bias,
            var,
            self._gate,
            c.min_distance_m,
        )
        self.rejected += not used
        return used

    def _fit_noise_scale(self, y: float, S: float) -> None:
        """Take the innovation ``y`` [m] of variance ``S`` [m^2] into ``lambda``."""
        ring = self._unit_nis
        ring[self._nis_count % ring.size] = y * y * self.noise_scale / S
        self._nis_count += 1
        if self._nis_count >= 10:
            low, high = self.config.noise_scale_bounds
            median = float(np.median(ring[: min(self._nis_count, ring.size)]))
            self.noise_scale = min(max(median / _CHI2_1_MEDIAN, low), high)

    def update_rssi(self, link: int, rssi_dbm: float) -> bool:
        """Apply an RSSI reading [dBm] to ``link`` in the RSSI domain.

        Skipped (returns False) while the link is not initialised and for saturated readings;
        with ``rssi_censor_margin_db`` set, also whenever the predicted RSSI lies within that
        margin of a saturation limit (see :class:`RangingConfig`).
        """
        c = self.config
        low, high = c.rssi_saturation_dbm
        if not self.initialised[link] or rssi_dbm <= low or rssi_dbm >= high:
            return False
        margin = c.rssi_censor_margin_db
        if margin is not None:
            x = self.x[link]
            predicted = x[2] - 10.0 * x[3] * math.log10(x[0])
            if predicted >= high - margin or predicted <= low + margin:
                return False
        used = _rssi_update_kernel(
            self.x[link], self.P[link], rssi_dbm, self._rssi_var, self._gate, c.min_distance_m
        )
        self.rejected += not used
        return used

    def write_row(
        self, d_row: NDArray[np.float64], var_row: NDArray[np.float64], skip: int
    ) -> None:
        """Write the distances and variances into a team row, leaving out position ``skip``.

        Link ``k`` goes to row entry ``k`` if ``k < skip``, else ``k + 1`` (the row has one more
        entry, self's, at ``skip``, which is set to zero).
        """
        _write_row_kernel(self.x, self.P, self.initialised, skip, d_row, var_row)

    def distances(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distance estimates and their variances.

        Returns
        -------
        d_m : ndarray of shape (n_links,)
            ``x[0]`` of each link [m]; 0 for links not initialised.
        var_m2 : ndarray of shape (n_links,)
            ``P[0, 0]`` of each link [m^2]; ``+inf`` for links not initialised.
        """
        n = self.x.shape[0]
        d, var = np.empty(n + 1), np.empty(n + 1)
        self.write_row(d, var, skip=n)  # the same rule as the broadcast row
        return d[:n], var[:n]
