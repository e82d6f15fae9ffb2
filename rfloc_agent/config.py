"""Configuration of the agent core: ranging EKF tuning and estimator profile.

All values are plain numbers in SI units (metres, seconds, dBm); units are in the field names or
docstrings. A config is immutable; build a new one with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rfloc_agent.profiles import DEFAULT_PROFILE, profile_class
from rfloc_agent.smacof import DEFAULT_MAX_ITERATIONS, DEFAULT_TOLERANCE
from rfloc_agent.tdma import RANGING_SCHEDULES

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
        for name in ("rate_time_constant_s", "gate_chi2"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"RangingConfig.{name} must be > 0 or None, got {value}")

    @classmethod
    def for_profile(cls, profile: str, **overrides) -> RangingConfig:
        """The ranging defaults of ``profile`` (its ``ranging_defaults``) with ``overrides``."""
        return cls(**{**profile_class(profile).ranging_defaults, **overrides})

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
        Estimator profile, one of :data:`rfloc_agent.profiles.PROFILES`.
    mc_draws : int
        Number ``q`` of Monte-Carlo MDS runs for the measurement covariance (Eq. 16-17).
    min_robots : int
        Fewest robots (self included) an estimate is made for.
    ranging : RangingConfig, optional
        Per-link EKF tuning; default :meth:`RangingConfig.for_profile` of ``profile``.
    ranging_schedule : str, optional
        Whom the robot ranges in its slot, one of :data:`rfloc_agent.tdma.RANGING_SCHEDULES`;
        default the profile's (``paper``: ``round-robin``; ``improved``: ``auto``, round robin
        in teams of fewer than 10 robots and ``neediest`` from 10 on, ``docs/design.md`` §10).
    stale_speed_m_s : float or None
        ``improved``: RMS relative speed of two robots [m/s]; a row received ``a`` seconds
        ago has its variances grown by ``(speed a)^2``, and a robot not measured for ``a``
        seconds its position variance by the same. None: estimated every slot from the
        robot's own links, ``sqrt(mean(d_dot^2 + min(var(d_dot), stale_rate_var_cap_m2_s2)))``,
        at least ``stale_speed_floor_m_s``.
    stale_rate_var_cap_m2_s2 : float
        Most of a link's rate variance that the estimated speed counts [m^2/s^2]: beyond it,
        the variance is the link model's bound for a link long without ToF, not the team's
        speed (``docs/design.md`` §10).
    stale_speed_floor_m_s : float
        Least estimated relative speed [m/s].
    smacof_max_iterations, smacof_tolerance : int, float
        ``improved``: weighted-SMACOF stopping rule.
    prior_sd_fraction : float
        ``improved``: standard deviation of the weak prior on each position that gives
        directions the links do not see (collinear or coincident robots) a finite variance, as
        a fraction of the RMS distance of the slot's links: a formation's own size sets how far
        off such a direction can be (a fixed prior in metres is too tight for a large team and
        too loose for a small one).
    fold_prior : float
        ``improved``: prior weight of a folded alternative solution (a robot reflected across
        the line through two others) against the chosen one; its likelihood ratio
        ``exp(-stress excess / 2)`` multiplies it. Chosen by measurement (README).
    """

    profile: str = DEFAULT_PROFILE
    mc_draws: int = 10
    min_robots: int = 3
    ranging: RangingConfig = None  # type: ignore[assignment]  # set in __post_init__
    ranging_schedule: str = None  # type: ignore[assignment]  # set in __post_init__
    stale_speed_m_s: float | None = None
    stale_speed_floor_m_s: float = 0.05
    stale_rate_var_cap_m2_s2: float = 1.0
    smacof_max_iterations: int = DEFAULT_MAX_ITERATIONS
    smacof_tolerance: float = DEFAULT_TOLERANCE
    prior_sd_fraction: float = 0.5
    fold_prior: float = 0.1

    def __post_init__(self) -> None:
        profile_class(self.profile)  # raises for an unknown name
        if self.ranging is None:
            object.__setattr__(self, "ranging", RangingConfig.for_profile(self.profile))
        if self.ranging_schedule is None:
            schedule = profile_class(self.profile).ranging_schedule
            object.__setattr__(self, "ranging_schedule", schedule)
        if self.ranging_schedule not in RANGING_SCHEDULES:
            raise ValueError(
                f"ranging_schedule must be one of {', '.join(RANGING_SCHEDULES)}, "
                f"got {self.ranging_schedule!r}"
            )
        if self.mc_draws < 2:
            raise ValueError(f"mc_draws must be >= 2 to estimate a covariance, got {self.mc_draws}")
        if self.stale_speed_m_s is not None and not self.stale_speed_m_s >= 0:
            raise ValueError(f"stale_speed_m_s must be >= 0 or None, got {self.stale_speed_m_s}")
        if not self.stale_rate_var_cap_m2_s2 >= 0:
            raise ValueError(
                f"stale_rate_var_cap_m2_s2 must be >= 0, got {self.stale_rate_var_cap_m2_s2}"
            )
        if not self.stale_speed_floor_m_s >= 0:
            raise ValueError(
                f"stale_speed_floor_m_s must be >= 0, got {self.stale_speed_floor_m_s}"
            )
        if not self.prior_sd_fraction > 0:
            raise ValueError(f"prior_sd_fraction must be > 0, got {self.prior_sd_fraction}")
        if self.smacof_max_iterations < 1 or not self.smacof_tolerance >= 0:
            raise ValueError("smacof_max_iterations must be >= 1 and smacof_tolerance >= 0")
        if self.min_robots < 3:
            raise ValueError(f"min_robots must be >= 3 for 2-D positions, got {self.min_robots}")
