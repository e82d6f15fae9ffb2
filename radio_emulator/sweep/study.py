"""A study file and the cells it names (``docs/design.md`` §6.4), sans I/O but for reading the
file: every key is an ``rfloc sim`` option, checked by that command's own parser, so that a cell
is exactly the ``rfloc sim`` command line its row records.

A study (TOML)::

    [study]
    name = "delivery"                  # the output folder's default name
    description = "error and coverage against delivery rate"
    seeds = 5                          # or a list of --seed values: [0, 100, 200]
    figures = ["mean_error_m", "coverage.3"]   # report fields to summarise and plot

    [settings]                         # rfloc sim options of every cell
    scenario = "paper"
    duration = 60
    runs = 3

    [axes]                             # rfloc sim options, a list of values each
    delivery = [0.5, 0.75, 1.0]
    profile = ["paper", "improved"]

    [quick]                            # what --quick changes: a study of minutes
    seeds = 2
    settings = { duration = 20 }
    axes = { delivery = [0.5, 1.0] }

The cells are every combination of the axes' values (the first axis varying slowest), each with
every seed: ``rfloc sim <settings> <axes' values> --seed <seed>``. ``seeds = N`` gives the seeds
``0, 100, 200, …`` (:data:`SEED_STRIDE`): ``rfloc sim`` gives run ``r`` the seed ``seed + r``,
so cells of different seeds share no run's seed while a cell has fewer than 100 runs. A key is
written as its option without the dashes, ``-`` or ``_`` alike (``mc_draws`` or ``mc-draws``);
``true`` gives a flag, ``false`` leaves it out; a file's path is relative to the study file.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import re
import shlex
import tomllib
from dataclasses import dataclass
from pathlib import Path

SEED_STRIDE = 100
"""``seeds = N`` gives the seeds ``0, SEED_STRIDE, 2 SEED_STRIDE, …``."""
DEFAULT_FIGURES = ("mean_error_m", "coverage.1", "coverage.2", "coverage.3", "nees_mean")
"""The report fields a study summarises and plots when it names none."""
NOT_STUDY_OPTIONS = frozenset({"help", "seed", "jobs", "no_progress", "report_json", "plots"})
"""``rfloc sim`` options a study does not set: the seed is the study's own axis, and a cell
runs in one process, writes no files and shows no progress bar."""
PATH_OPTIONS = frozenset({"trajectory", "ranges", "range_offsets"})
"""Options whose value is a file, relative to the study file."""
SECTIONS = {"study", "settings", "axes", "quick"}
STUDY_KEYS = {"name", "description", "seeds", "figures"}
QUICK_KEYS = {"seeds", "settings", "axes"}


class StudyError(ValueError):
    """A study file that cannot be run: the file, the key and what is wrong."""

    def __init__(self, path: Path | str, key: str | None, message: str) -> None:
        self.path, self.key = Path(path), key
        where = f"{path}: {key}" if key else str(path)
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Cell:
    """One unit of work: one ``rfloc sim`` command line, one row of the results.

    Attributes
    ----------
    index : int
        Its place in the study's order.
    key : str
        A hash of its command line: the same cell in every run of the same study.
    settings : tuple of (str, object)
        The values of the study's axes that make it (its setting), then ``("seed", seed)``.
    argv : tuple of str
        The ``rfloc sim`` arguments it runs.
    """

    index: int
    key: str
    settings: tuple[tuple[str, object], ...]
    argv: tuple[str, ...]

    @property
    def command(self) -> str:
        """The cell as a shell command one can run by hand."""
        return shlex.join(["rfloc", "sim", *self.argv])

    @property
    def setting(self) -> tuple[tuple[str, object], ...]:
        """The axes' values without the seed: what the summary groups by."""
        return tuple((k, v) for k, v in self.settings if k != "seed")


@dataclass(frozen=True)
class Study:
    """A study file read and checked.

    Attributes
    ----------
    path : Path
    name : str
    description : str
    seeds : tuple of int
    figures : tuple of str
        Report fields (flattened, as the results table names them) to summarise and plot.
    settings : dict
        Options of every cell (normalised names: ``mc_draws``).
    axes : dict of str to tuple
        The varied options and their values, in the file's order.
    quick : bool
        Whether ``[quick]`` was applied.
    """

    path: Path
    name: str
    description: str
    seeds: tuple[int, ...]
    figures: tuple[str, ...]
    settings: dict
    axes: dict
    quick: bool
    cells: tuple[Cell, ...]

    def identity(self) -> dict:
        """What decides the rows (every cell's command line, in order) and what does not
        (``figures``, ``description``): kept beside the results to tell a changed study."""
        return {
            "name": self.name,
            "quick": self.quick,
            "seeds": list(self.seeds),
            "settings": _jsonable(self.settings),
            "axes": {k: _jsonable(list(v)) for k, v in self.axes.items()},
            "cells": [c.command for c in self.cells],
        }


