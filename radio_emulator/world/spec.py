"""What to run: a trajectory, its seed, its duration, the TDMA slot and, for a run on a real
radio's data, its measured ranges (:class:`RunSpec`)."""

from __future__ import annotations

from dataclasses import dataclass

from radio_emulator.world.ranges import DEFAULT_TOLERANCE_S, MeasuredRanges
from radio_emulator.world.trajectory import Trajectory
from rfloc_agent.wire.tdma import SLOT_S


@dataclass(frozen=True)
class RunSpec:
    """One run: a trajectory, its seed, its duration and the TDMA slot length.

    Attributes
    ----------
    trajectory : Trajectory
        Ground truth; its ids are the team.
    seed : int
        Seed of the channel and of every agent's keyed draws.
    duration_s : float
        Virtual time to run [s].
    label : str
        A name for tables and figures.
    slot_s : float
        TDMA slot [s]; the one place a run's slot length is set.
    ranges : MeasuredRanges or None
        A real radio's recorded exchanges, on the trajectory's time base: the medium answers
        every ranging query from them (``docs/design.md`` §5.1). None: the channel model
        (Eq. 18-20) draws them.
    range_tolerance_s : float
        Farthest a recorded exchange may be from the query it answers [s].
    """

    trajectory: Trajectory
    seed: int
    duration_s: float
    label: str = ""
    slot_s: float = SLOT_S
    ranges: MeasuredRanges | None = None
    range_tolerance_s: float = DEFAULT_TOLERANCE_S

    def __post_init__(self) -> None:
        if not self.slot_s > 0:
            raise ValueError(f"slot_s must be > 0, got {self.slot_s}")
        if not self.range_tolerance_s >= 0:
            raise ValueError(f"range_tolerance_s must be >= 0, got {self.range_tolerance_s}")

    @property
    def measurements(self) -> str:
        """What the run's radio measures: ``"ToF + RSSI"`` (the channel model), or the
        measured ranges' ``"ToF"`` or ``"ToF + RSSI"`` (recorded)."""
        if self.ranges is None:
            return "ToF + RSSI (channel model, Eq. 18-20)"
        return f"{self.ranges.measurements} (recorded: {self.ranges.source})"

    @property
    def slots(self) -> int:
        """Number of slots of the run: ``round(duration_s / slot_s)``."""
        return round(self.duration_s / self.slot_s)
