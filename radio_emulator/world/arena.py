"""CyberRescue 2009 arenas and a seeded generator of robot paths inside them (docs/design.md §5).

The arenas are the official mazes of the CyberRescue@RTSS2009 competition, from the CiberRato
simulator (github.com/nunolau/ciberRatoTools, Labs/CyberRescue2009/, University of Aveiro); see
``data/SOURCES.md``. ``*_Lab.xml`` gives the 28 m x 14 m arena and its walls (polygons),
``*_Grid.xml`` the 5 start positions.

Generated paths: each robot starts at its start position and repeatedly drives a straight
segment to a random waypoint in free space at a speed drawn uniformly from a range, the segment
keeping at least a clearance from every wall, then may pause. Robots ignore each other (the paper
ignores walls and bodies for radio propagation too).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radio_emulator.world.trajectory import Trajectory

ARENA_NAMES = ("1", "2", "F")
"""The three CyberRescue 2009 labs: rounds 1 and 2 and the final."""


class ArenaError(ValueError):
    """An arena file is invalid; the message names the file and element."""


@dataclass(frozen=True, eq=False)
class Arena:
    """A rectangular arena ``[0, width] x [0, height]`` [m] with polygonal walls.

    Attributes
    ----------
    name : str
    width_m, height_m : float
    walls : tuple of ndarray of shape (k, 2)
        Closed polygons [m].
    starts_m : ndarray of shape (s, 2)
        Start positions [m], in grid order.
    """

    name: str
    width_m: float
    height_m: float
    walls: tuple[NDArray[np.float64], ...]
    starts_m: NDArray[np.float64]

    @property
    def edges(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """All wall edges as start and end points, each of shape (e, 2)."""
        a = [w for w in self.walls]
        starts = np.concatenate(a)
        ends = np.concatenate([np.roll(w, -1, axis=0) for w in a])
        return starts, ends

    def inside_wall(self, p: NDArray[np.float64]) -> bool:
        """Whether point ``p`` lies inside any wall polygon (even-odd rule)."""
        x, y = p
        for poly in self.walls:
            xs, ys = poly[:, 0], poly[:, 1]
            xe, ye = np.roll(xs, -1), np.roll(ys, -1)
            crosses = ((ys > y) != (ye > y)) & (
                x < (xe - xs) * (y - ys) / np.where(ye == ys, 1.0, ye - ys) + xs
            )
            if crosses.sum() % 2 == 1:
                return True
        return False

    def clearance(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
        """Smallest distance from segment ``a-b`` to any wall edge or the arena border [m]."""
        c, d = self.edges
        wall = float(np.min(_segment_distances(a, b, c, d)))
        border = min(
            a[0],
            b[0],
            a[1],
            b[1],
            self.width_m - a[0],
            self.width_m - b[0],
            self.height_m - a[1],
            self.height_m - b[1],
        )
        return min(wall, float(border))

    def free(self, p: NDArray[np.float64], margin: float) -> bool:
        """Whether a disc of radius ``margin`` at ``p`` is inside the arena and off the walls."""
        return not self.inside_wall(p) and self.clearance(p, p) >= margin


def _point_segment(p: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """Distances from points ``p`` (e, 2) to segments ``a-b`` (e, 2)."""
    ab = b - a
    denom = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)
    return np.hypot(*(a + t[:, None] * ab - p).T)


def _segment_distances(a: NDArray, b: NDArray, c: NDArray, d: NDArray) -> NDArray:
    """Distances between the segment ``a-b`` and each segment ``c_i-d_i`` (0 where they cross)."""
    e = c.shape[0]
    A, B = np.broadcast_to(a, (e, 2)), np.broadcast_to(b, (e, 2))

    def cross(u: NDArray, v: NDArray) -> NDArray:
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    d1, d2 = cross(B - A, c - A), cross(B - A, d - A)
    d3, d4 = cross(d - c, A - c), cross(d - c, B - c)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    dist = np.minimum.reduce(
        [
            _point_segment(A, c, d),
            _point_segment(B, c, d),
            _point_segment(c, A, B),
            _point_segment(d, A, B),
        ]
    )
    return np.where(crossing, 0.0, dist)


def _float_attr(elem: ET.Element, name: str, where: str) -> float:
    value = elem.get(name)
    if value is None:
        raise ArenaError(f"{where}: <{elem.tag}> has no attribute {name!r}")
    try:
        return float(value)
    except ValueError:
        raise ArenaError(
            f"{where}: <{elem.tag}> attribute {name!r} is not a number: {value!r}"
        ) from None


def load_arena(lab_xml: str | Path, grid_xml: str | Path, name: str = "") -> Arena:
    """Read a CiberRato lab (walls, size) and grid (start positions) pair of XML files."""
    try:
        lab = ET.parse(lab_xml).getroot()
        grid = ET.parse(grid_xml).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ArenaError(f"cannot read arena {lab_xml} / {grid_xml}: {exc}") from exc
    width = _float_attr(lab, "Width", str(lab_xml))
    height = _float_attr(lab, "Height", str(lab_xml))
    walls = []
    for k, wall in enumerate(lab.iter("Wall")):
        corners = [
            (
                _float_attr(c, "X", f"{lab_xml}: Wall {k}"),
                _float_attr(c, "Y", f"{lab_xml}: Wall {k}"),
            )
            for c in wall.iter("Corner")
        ]
        if len(corners) < 3:
            raise ArenaError(f"{lab_xml}: Wall {k} has {len(corners)} corners, need >= 3")
        walls.append(np.array(corners))
    starts = np.array(
        [
            (_float_attr(p, "X", str(grid_xml)), _float_attr(p, "Y", str(grid_xml)))
            for p in grid.iter("Position")
        ]
    )
    if starts.shape[0] == 0:
        raise ArenaError(f"{grid_xml}: no <Position> elements")
    return Arena(name or Path(lab_xml).stem, width, height, tuple(walls), starts)


def cyberrescue_arena(name: str) -> Arena:
    """One of the shipped CyberRescue 2009 arenas, by name ``"1"``, ``"2"`` or ``"F"``."""
    if name not in ARENA_NAMES:
        raise ValueError(f"unknown arena {name!r}; expected one of {ARENA_NAMES}")
    data = resources.files("radio_emulator.world") / "data"
    with (
        resources.as_file(data / f"CyberRescue09_{name}_Lab.xml") as lab,
        resources.as_file(data / f"CyberRescue09_{name}_Grid.xml") as grid,
    ):
        return load_arena(lab, grid, name=f"CyberRescue09_{name}")


@dataclass(frozen=True)
class MotionConfig:
    """Random-waypoint motion of generated robots."""

    speed_range_m_s: tuple[float, float] = (0.2, 1.0)
    """Speed of each segment, drawn uniformly [m/s]."""
    pause_probability: float = 0.3
    """Probability of a pause after reaching a waypoint."""
    pause_range_s: tuple[float, float] = (0.5, 4.0)
    """Pause length, drawn uniformly [s]."""
    clearance_m: float = 0.5
    """Least distance of a robot's centre from walls and the border (CiberRato robot radius) [m]."""
    max_leg_m: float = 15.0
    """Longest straight leg [m]."""

    def __post_init__(self) -> None:
        lo, hi = self.speed_range_m_s
        if not 0 < lo <= hi:
            raise ValueError(
                f"speed_range_m_s must satisfy 0 < low <= high, got {self.speed_range_m_s}"
            )
        if not 0 <= self.pause_probability <= 1:
            raise ValueError(f"pause_probability must be in [0, 1], got {self.pause_probability}")
        plo, phi = self.pause_range_s
        if not 0 <= plo <= phi:
            raise ValueError(
                f"pause_range_s must satisfy 0 <= low <= high, got {self.pause_range_s}"
            )
        if not self.clearance_m >= 0 or not self.max_leg_m > 0:
            raise ValueError("clearance_m must be >= 0 and max_leg_m > 0")


