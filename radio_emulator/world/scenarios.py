"""Named scenarios: which trajectories a simulation or emulation runs (docs/design.md §5, issue 2).

* ``paper``: the paper's setup, 5 robots in the 28 m x 14 m CyberRescue 2009 arenas. Run ``r``
  uses arena ``ARENA_NAMES[r % 3]`` and seed ``seed + r`` for its generated paths, channel and
  Monte-Carlo draws; the default 9 runs are the 3 arenas x 3 seeds, 300 s each.
* ``mrclam6``: the real ground truth of MR.CLAM dataset 6 (5 robots, 771.85 s; Leung et al.,
  IJRR 2011), shipped in ``radio_emulator/world/data``; run ``r`` uses seed ``seed + r``.
* ``tiers4``: real UWB ranges between 7 robots with motion-capture truth, test 3 of case 4 of
  the TIERS dataset (5 robots moving, 63.8 s; MIT licence), shipped in
  ``radio_emulator/world/data``: every ranging query takes a recorded exchange
  (``docs/design.md`` §5.1); run ``r`` uses seed ``seed + r`` for the frames and the draws.
* ``tiers4-static``: its test 1 (all 7 static, 34.2 s), the calibration session.
* ``trajectory``: any CSV ``t,robot,x,y`` given by path, with measured ranges if a range file
  is given too; run ``r`` uses seed ``seed + r``.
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
from radio_emulator.world.ranges import DEFAULT_TOLERANCE_S, MeasuredRanges, read_ranges
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import Trajectory, load_csv
from rfloc_agent.wire.tdma import SLOT_S

SCENARIOS = ("paper", "mrclam6", "tiers4", "tiers4-static", "trajectory")


@dataclass(frozen=True)
class ScenarioDefaults:
    runs: int
    duration_s: float | None
    """None: the whole trajectory."""


DEFAULTS = {
    "paper": ScenarioDefaults(runs=9, duration_s=300.0),
    "mrclam6": ScenarioDefaults(runs=1, duration_s=None),
    "tiers4": ScenarioDefaults(runs=1, duration_s=None),
    "tiers4-static": ScenarioDefaults(runs=1, duration_s=None),
    "trajectory": ScenarioDefaults(runs=1, duration_s=None),
}

MRCLAM6_CITATION = (
    "K. Y. K. Leung, Y. Halpern, T. D. Barfoot, H. H. T. Liu, 'The UTIAS Multi-Robot Cooperative "
    "Localization and Mapping Dataset', IJRR 30(8):969-974, 2011, doi:10.1177/0278364911398404"
)


TIERS_CITATION = (
    "TIERS UWB relative-localisation dataset, case 4 (University of Turku, MIT licence): "
    "github.com/TIERS/uwb-relative-localization-dataset, arXiv 2303.17207"
)

TIERS_TESTS = {"tiers4": 3, "tiers4-static": 1}
"""The TIERS case-4 test of each scenario."""


def _shipped(name: str) -> Path:
    """The path of a file shipped in ``radio_emulator/world/data``."""
    return Path(str(resources.files("radio_emulator.world") / "data" / name))


def mrclam6() -> Trajectory:
    """The shipped MR.CLAM dataset 6 ground truth (see ``data/SOURCES.md``)."""
    return load_csv(_shipped("MRCLAM_Dataset6.csv"))


def tiers4(test: int = 3) -> tuple[Trajectory, MeasuredRanges]:
    """The shipped TIERS case-4 test ``test`` (1 or 3): its motion-capture truth and its UWB
    ranges (see ``data/SOURCES.md``)."""
    truth = load_csv(_shipped(f"TIERS_case4_test{test}_groundtruth.csv"))
    return truth, load_ranges(_shipped(f"TIERS_case4_test{test}_ranges.csv"), truth)


def load_ranges(path: str | Path, truth: Trajectory) -> MeasuredRanges:
    """A range file read against ``truth``'s robots and time span
    (:func:`~radio_emulator.world.ranges.read_ranges`)."""
    return read_ranges(path, truth.ids, (float(truth.t_s[0]), float(truth.t_s[-1])))


def build_runs(
    scenario: str,
    runs: int | None = None,
    duration_s: float | None = None,
    seed: int = 0,
    trajectory_path: str | Path | None = None,
    robots: int = 5,
    motion: MotionConfig | None = None,
    slot_s: float = SLOT_S,
    ranges_path: str | Path | None = None,
    range_tolerance_s: float = DEFAULT_TOLERANCE_S,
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
    ranges_path : path, optional
        A range file (``t,i,j,range_m[,rssi_dbm]``) for the ``trajectory`` scenario: its
        ranging queries then take these recorded exchanges.
    range_tolerance_s : float
        Farthest a recorded exchange may be from the query it answers [s].

    Raises
    ------
    ValueError
        For a bad argument; :class:`~radio_emulator.world.trajectory.TrajectoryError` and
        :class:`~radio_emulator.world.ranges.RangeFileError` (both ValueErrors) for a bad file.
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
    if ranges_path is not None and scenario != "trajectory":
        raise ValueError(f"a range file goes with a trajectory file, not the {scenario!r} scenario")
    ranges = None
    if scenario == "mrclam6":
        traj = mrclam6()
    elif scenario in TIERS_TESTS:
        traj, ranges = tiers4(TIERS_TESTS[scenario])
    else:
        if trajectory_path is None:
            raise ValueError("the 'trajectory' scenario needs a trajectory CSV path")
        traj = load_csv(trajectory_path)
        if ranges_path is not None:
            ranges = load_ranges(ranges_path, traj)
    length = traj.duration_s
    duration = length if duration is None else min(duration, length)
    name = scenario if scenario in TIERS_TESTS else Path(traj.source).stem
    return [
        RunSpec(
            traj,
            seed + r,
            duration,
            f"{name} seed {seed + r}",
            slot_s,
            ranges=ranges,
            range_tolerance_s=range_tolerance_s,
        )
        for r in range(runs)
    ]
