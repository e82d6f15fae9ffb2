"""Ground-truth trajectories: CSV ``t,robot,x,y`` and interpolation to slot times
(docs/design.md §5)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np
from numpy.typing import NDArray


class TrajectoryError(ValueError):
    """A trajectory file or array is invalid; the message names the file, line and field."""


def field_number(
    path: Path,
    line: int,
    name: str,
    text: str | None,
    error: type[ValueError],
    integer: bool = False,
) -> float:
    """Field ``name`` of line ``line`` of a CSV file as a finite number (an integer if asked),
    or ``error`` with ``file:line: field 'name': reason``."""
    cell = (text or "").strip()
    try:
        value = int(cell) if integer else float(cell)
    except ValueError:
        kind = "an integer" if integer else "a number"
        raise error(f"{path}:{line}: field '{name}': not {kind}: {cell!r}") from None
    if not math.isfinite(value):
        raise error(f"{path}:{line}: field '{name}': not finite: {cell!r}")
    return float(value)


def open_data_file(path: Path, error: type[ValueError]) -> TextIO:
    """``path`` opened to be read as CSV, or ``error`` naming the file when it cannot be."""
    try:
        return path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot open: {exc.strerror}") from exc


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Planar ground truth of a team.

    Attributes
    ----------
    ids : tuple of int
        Robot ids, ascending.
    t_s : ndarray of shape (T,)
        Sample times [s], strictly increasing, common to all robots.
    xy_m : ndarray of shape (T, n, 2)
        World-frame positions [m].
    source : str
        Where it came from (file path or generator description).
    """

    ids: tuple[int, ...]
    t_s: NDArray[np.float64]
    xy_m: NDArray[np.float64]
    source: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        xy = np.asarray(self.xy_m, dtype=float)
        if t.ndim != 1 or t.size < 1:
            raise TrajectoryError(f"{self.source}: t_s must be a non-empty 1-D array")
        if xy.shape != (t.size, len(self.ids), 2):
            raise TrajectoryError(
                f"{self.source}: xy_m must have shape ({t.size}, {len(self.ids)}, 2), "
                f"got {xy.shape}"
            )
        if list(self.ids) != sorted(set(self.ids)):
            raise TrajectoryError(f"{self.source}: ids must be unique and ascending: {self.ids}")
        if t.size > 1 and not np.all(np.diff(t) > 0):
            raise TrajectoryError(f"{self.source}: times must be strictly increasing")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xy))):
            raise TrajectoryError(f"{self.source}: times and positions must be finite")
        t.setflags(write=False)
        xy.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "xy_m", xy)

    @property
    def duration_s(self) -> float:
        """Time span covered [s]."""
        return float(self.t_s[-1] - self.t_s[0])

    def positions_at(self, t: float) -> NDArray[np.float64]:
        """Positions at time ``t`` [s] after the first sample, linearly interpolated.

        Returns
        -------
        ndarray of shape (n, 2)
            World-frame positions [m]. Outside the covered span the end positions are held.
        """
        return self.sampled(np.array([t], dtype=float))[0]

    def at_slots(self, slots: int, slot_s: float) -> NDArray[np.float64]:
        """Positions at the slot times ``k * slot_s``, ``k = 0 .. slots - 1``, shape
        (slots, n, 2) [m]. The simulator and the emulator both take their truth from here."""
        return self.sampled(np.arange(slots) * slot_s)

    def sampled(self, times_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Positions at many times after the first sample, shape (len(times_s), n, 2) [m].

        Linear interpolation (``numpy.interp``) per robot and axis; the end positions are held
        outside the covered span.
        """
        tt = self.t_s[0] + np.asarray(times_s, dtype=float)
        out = np.empty((tt.size, len(self.ids), 2))
        for j in range(len(self.ids)):
            for axis in range(2):
                out[:, j, axis] = np.interp(tt, self.t_s, self.xy_m[:, j, axis])
        return out


def separation_m(positions: NDArray[np.float64], i: int, j: int) -> float:
    """Distance [m] between rows ``i`` and ``j`` of ``positions`` (n, 2) [m]: the true range of
    a link, which the simulator and the emulator both feed to the channel."""
    dx, dy = positions[j] - positions[i]
    return float(np.hypot(dx, dy))


def load_csv(path: str | Path) -> Trajectory:
    """Read a trajectory CSV with header ``t,robot,x,y`` (seconds, integer ids, metres).

    Each robot's samples must have strictly increasing times; robots may be sampled at different
    times, and are resampled by linear interpolation onto the union of all sample times within
    the span every robot covers.

    Raises
    ------
    TrajectoryError
        With ``file:line: field 'name': reason`` for the first bad entry.
    """
    path = Path(path)
    per_robot: dict[int, list[tuple[float, float, float]]] = {}
    with open_data_file(path, TrajectoryError) as handle:
        reader = csv.reader(handle)
        try:
            header = next(reader)
        except StopIteration:
            raise TrajectoryError(f"{path}:1: empty file, expected header 't,robot,x,y'") from None
        if [h.strip() for h in header] != ["t", "robot", "x", "y"]:
            raise TrajectoryError(
                f"{path}:1: header must be 't,robot,x,y', got {','.join(header)!r}"
            )
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != 4:
                raise TrajectoryError(f"{path}:{line}: expected 4 fields, got {len(row)}")
            values = [
                field_number(path, line, name, cell, TrajectoryError)
                for name, cell in zip(("t", "x", "y"), (row[0], row[2], row[3]), strict=True)
            ]
            robot = int(field_number(path, line, "robot", row[1], TrajectoryError, integer=True))
            if robot < 0:
                raise TrajectoryError(
                    f"{path}:{line}: field 'robot': ids must be >= 0, got {robot}"
                )
            samples = per_robot.setdefault(robot, [])
            if samples and values[0] <= samples[-1][0]:
                raise TrajectoryError(
                    f"{path}:{line}: field 't': time {values[0]} of robot {robot} does not "
                    f"increase (previous {samples[-1][0]})"
                )
            samples.append((values[0], values[1], values[2]))
    if len(per_robot) < 2:
        raise TrajectoryError(f"{path}: need at least 2 robots, found {len(per_robot)}")
    ids = tuple(sorted(per_robot))
    arrays = {rid: np.array(per_robot[rid]) for rid in ids}
    for rid, a in arrays.items():
        if a.shape[0] < 2:
            raise TrajectoryError(f"{path}: robot {rid} has fewer than 2 samples")
    start = max(a[0, 0] for a in arrays.values())
    end = min(a[-1, 0] for a in arrays.values())
    if not end > start:
        raise TrajectoryError(f"{path}: the robots' time spans do not overlap")
    grid = np.unique(np.concatenate([a[:, 0] for a in arrays.values()]))
    grid = grid[(grid >= start) & (grid <= end)]
    xy = np.empty((grid.size, len(ids), 2))
    for k, rid in enumerate(ids):
        a = arrays[rid]
        xy[:, k, 0] = np.interp(grid, a[:, 0], a[:, 1])
        xy[:, k, 1] = np.interp(grid, a[:, 0], a[:, 2])
    return Trajectory(ids, grid, xy, source=str(path))


def write_csv(trajectory: Trajectory, path: str | Path) -> None:
    """Write ``trajectory`` as CSV ``t,robot,x,y`` (times from 0, 1 mm resolution)."""
    path = Path(path)
    t0 = trajectory.t_s[0]
    with path.open("w", newline="", encoding="utf-8") as handle:
        handle.write("t,robot,x,y\n")
        for k, t in enumerate(trajectory.t_s):
            for j, rid in enumerate(trajectory.ids):
                x, y = trajectory.xy_m[k, j]
                handle.write(f"{t - t0:.3f},{rid},{x:.3f},{y:.3f}\n")
