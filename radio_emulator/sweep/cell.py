"""One cell of a sweep, run where an engine puts it (``docs/design.md`` §6.4): ``rfloc sim``'s
own code on the cell's command line, in this process, and the row it makes. The cell's seed
decides its result, so a cell gives the same row on any worker (but for
:func:`radio_emulator.sweep.table.engine_dependent`)."""

from __future__ import annotations

import os
import platform
import socket
import time
from functools import cache

from radio_emulator.sweep.study import Cell

VERSIONED = ("rfloc", "numpy", "scipy", "numba")
"""Packages whose versions every row records, with Python's."""


@cache
def versions() -> dict[str, str]:
    """The versions a row was computed with: ``version.<package>`` columns."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"version.python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[f"version.{name}"] = version(name)
        except PackageNotFoundError:
            out[f"version.{name}"] = "-"
    return out


def _head(cell: Cell) -> dict:
    from radio_emulator.sweep.table import setting_columns

    return {"cell": cell.index, "cell_key": cell.key, **setting_columns(cell)}


def failed_row(cell: Cell, error: str, wall_s: float | None = None, worker: str = "") -> dict:
    """The row of a cell that did not finish: ``status`` failed and why."""
    return {
        **_head(cell),
        "status": "failed",
        "command": cell.command,
        "error": error,
        "cell_wall_s": wall_s,
        "worker": worker,
        **versions(),
    }


def run_cell(cell: Cell) -> dict:
    """Run ``cell`` with the in-process simulator: its row (the report's every field,
    flattened, after its setting, command line, wall time, worker and versions). A cell that
    raises gives a failed row with its error."""
    from radio_emulator.evaluation.report import json_safe
    from radio_emulator.evaluation.sim_cli import plan, simulate
    from radio_emulator.sweep.study import sim_parser
    from radio_emulator.sweep.table import flatten

    worker = f"{socket.gethostname()}:{os.getpid()}"
    start = time.perf_counter()
    try:
        parser = sim_parser()
        args = parser.parse_args(list(cell.argv))
        report, _ = simulate(args, plan(args, parser))
    except Exception as exc:  # a cell's failure is its row's, not the sweep's
        return failed_row(cell, f"{type(exc).__name__}: {exc}", time.perf_counter() - start, worker)
    return {
        **_head(cell),
        "status": "ok",
        "command": cell.command,
        "error": None,
        "cell_wall_s": time.perf_counter() - start,
        "worker": worker,
        **versions(),
        **flatten(json_safe(report)),
    }
