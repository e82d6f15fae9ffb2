"""A sweep's results table and summary (``docs/design.md`` §6.4).

``results.csv`` holds one row per finished cell, appended (and flushed to disk) as each
finishes, so that a crash or Ctrl-C loses no finished cell. CSV rather than Parquet: a row is
appended by the standard library without rewriting the file, nothing more is installed, and
any tool opens it; at thousands of rows Parquet's columns and compression buy nothing. Numbers
are written with Python's shortest round-trip form (``repr``), so a row read back equals the
report it came from; a missing value (a non-finite number, as the report JSON writes it) is an
empty field; a list is its JSON text. When a row brings columns the file has not got (a
measured-ranges cell among emulated ones), the file is rewritten once with the wider header.

``summary.csv`` has one row per setting (the cells without their seed): the seeds that
finished, those that failed, and per figure the mean across seeds and a 95 % Student-t interval
(``mean ± t₀.₉₇₅,ₙ₋₁ s / √n``; none for one seed).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

from radio_emulator.sweep.study import Cell, Study

ENGINE_DEPENDENT = frozenset({"cell_wall_s", "worker", "wall_s", "speed_x"})
"""Fields that depend on where and how fast a cell ran (a column ending in one of them, as
``per_run.0.wall_s``): equal rows differ only in these."""
_INT = re.compile(r"[+-]?\d+")


def engine_dependent(column: str) -> bool:
    """Whether ``column`` depends on where and how fast its cell ran."""
    return column.rsplit(".", 1)[-1] in ENGINE_DEPENDENT


def flatten(report: dict, prefix: str = "") -> dict:
    """A report (:mod:`radio_emulator.evaluation.report`, JSON-safe) as one flat row: nested
    fields dotted (``coverage.3``), a list of tables by index (``per_run.0.mean_error_m``),
    any other list as its JSON text."""
    out: dict = {}
    for key, value in report.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, list | tuple) and value and all(isinstance(v, dict) for v in value):
            for k, item in enumerate(value):
                out.update(flatten(item, f"{name}.{k}."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(value)
        else:
            out[name] = value
    return out


def setting_columns(cell: Cell) -> dict:
    """The cell's setting and seed as row columns: ``cell.<option>``."""
    return {f"cell.{k}": v for k, v in cell.settings}


def parse_value(text: str):
    """A field of ``results.csv`` as the value it was written from: empty is None, then bool,
    int, float, else the text."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    if _INT.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def _field(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


class ResultsTable:
    """``results.csv`` of a sweep's output folder: read, and appended a row at a time."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.columns: list[str] = []
        self.recovered_torn_row = False
        """Whether opening found a last row cut short (a crash mid-write) and dropped it."""
        self._rows: list[dict] = self._read()

    @property
    def rows(self) -> list[dict]:
        """Every row so far, values parsed (:func:`parse_value`), with every column (None
        where a row has no value)."""
        return [{c: r.get(c) for c in self.columns} for r in self._rows]

    def append(self, row: dict) -> None:
        """Add a row, on disk before this returns."""
        new = [k for k in row if k not in self.columns]
        self._rows.append({k: parse_value(_field(v)) for k, v in row.items()})
        if new or not self.path.exists():
            self.columns += new
            self._rewrite()
            return
        with self.path.open("a", encoding="utf-8", newline="") as f:
            csv.DictWriter(f, self.columns, restval="").writerow(
                {k: _field(v) for k, v in row.items()}
            )
            f.flush()
            os.fsync(f.fileno())

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", encoding="utf-8", newline="") as f:
            writer = csv.DictWriter(f, self.columns, restval="")
            writer.writeheader()
            for row in self._rows:
                writer.writerow({k: _field(v) for k, v in row.items()})
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def _read(self) -> list[dict]:
        if not self.path.exists():
            return []
        with self.path.open(encoding="utf-8", newline="") as f:  # a field may hold a \r
            text = f.read()
        if text and not text.endswith("\n"):  # the last row was being written
            text = text[: text.rfind("\n") + 1]
            self.recovered_torn_row = True
        reader = csv.DictReader(io.StringIO(text, newline=""))
        self.columns = list(reader.fieldnames or [])
        rows = []
        for line, raw in enumerate(reader, start=2):
            if None in raw or any(v is None for v in raw.values()):
                raise ValueError(f"{self.path}:{line}: a row of another width than the header")
            rows.append({k: parse_value(v) for k, v in raw.items()})
        if self.recovered_torn_row:
            self._rows = rows
            self._rewrite()
        return rows


def t_interval(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval of ``values`` (NaN bounds for fewer than two)."""
    from scipy.stats import t

    n = len(values)
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = math.fsum(values) / n
    if n < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


def summarise(study: Study, rows: Iterable[dict]) -> list[dict]:
    """One row per setting of ``study`` (in the study's order): its axes' values, seeds
    finished and failed, and each figure's mean and 95 % interval across the finished seeds."""
    latest = {r["cell_key"]: r for r in rows}
    groups: dict[tuple, list[dict]] = {}
    failed: dict[tuple, int] = {}
    for cell in study.cells:
        groups.setdefault(cell.setting, [])
        failed.setdefault(cell.setting, 0)
        row = latest.get(cell.key)
        if row is None:
            continue
        if row.get("status") == "ok":
            groups[cell.setting].append(row)
        else:
            failed[cell.setting] += 1
    out = []
    for setting, members in groups.items():
        line: dict = {f"cell.{k}": v for k, v in setting}
        line["seeds"] = len(members)
        line["failed"] = failed[setting]
        for fig in study.figures:
            values = [float(r[fig]) for r in members if isinstance(r.get(fig), int | float)]
            mean, low, high = t_interval(values)
            line |= {f"{fig}.mean": mean, f"{fig}.ci95_low": low, f"{fig}.ci95_high": high}
        out.append(line)
    return out


def write_summary(path: str | Path, summary: list[dict]) -> Path:
    """``summary.csv``: the rows of :func:`summarise`."""
    path = Path(path)
    columns = list(dict.fromkeys(k for row in summary for k in row))
    with path.open("w", encoding="utf-8", newline="") as f:
        writer = csv.DictWriter(f, columns, restval="")
        writer.writeheader()
        for row in summary:
            writer.writerow({k: _field(v) for k, v in row.items()})
    return path
