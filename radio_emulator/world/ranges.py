"""Measured ranges as the radio (``docs/design.md`` §5.1): a file of recorded two-way ranging
exchanges, checked row by row, from which the medium takes, for a robot's ranging query, the
recorded exchange of that pair nearest in time.

The file is CSV with the header ``t,i,j,range_m`` and an optional ``rssi_dbm`` column: one row
per exchange between robots ``i`` and ``j`` (either order), ``t`` in seconds on the truth's time
base, the range in metres as the radio reported it. A bad row names the file, the line and the
field (:class:`RangeFileError`); rows that are well formed but cannot be used -- robots the
truth does not have, times outside the truth's span, a pair's exchange repeated at one time --
are dropped and counted by reason (:attr:`MeasuredRanges.dropped`), never used silently.

:class:`RangePlayback` (one per run: the medium's) answers a query: the pair's unused exchange
nearest to the query's time within a tolerance, each exchange used at most once; none within
it, and the exchange is lost. The file's data stay unchanged (:class:`MeasuredRanges`), so
that every run of a study plays the same exchanges.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radio_emulator.world.trajectory import field_number, open_data_file

REQUIRED = ("t", "i", "j", "range_m")
OPTIONAL = ("rssi_dbm",)
MAX_RANGE_M = 1000.0
"""Longest range a row may report [m]; beyond, the row is an error (a unit or parse mistake,
not a measurement of robots in one arena)."""
DEFAULT_TOLERANCE_S = 0.5
"""How far in time a recorded exchange may be from the query it answers [s] by default.

