"""The emulated radio channel (Eq. 18-20) with keyed randomness (docs/design.md §5).

* RSSI (Eq. 18-19): ``rho(d) = rho0 - 10 alpha log10(d)`` plus ``a_rho sigma_rho``,
  ``a_rho ~ N(0, 1)``, quantised to 2 dB and clipped to ``[-97, -35]`` dBm:
  ``rho_bar = -2 round(clip(-(rho + a_rho sigma_rho + 35) / 2, 0, 31)) - 35``.
* ToF (Eq. 20): ``d_bar = d + a_d sigma_d``, ``a_d ~ N(0.3842, 1)``, ``sigma_d^2 = 0.4``.
* Delivery: each broadcast to each receiver, and each ranging exchange, independently with
  probability ``delivery`` (0.94).

Every draw is keyed by ``(seed, slot, src, dst, kind)``
(:mod:`rfloc_agent.estimator.keyed_random`), so the
outcome does not depend on message order or on which process draws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rfloc_agent.estimator import keyed_random
from rfloc_agent.estimator.keyed_random import DrawKind


@dataclass(frozen=True)
class ChannelConfig:
    """Parameters of the emulated radio; defaults are the paper's (section 4.1)."""

    rssi_var_dbm2: float = 20.0
    """``sigma_rho^2`` [dBm^2]."""
    rho0_dbm: float = -39.6955
    """Path-loss intercept at 1 m [dBm]."""
    alpha: float = 1.1558
    """Path-loss exponent [-]."""
    rssi_step_dbm: float = 2.0
    """Quantisation step [dB]."""
    rssi_limits_dbm: tuple[float, float] = (-97.0, -35.0)
    """Clipping range [dBm]."""
    tof_var_m2: float = 0.4
    """``sigma_d^2`` [m^2]."""
    tof_error_mean: float = 0.3842
    """Mean of ``a_d`` [-] (in units of ``sigma_d``)."""
    delivery: float = 0.94
    """Probability that a frame or ranging exchange gets through."""
    min_distance_m: float = 0.01
    """Distances are floored here before ``log10`` [m]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.delivery <= 1.0:
            raise ValueError(f"delivery must be in [0, 1], got {self.delivery}")
        if not self.rssi_var_dbm2 >= 0 or not self.tof_var_m2 >= 0:
            raise ValueError("variances must be >= 0")
        lo, hi = self.rssi_limits_dbm
        if not (lo < hi and self.rssi_step_dbm > 0):
            raise ValueError(f"bad RSSI limits {self.rssi_limits_dbm} or step {self.rssi_step_dbm}")

    @property
    def tof_bias_m(self) -> float:
        """Mean ToF error ``E[a_d] sigma_d`` [m] (0.243 m for the paper's values)."""
        return self.tof_error_mean * math.sqrt(self.tof_var_m2)


def quantise_rssi(rssi_dbm: float, config: ChannelConfig) -> float:
    """Quantise and clip an RSSI value as the radio reports it (Eq. 18) [dBm].

    With the paper's values: ``-2 round(clip(-(rho + 35) / 2, 0, 31)) - 35``; ``round`` takes
    halves away from zero (MATLAB's rule).
    """
    lo, hi = config.rssi_limits_dbm
    step = config.rssi_step_dbm
    levels = round((hi - lo) / step)
    u = min(max(-(rssi_dbm - hi) / step, 0.0), float(levels))
    return -step * math.floor(u + 0.5) + hi


class Channel:
    """Keyed draws of the emulated radio.

    Parameters
    ----------
    config : ChannelConfig
    seed : int
        Run seed; the first element of every key.
    """

    def __init__(self, config: ChannelConfig | None = None, seed: int = 0) -> None:
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.config = config or ChannelConfig()
        self.seed = int(seed)
        self._sigma_rho = math.sqrt(self.config.rssi_var_dbm2)
        self._sigma_d = math.sqrt(self.config.tof_var_m2)

    def mean_rssi_dbm(self, d_m: float) -> float:
        """``rho(d)`` of Eq. 19 [dBm]."""
        c = self.config
        return c.rho0_dbm - 10.0 * c.alpha * math.log10(max(d_m, c.min_distance_m))

    def rssi_dbm(self, slot: int, src: int, dst: int, d_m: float, kind: DrawKind) -> float:
        """The RSSI [dBm] that ``dst`` measures of a frame from ``src`` at distance ``d_m``."""
        a = keyed_random.normal(self.seed, slot, src, dst, kind)
        return quantise_rssi(self.mean_rssi_dbm(d_m) + a * self._sigma_rho, self.config)

    def tof_m(self, slot: int, src: int, dst: int, d_m: float) -> float:
        """Measured time-of-flight distance (Eq. 20) [m]."""
        a = self.config.tof_error_mean + keyed_random.normal(
            self.seed, slot, src, dst, DrawKind.RANGING_TOF
        )
        return d_m + a * self._sigma_d

    def delivered(self, slot: int, src: int, dst: int, kind: DrawKind) -> bool:
        """Whether a frame or an exchange gets through (``kind``: which delivery draw)."""
        return keyed_random.uniform(self.seed, slot, src, dst, kind) < self.config.delivery

    def broadcast(self, slot: int, src: int, dst: int, d_m: float) -> float | None:
        """RSSI [dBm] of ``src``'s broadcast at receiver ``dst``, or None if the frame is lost."""
        if not self.delivered(slot, src, dst, DrawKind.BROADCAST_DELIVERY):
            return None
        return self.rssi_dbm(slot, src, dst, d_m, DrawKind.BROADCAST_RSSI)

    def ranging(self, slot: int, src: int, dst: int, d_m: float) -> tuple[float, float] | None:
        """``(tof_m, rssi_dbm)`` of ``src`` ranging ``dst``, or None if the exchange is lost."""
        if not self.delivered(slot, src, dst, DrawKind.RANGING_DELIVERY):
            return None
        return (
            self.tof_m(slot, src, dst, d_m),
            self.rssi_dbm(slot, src, dst, d_m, DrawKind.RANGING_RSSI),
        )


def warm_up_draws() -> None:
    """Make one ranging draw, so that this process has loaded (or, in a fresh checkout,
    compiled) the channel's keyed-draw kernels before it must answer within a slot. The draws
    are keyed, so this changes no other draw."""
    Channel(None, seed=0).ranging(0, 1, 2, 1.0)