def changed(stored: dict, study: Study) -> list[str]:
    """What of ``stored`` (a :meth:`Study.identity`) differs in ``study``, by key: empty if
    the rows of one are the rows of the other."""
    now = study.identity()
    out = []
    for key in ("name", "quick", "seeds"):
        if stored.get(key) != now[key]:
            out.append(f"{key}: {stored.get(key)!r} -> {now[key]!r}")
    for section in ("settings", "axes"):
        old, new = stored.get(section, {}), now[section]
        for key in sorted(set(old) | set(new)):
            if old.get(key) != new.get(key):
                out.append(
                    f"{section}.{key}: {old.get(key, '(none)')!r} -> {new.get(key, '(none)')!r}"
                )
    if not out and stored.get("cells") != now["cells"]:
        out.append("cells: the same keys give other command lines (another rfloc version?)")
    return out


def load_study(path: str | Path, quick: bool = False) -> Study:
    """Read and check the study file ``path`` (``quick``: with its ``[quick]`` changes).
    Raises StudyError naming the key."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise StudyError(path, None, f"cannot read it: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(path, None, f"not TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise StudyError(path, None, f"not UTF-8 text: {exc}") from exc
    _only(path, doc, SECTIONS, "")
    head = _table(path, doc, "study")
    _only(path, head, STUDY_KEYS, "study.")
    settings = dict(_table(path, doc, "settings"))
    axes = dict(_table(path, doc, "axes"))
    seeds_value = head.get("seeds", 1)
    seeds_key = "study.seeds"
    if quick:
        q = _table(path, doc, "quick")
        _only(path, q, QUICK_KEYS, "quick.")
        if "seeds" in q:
            seeds_value, seeds_key = q["seeds"], "quick.seeds"
        settings.update(_table(path, q, "settings", "quick."))
        for key, values in _table(path, q, "axes", "quick.").items():
            axes[key] = values
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise StudyError(path, "study.name", f"must be a folder name, got {name!r}")
    description = head.get("description", "")
    if not isinstance(description, str):
        raise StudyError(path, "study.description", "must be a string")
    seeds = _seeds(path, seeds_key, seeds_value)
    figures = head.get("figures", list(DEFAULT_FIGURES))
    if not (isinstance(figures, list) and figures and all(isinstance(f, str) for f in figures)):
        raise StudyError(path, "study.figures", "must be a non-empty list of report fields")

    options = _options()
    settings = {_option(path, "settings", k, options): v for k, v in settings.items()}
    norm_axes: dict[str, tuple] = {}
    for key, values in axes.items():
        name_ = _option(path, "axes", key, options)
        if not isinstance(values, list) or not values:
            raise StudyError(path, f"axes.{key}", "must be a non-empty list of values")
        if len(set(map(_hashable, values))) != len(values):
            raise StudyError(path, f"axes.{key}", f"has a value twice: {values}")
        if name_ in settings:
            raise StudyError(path, f"axes.{key}", "is also in [settings]; give it in one place")
        norm_axes[name_] = tuple(values)
    base = path.parent
    cells = []
    combos = list(itertools.product(*norm_axes.values())) if norm_axes else [()]
    for combo in combos:
        values = dict(zip(norm_axes, combo, strict=True))
        for seed in seeds:
            argv = []
            for key, value in {**settings, **values}.items():
                where = f"axes.{key}" if key in values else f"settings.{key}"
                argv += _arguments(path, where, options[key], key, value, base)
            argv += ["--seed", str(seed)]
            settings_of = (*values.items(), ("seed", seed))
            key = hashlib.sha256(json.dumps(argv).encode()).hexdigest()[:16]
            cells.append(Cell(len(cells), key, settings_of, tuple(argv)))
    checked: set[tuple] = set()
    for cell in cells:  # the simulator's own checks, once per setting
        setting = tuple(a for a in cell.argv[:-2])
        if setting not in checked:
            checked.add(setting)
            _check(path, cell, norm_axes)
    return Study(
        path, name, description, seeds, tuple(figures), settings, norm_axes, quick, tuple(cells)
    )


# ---------------------------------------------------------------------------------- internals
def _only(path: Path, table: dict, allowed: set[str], prefix: str) -> None:
    for key in table:
        if key not in allowed:
            raise StudyError(
                path,
                f"{prefix}{key}",
                f"unknown key (expected one of {', '.join(sorted(allowed))})",
            )


def _table(path: Path, doc: dict, key: str, prefix: str = "") -> dict:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise StudyError(path, f"{prefix}{key}", "must be a table")
    return value


def _seeds(path: Path, key: str, value) -> tuple[int, ...]:
    if isinstance(value, bool) or not isinstance(value, int | list):
        raise StudyError(path, key, "must be a count or a list of seeds")
    if isinstance(value, int):
        if value < 1:
            raise StudyError(path, key, f"must be >= 1, got {value}")
        return tuple(k * SEED_STRIDE for k in range(value))
    if not value or not all(isinstance(s, int) and not isinstance(s, bool) for s in value):
        raise StudyError(path, key, "must be a non-empty list of integers")
    if any(s < 0 for s in value) or len(set(value)) != len(value):
        raise StudyError(path, key, f"seeds are distinct integers >= 0, got {value}")
    return tuple(value)


class _RaisingParser(argparse.ArgumentParser):
    """``rfloc sim``'s parser, raising where it would print and exit."""

    def error(self, message: str):
        raise ValueError(message)

    def exit(self, status: int = 0, message: str | None = None):
        raise ValueError(message or f"exit {status}")


