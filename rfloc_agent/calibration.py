"""The range-offsets file: each robot's calibrated range offset, as ``rfloc calibrate`` writes it
and agents and the simulator load it (``--range-offsets FILE``; ``docs/design.md`` §4.10).

CSV with the header ``robot,offset_m`` and one row per robot: the robot's share of every range it
measures, in metres (the range of robots ``i`` and ``j`` reads ``d + o_i + o_j`` on top of the
ranging filter's ``tof_bias_m``). Lines starting with ``#`` are comments (the command writes
where the offsets came from). A robot missing from the file has offset 0.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from pathlib import Path

HEADER = ("robot", "offset_m")
MAX_OFFSET_M = 10.0
"""Largest offset a file may give [m]: beyond it, a unit or sign mistake."""


class OffsetsFileError(ValueError):
    """A range-offsets file is invalid; the message names the file, line and field."""


def read_range_offsets(path: str | Path) -> tuple[tuple[int, float], ...]:
    """The ``(robot, offset_m)`` pairs of a range-offsets file, by robot.

    Raises
    ------
    OffsetsFileError
        Naming the file, the line and the field: a missing file, a wrong header, a field that
        is not a number, a robot given twice, an offset beyond :data:`MAX_OFFSET_M`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise OffsetsFileError(f"{path}: cannot open: {exc.strerror}") from exc
    lines = [(k, line) for k, line in enumerate(text.splitlines(), start=1)]
    data = [(k, line) for k, line in lines if line.strip() and not line.lstrip().startswith("#")]
    if not data:
        raise OffsetsFileError(f"{path}: empty file, expected header {','.join(HEADER)!r}")
    (first, header), rows = data[0], data[1:]
    if [h.strip() for h in header.split(",")] != list(HEADER):
        raise OffsetsFileError(f"{path}:{first}: header must be {','.join(HEADER)!r}")
    out: dict[int, float] = {}
    for k, line in rows:
        cells = next(csv.reader([line]))
        if len(cells) != 2:
            raise OffsetsFileError(f"{path}:{k}: expected 2 fields, got {len(cells)}")
        try:
            robot = int(cells[0].strip())
        except ValueError:
            raise OffsetsFileError(
                f"{path}:{k}: field 'robot': not an integer: {cells[0].strip()!r}"
            ) from None
        try:
            offset = float(cells[1].strip())
        except ValueError:
            offset = math.nan
        if not (math.isfinite(offset) and abs(offset) <= MAX_OFFSET_M):
            raise OffsetsFileError(
                f"{path}:{k}: field 'offset_m': must be a number within +-{MAX_OFFSET_M:g} m, "
                f"got {cells[1].strip()!r}"
            )
        if robot in out:
            raise OffsetsFileError(f"{path}:{k}: field 'robot': robot {robot} given twice")
        out[robot] = offset
    return tuple(sorted(out.items()))


def write_range_offsets(
    path: str | Path, offsets: Mapping[int, float], comments: tuple[str, ...] = ()
) -> Path:
    """Write ``offsets`` (robot to offset [m]) as a range-offsets file, after ``comments``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# {c}" for c in comments] + [",".join(HEADER)]
    lines += [f"{robot},{offsets[robot]:.4f}" for robot in sorted(offsets)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
