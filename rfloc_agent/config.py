"""Configuration of the agent core: ranging EKF tuning and estimator profile.

All values are plain numbers in SI units (metres, seconds, dBm); units are in the field names or
docstrings. A config is immutable; build a new one with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

PROFILES = ("paper",)
"""Estimator profiles this version implements. ``paper`` is the paper's method exactly."""

EMULATED_TOF_BIAS_M = 0.3842 * math.sqrt(0.4)
"""ToF bias of the emulated radio [m]: ``E[a_d] * sigma_d`` from Eq. 20 (about 0.243 m)."""


@dataclass(frozen=True)
class RangingConfig:
    """Tuning of the per-link ranging EKF (DESIGN 4.1).

    State ``x = [d, d_dot, rho0, alpha]``: distance [m], its rate [m/s], the link's path-loss
    intercept at 1 m [dBm] and its path-loss exponent [-].
    """

    accel_noise_m2_s3: float = 0.5
    """White-acceleration spectral density ``q_a`` of the distance [m^2/s^3]."""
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
        if self.gate_chi2 is not None and not self.gate_chi2 > 0:
            raise ValueError(f"RangingConfig.gate_chi2 must be > 0 or None, got {self.gate_chi2}")

    @property
    def rssi_total_var_dbm2(self) -> float:
        """RSSI measurement variance including quantisation: ``sigma_rho^2 + step^2/12``."""
        return self.rssi_var_dbm2 + self.rssi_step_dbm**2 / 12.0


@dataclass(frozen=True)
class AgentConfig:
    """Configuration of one agent's estimator.

    Parameters
    ----------
    profile : str
        Estimator profile, one of :data:`PROFILES`.
    mc_draws : int
        Number ``q`` of Monte-Carlo MDS runs for the measurement covariance (Eq. 16-17).
    min_robots : int
        Fewest robots (self included) an estimate is made for.
    ranging : RangingConfig
        Per-link EKF tuning.
    """

    profile: str = "paper"
    mc_draws: int = 10
    min_robots: int = 3
    ranging: RangingConfig = field(default_factory=RangingConfig)

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}; expected one of {PROFILES}")
        if self.mc_draws < 2:
            raise ValueError(f"mc_draws must be >= 2 to estimate a covariance, got {self.mc_draws}")
        if self.min_robots < 3:
            raise ValueError(f"min_robots must be >= 3 for 2-D positions, got {self.min_robots}")