def sim_parser() -> argparse.ArgumentParser:
    """``rfloc sim``'s parser, whose errors raise ValueError."""
    from radio_emulator.evaluation.sim_cli import build_parser

    return build_parser("rfloc sim", parser_class=_RaisingParser)


def _options() -> dict[str, argparse.Action]:
    return {
        a.dest: a
        for a in sim_parser()._actions  # the parser's own table of its options
        if a.option_strings and a.dest not in NOT_STUDY_OPTIONS
    }


def _option(path: Path, section: str, key: str, options: dict) -> str:
    name = key.replace("-", "_")
    if name not in options:
        hint = (
            " (the study sets it: [study] seeds)"
            if name == "seed"
            else " (a cell runs in one process and writes only its row)"
            if name in NOT_STUDY_OPTIONS
            else f"; options: {', '.join(sorted(k.replace('_', '-') for k in options))}"
        )
        raise StudyError(path, f"{section}.{key}", f"not an option of rfloc sim{hint}")
    return name


def _arguments(path: Path, where: str, action, key: str, value, base: Path) -> list[str]:
    flag = action.option_strings[-1]
    if action.nargs == 0:  # a flag
        if not isinstance(value, bool):
            raise StudyError(path, where, f"{flag} is a flag: true or false, got {value!r}")
        return [flag] if value else []
    if isinstance(value, bool | list | dict):
        raise StudyError(path, where, f"must be a number or a string, got {value!r}")
    text = str(value)
    if key in PATH_OPTIONS:
        file = Path(text) if Path(text).is_absolute() else (base / text)
        if not file.is_file():
            raise StudyError(path, where, f"no such file: {file}")
        text = str(file.resolve())
    return [flag, text]


def _check(path: Path, cell: Cell, axes: dict) -> None:
    """``rfloc sim``'s own checks of a cell's options (its parser, then what it builds), with
    at most one run per arena: more runs differ only by their seed, and the workers build them
    all again (with the paper's 9 runs of 300 s, 3 s a setting saved)."""
    from radio_emulator.evaluation.sim_cli import plan
    from radio_emulator.world.scenarios import ARENA_NAMES

    parser = sim_parser()
    try:
        args = parser.parse_args(list(cell.argv))
        if args.runs is None or args.runs > len(ARENA_NAMES):
            args.runs = len(ARENA_NAMES)
        plan(args, parser)
    except ValueError as exc:  # with TrajectoryError and ArenaError
        named = re.search(r"argument (--[\w-]+)", str(exc))
        key = None if named is None else named[1][2:].replace("-", "_")
        if key in axes:
            value = dict(cell.setting)[key]
            where = f"axes.{key} = {value!r}"
        elif key is not None:
            where = f"settings.{key}"
        elif cell.setting:
            where = f"axes ({', '.join(f'{k} = {v!r}' for k, v in cell.setting)})"
        else:
            where = "settings"
        raise StudyError(path, where, f"rfloc sim refuses it: {exc}") from exc


def _hashable(v):
    return json.dumps(v, sort_keys=True)


def _jsonable(v):
    return json.loads(json.dumps(v))
