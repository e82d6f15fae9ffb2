"""What to run: a trajectory, its seed, its duration and the TDMA slot (:class:`RunSpec`)."""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    trajectory: Trajectory
    seed: int
    duration_s: float
    label: str = ""
    slot_s: float = SLOT_S

    def __post_init__(self) -> None:
        if not self.slot_s > 0:
            raise ValueError(f"slot_s must be > 0, got {self.slot_s}")

    @property
    def slots(self) -> int:
        """Number of slots of the run: ``round(duration_s / slot_s)``."""
        return round(self.duration_s / self.slot_s)
