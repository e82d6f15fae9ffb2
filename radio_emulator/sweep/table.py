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


TEXT_COLUMNS = frozenset({"cell_key", "status", "error", "command", "worker"})
"""Columns the sweep writes as text (with ``version.<package>``): read back as written, whatever
they look like (a cell key of hex digits such as ``12e4…`` would read as a number)."""


def read_value(column: str, text: str):
    """The field ``text`` of ``column`` as the value it was written from: a text column's as it
    is (empty is None), any other's by :func:`parse_value`."""
    if column in TEXT_COLUMNS or column.startswith("version."):
        return text or None
    return parse_value(text)


def _field(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


class ResultsTable:
    """``results.csv`` of a sweep's output folder: appended a row at a time and read back
    from disk, holding in memory only its columns and each cell's latest status (a study of
    many thousand cells stays a few MB)."""

    KEPT = ("cell", "cell_key", "status", "error", "command")
    """The columns of each cell's latest row kept in memory (:attr:`latest`)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.columns: list[str] = []
        self.recovered_torn_row = False
        """Whether opening found a last row cut short (a crash mid-write) and dropped it."""
        self.latest: dict[object, dict] = {}
        """Per cell key, the :data:`KEPT` columns of its latest row."""
        self._scan()

    @property
    def rows(self) -> list[dict]:
        """Every row so far (read from disk), values parsed (:func:`read_value`), with every
        column (None where a row has no value)."""
        return list(self.iter_rows())

    def iter_rows(self):
        """The rows of :attr:`rows`, one at a time from disk."""
        if not self.path.exists():
            return
        with self.path.open(encoding="utf-8", newline="") as f:  # a field may hold a \r
            for raw in csv.DictReader(f):
                yield {c: read_value(c, raw.get(c) or "") for c in self.columns}

    def append(self, row: dict) -> None:
        """Add a row, on disk before this returns."""
        fields = {k: _field(v) for k, v in row.items()}
        new = [k for k in row if k not in self.columns]
        if new or not self.path.exists():
            self.columns += new
            self._rewrite(extra=fields)
        else:
            with self.path.open("a", encoding="utf-8", newline="") as f:
                csv.DictWriter(f, self.columns, restval="").writerow(fields)
                f.flush()
                os.fsync(f.fileno())
        self._keep({k: read_value(k, fields.get(k, "")) for k in self.KEPT})

    def _keep(self, row: dict) -> None:
        self.latest[row.get("cell_key")] = row

    def _rewrite(self, extra: dict | None = None, text: str | None = None) -> None:
        """The file again, under the header :attr:`columns`: its rows (or those of ``text``)
        streamed across, then ``extra``."""
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", encoding="utf-8", newline="") as out:
            writer = csv.DictWriter(out, self.columns, restval="")
            writer.writeheader()
            if text is not None:
                writer.writerows(csv.DictReader(io.StringIO(text, newline="")))
            elif self.path.exists():
                with self.path.open(encoding="utf-8", newline="") as f:
                    writer.writerows(csv.DictReader(f))
            if extra is not None:
                writer.writerow(extra)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, self.path)

    def _scan(self) -> None:
        """Read the columns and each cell's latest row, checking every row's width; a last
        row cut short is dropped (the file rewritten without it)."""
        if not self.path.exists():
            return
        with self.path.open("rb") as f:
            torn = f.seek(0, os.SEEK_END) > 0 and f.seek(-1, os.SEEK_END) >= 0
            torn = torn and f.read(1) != b"\n"
        text = None
        if torn:  # the last row was being written
            with self.path.open(encoding="utf-8", newline="") as f:
                text = f.read()
            text = text[: text.rfind("\n") + 1]
            self.recovered_torn_row = True
        with (
            io.StringIO(text, newline="")
            if text is not None
            else self.path.open(encoding="utf-8", newline="")
        ) as f:
            reader = csv.DictReader(f)
            self.columns = list(reader.fieldnames or [])
            for line, raw in enumerate(reader, start=2):
                if None in raw or any(v is None for v in raw.values()):
                    raise ValueError(f"{self.path}:{line}: a row of another width than the header")
                self._keep({k: read_value(k, raw.get(k) or "") for k in self.KEPT})
        if torn:
            self._rewrite(text=text)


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
    wanted = ("status", *study.figures)
    latest = {r["cell_key"]: {k: r.get(k) for k in wanted} for r in rows}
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