Half a second: a pair ranged at 1 Hz (the slowest rate rfloc supports) then answers nearly
every query, as a real radio ranging on its own schedule would; at the TIERS data's 7 Hz per
pair the exchange taken is at most about 0.07 s from the query all the same, because the
nearest unused one is taken."""


class RangeFileError(ValueError):
    """A range file is invalid; the message names the file, line and field."""


@dataclass(frozen=True, eq=False)
class PairRanges:
    """The recorded exchanges of one pair of robots, by time.

    Attributes
    ----------
    t_s : ndarray of shape (k,)
        Times [s], strictly increasing.
    range_m : ndarray of shape (k,)
        Ranges as the radio reported them [m].
    rssi_dbm : ndarray of shape (k,) or None
        The exchanges' RSSI [dBm], when the file had it.
    """

    t_s: NDArray[np.float64]
    range_m: NDArray[np.float64]
    rssi_dbm: NDArray[np.float64] | None


@dataclass(frozen=True, eq=False)
class MeasuredRanges:
    """Recorded exchanges by unordered pair ``(min(i, j), max(i, j))``.

    Attributes
    ----------
    pairs : dict of (int, int) to PairRanges
    has_rssi : bool
        Whether the file had an ``rssi_dbm`` column.
    dropped : Counter
        Rows left out, by reason.
    source : str
    """

    pairs: dict[tuple[int, int], PairRanges]
    has_rssi: bool
    dropped: Counter[str]
    source: str = ""

    @property
    def exchanges(self) -> int:
        """Exchanges kept."""
        return sum(p.t_s.size for p in self.pairs.values())

    @property
    def measurements(self) -> str:
        """What the radio measured: ``"ToF"`` or ``"ToF + RSSI"``."""
        return "ToF + RSSI" if self.has_rssi else "ToF"


class RangePlayback:
    """The recorded exchanges as one run's radio plays them: each used at most once.

    Parameters
    ----------
    ranges : MeasuredRanges
    tolerance_s : float
        Farthest in time an exchange may be from the query it answers [s].

    Attributes
    ----------
    answered, lost : int
        Queries answered and lost (no unused exchange within the tolerance).
    offset_sum_s : float
        Sum of ``|t_exchange - t_query|`` over the answered queries [s].
    """

    def __init__(self, ranges: MeasuredRanges, tolerance_s: float = DEFAULT_TOLERANCE_S) -> None:
        if not tolerance_s >= 0:
            raise ValueError(f"the range tolerance must be >= 0 s, got {tolerance_s}")
        self.ranges = ranges
        self.tolerance_s = float(tolerance_s)
        self._used = {key: np.zeros(p.t_s.size, dtype=bool) for key, p in ranges.pairs.items()}
        self.answered = 0
        self.lost = 0
        self.offset_sum_s = 0.0

    def take(self, i: int, j: int, t_s: float) -> tuple[float, float | None] | None:
        """The recorded exchange of robots ``i`` and ``j`` nearest to ``t_s`` [s] within the
        tolerance that no query has taken yet: ``(range_m, rssi_dbm or None)``, now used; None
        when there is none (the exchange is lost)."""
        key = (min(i, j), max(i, j))
        pair = self.ranges.pairs.get(key)
        if pair is None:
            self.lost += 1
            return None
        t, used, tol = pair.t_s, self._used[key], self.tolerance_s
        lo = int(np.searchsorted(t, t_s - tol, side="left"))
        hi = int(np.searchsorted(t, t_s + tol, side="right"))
        best, best_dt = -1, math.inf
        for k in range(lo, hi):
            dt = abs(t[k] - t_s)
            if not used[k] and dt < best_dt:
                best, best_dt = k, dt
        if best < 0:
            self.lost += 1
            return None
        used[best] = True
        self.answered += 1
        self.offset_sum_s += best_dt
        rssi = None if pair.rssi_dbm is None else float(pair.rssi_dbm[best])
        return float(pair.range_m[best]), rssi


def read_ranges(
    path: str | Path, robots: tuple[int, ...], span_s: tuple[float, float]
) -> MeasuredRanges:
    """Read a range file against the truth's robots and time span ``(first, last)`` [s].

    Raises
    ------
    RangeFileError
        For a missing column, a field that is not a number, a robot pair with ``i == j``, a
        negative, non-finite or absurd range (over :data:`MAX_RANGE_M`), or a file without one
        usable exchange; the message names the file, the line and the field.
    """
    path = Path(path)
    with open_data_file(path, RangeFileError) as handle:
        reader = csv.DictReader(handle)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise RangeFileError(
                f"{path}:1: header must have {', '.join(REQUIRED)} (and optionally "
                f"{', '.join(OPTIONAL)}); missing {', '.join(missing)}"
            )
        reader.fieldnames = header
        has_rssi = "rssi_dbm" in header
        known = set(robots)
        first, last = span_s
        rows: dict[tuple[int, int], list[tuple[float, float, float]]] = {}
        dropped: Counter[str] = Counter()
        for line, row in enumerate(reader, start=2):
            t = field_number(path, line, "t", row["t"], RangeFileError)  # in the columns' order
            i, j = (
                int(field_number(path, line, n, row[n], RangeFileError, integer=True))
                for n in ("i", "j")
            )
            d = field_number(path, line, "range_m", row["range_m"], RangeFileError)
            rssi = (
                field_number(path, line, "rssi_dbm", row["rssi_dbm"], RangeFileError)
                if has_rssi
                else math.nan
            )
            if i == j:
                raise RangeFileError(f"{path}:{line}: field 'j': a robot ranges another, got {j}")
            if not 0.0 <= d <= MAX_RANGE_M:
                raise RangeFileError(
                    f"{path}:{line}: field 'range_m': must be in [0, {MAX_RANGE_M:g}] m, got {d}"
                )
            if i not in known or j not in known:
                dropped["robot not in the truth"] += 1
            elif not first <= t <= last:
                dropped["outside the truth's time span"] += 1
            else:
                rows.setdefault((min(i, j), max(i, j)), []).append((t, d, rssi))
    pairs = {}
    for key, exchanges in rows.items():
        exchanges.sort()
        kept = [exchanges[0]]
        for e in exchanges[1:]:
            if e[0] == kept[-1][0]:
                dropped["a pair's exchange repeated at one time"] += 1
            else:
                kept.append(e)
        a = np.array(kept, dtype=float)
        pairs[key] = PairRanges(a[:, 0], a[:, 1], a[:, 2] if has_rssi else None)
    result = MeasuredRanges(pairs, has_rssi, dropped, str(path))
    if result.exchanges == 0:
        raise RangeFileError(
            f"{path}: no usable exchange (dropped: {dict(dropped) or 'none; the file is empty'})"
        )
    return result