def _random_free_point(arena: Arena, rng: np.random.Generator, margin: float) -> NDArray:
    for _ in range(10_000):
        p = rng.uniform([margin, margin], [arena.width_m - margin, arena.height_m - margin])
        if arena.free(p, margin):
            return p
    raise ArenaError(f"{arena.name}: no free space found for clearance {margin} m")


def _robot_path(
    arena: Arena, start: NDArray, duration_s: float, rng: np.random.Generator, motion: MotionConfig
) -> tuple[NDArray, NDArray]:
    """Knot times (k,) and positions (k, 2) of one robot's piecewise-linear path."""
    times, points = [0.0], [np.asarray(start, dtype=float)]
    t, p = 0.0, points[0]
    margin = motion.clearance_m
    while t < duration_s:
        for attempt in range(200):
            reach = motion.max_leg_m * (0.97**attempt)
            w = p + rng.uniform(-reach, reach, size=2)
            if (
                margin <= w[0] <= arena.width_m - margin
                and margin <= w[1] <= arena.height_m - margin
                and arena.free(w, margin)
                and arena.clearance(p, w) >= margin
            ):
                break
        else:
            w = p  # boxed in: stay put for a moment
        speed = rng.uniform(*motion.speed_range_m_s)
        length = float(np.hypot(*(w - p)))
        t += max(length / speed, 0.05)
        times.append(t)
        points.append(w)
        p = w
        if rng.uniform() < motion.pause_probability:
            t += rng.uniform(*motion.pause_range_s)
            times.append(t)
            points.append(p)
    return np.array(times), np.array(points)


def generate_trajectory(
    arena: Arena,
    n_robots: int,
    duration_s: float,
    seed: int,
    motion: MotionConfig | None = None,
    sample_s: float = 0.05,
) -> Trajectory:
    """Seeded paths of ``n_robots`` robots in ``arena``, sampled every ``sample_s`` seconds.

    Robots ``1..n`` start at the arena's start positions in grid order; robots beyond the grid's
    size start at random free points. Each robot's path depends only on ``(seed, robot id)``.

    Returns
    -------
    Trajectory
        Ids ``1..n_robots``, times ``0, sample_s, ...`` up to ``duration_s``.
    """
    motion = motion or MotionConfig()
    if n_robots < 2:
        raise ValueError(f"n_robots must be >= 2, got {n_robots}")
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    grid = np.arange(0.0, duration_s + 0.5 * sample_s, sample_s)
    xy = np.empty((grid.size, n_robots, 2))
    for k in range(n_robots):
        rng = np.random.default_rng([seed, k + 1])
        if k < arena.starts_m.shape[0]:
            start = arena.starts_m[k]
        else:
            start = _random_free_point(arena, rng, motion.clearance_m)
        times, points = _robot_path(arena, start, duration_s, rng, motion)
        xy[:, k, 0] = np.interp(grid, times, points[:, 0])
        xy[:, k, 1] = np.interp(grid, times, points[:, 1])
    return Trajectory(
        tuple(range(1, n_robots + 1)),
        grid,
        xy,
        source=f"generated: {arena.name}, {n_robots} robots, seed {seed}",
    )
