"""Named scenarios: which trajectories a simulation or emulation runs (docs/design.md §5, issue 2).

* ``paper``: the paper's setup, 5 robots in the 28 m x 14 m CyberRescue 2009 arenas. Run ``r``
  uses arena ``ARENA_NAMES[r % 3]`` and seed ``seed + r`` for its generated paths, channel and
  Monte-Carlo draws; the default 9 runs are the 3 arenas x 3 seeds, 300 s each.
* ``mrclam6``: the real ground truth of MR.CLAM dataset 6 (5 robots, 771.85 s; Leung et al.,
  IJRR 2011), shipped in ``radio_emulator/world/data``; run ``r`` uses seed ``seed + r``.
* ``trajectory``: any CSV ``t,robot,x,y`` given by path; run ``r`` uses seed ``seed + r``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from radio_emulator.world.arena import (
    ARENA_NAMES,
    MotionConfig,
    cyberrescue_arena,
    generate_trajectory,
)
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import Trajectory, load_csv
from rfloc_agent.wire.tdma import SLOT_S

SCENARIOS = ("paper", "mrclam6", "trajectory")


@dataclass(frozen=True)
class ScenarioDefaults:
    runs: int
    duration_s: float | None
    """None: the whole trajectory."""


DEFAULTS = {
    "paper": ScenarioDefaults(runs=9, duration_s=300.0),
    "mrclam6": ScenarioDefaults(runs=1, duration_s=None),
    "trajectory": ScenarioDefaults(runs=1, duration_s=None),
}

MRCLAM6_CITATION = (
    "K. Y. K. Leung, Y. Halpern, T. D. Barfoot, H. H. T. Liu, 'The UTIAS Multi-Robot Cooperative "
    "Localization and Mapping Dataset', IJRR 30(8):969-974, 2011, doi:10.1177/0278364911398404"
)


def mrclam6() -> Trajectory:
    """The shipped MR.CLAM dataset 6 ground truth (see ``data/SOURCES.md``)."""
    with resources.as_file(
        resources.files("radio_emulator.world") / "data" / "MRCLAM_Dataset6.csv"
    ) as p:
        return load_csv(p)


def build_runs(
    scenario: str,
    runs: int | None = None,
    duration_s: float | None = None,
    seed: int = 0,
    trajectory_path: str | Path | None = None,
    robots: int = 5,
    motion: MotionConfig | None = None,
    slot_s: float = SLOT_S,
) -> list[RunSpec]:
    """The runs of a scenario.

    Parameters
    ----------
    scenario : str
        One of :data:`SCENARIOS`.
    runs : int, optional
        Number of runs (scenario default if None).
    duration_s : float, optional
        Simulated time per run [s] (scenario default if None; never beyond the trajectory).
    seed : int
        Base seed; run ``r`` uses ``seed + r``.
    trajectory_path : path, optional
        CSV for the ``trajectory`` scenario.
    robots : int
        Team size of generated trajectories (``paper`` only).
    motion : MotionConfig, optional
        Motion of generated robots.
    slot_s : float
        TDMA slot of every run [s].
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {SCENARIOS}")
    defaults = DEFAULTS[scenario]
    runs = defaults.runs if runs is None else runs
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    duration = defaults.duration_s if duration_s is None else duration_s
    if duration is not None and not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration}")
    specs = []
    if scenario == "paper":
        assert duration is not None
        for r in range(runs):
            arena = cyberrescue_arena(ARENA_NAMES[r % len(ARENA_NAMES)])
            traj = generate_trajectory(arena, robots, duration, seed + r, motion)
            label = f"{arena.name} seed {seed + r}"
            specs.append(RunSpec(traj, seed + r, duration, label, slot_s))
        return specs
    if scenario == "mrclam6":
        traj = mrclam6()
    else:
        if trajectory_path is None:
            raise ValueError("the 'trajectory' scenario needs a trajectory CSV path")
        traj = load_csv(trajectory_path)
    length = traj.duration_s
    duration = length if duration is None else min(duration, length)
    name = Path(traj.source).stem
    return [
        RunSpec(traj, seed + r, duration, f"{name} seed {seed + r}", slot_s) for r in range(runs)
    ]
