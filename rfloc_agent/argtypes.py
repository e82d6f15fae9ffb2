"""Argument types of rfloc's command lines: a bad value is refused when the options are parsed,
in one line naming the option, with exit status 2, before any work starts (the shipped systemd
units, ``deploy/systemd``, restart an agent on every exit status but 2).

* numbers: :func:`finite_float`, :func:`positive_float`, :func:`non_negative_float`,
  :func:`probability`, :func:`int_at_least`, :func:`port_number`;
* where a tool will write: :func:`output_file`, :func:`output_dir` and :func:`replaced_dir`
  (a folder the tool removes first), checked before a run (a folder where a file goes, a file
  where a folder goes, a place that cannot be written), not after it.

Beside them, what every command line shares in the same way: :func:`add_log_level` (the one
``--log-level``) and :func:`description` (a module docstring's first paragraph as plain text
for ``--help``).

Light on purpose (the standard library only): every tool's parser imports it, ``--help``
included. A wing of its own at the bottom of the import rule (``docs/design.md`` §9), beneath
the agent, the evaluation, the sweep, the emulator and the tools alike.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _number(text: str, kind: type) -> Any:
    try:
        return kind(text)
    except ValueError:
        name = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"must be {name}, got {text!r}") from None


def _ranged(kind: type, ok: Callable[[Any], bool], says: str, doc: str) -> Callable[[str], Any]:
    """An argparse type: ``kind`` of the text, refused with "must be ``says``" unless ``ok``."""

    def parse(text: str) -> Any:
        value = _number(text, kind)
        if not ok(value):
            raise argparse.ArgumentTypeError(f"must be {says}, got {text}")
        return value

    parse.__name__ = says  # argparse names the type in its messages
    parse.__doc__ = doc
    return parse


finite_float = _ranged(float, math.isfinite, "a finite number", "A number, not nan or inf.")
positive_float = _ranged(float, lambda v: 0 < v < math.inf, "> 0", "A finite number > 0.")
non_negative_float = _ranged(float, lambda v: 0 <= v < math.inf, ">= 0", "A finite number >= 0.")
probability = _ranged(float, lambda v: 0.0 <= v <= 1.0, "in [0, 1]", "A number in [0, 1].")
port_number = _ranged(int, lambda v: 1 <= v <= 65535, "a port, 1 to 65535", "A TCP or UDP port.")


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""
    return _ranged(int, lambda v: v >= low, f">= {low}", f"An integer >= {low}.")


def _writable_parent(path: Path) -> None:
    """ArgumentTypeError unless the nearest existing folder above ``path`` is a folder this
    process may create entries in (the tools make the missing ones)."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: cannot write in {parent}")


def output_file(suffixes: tuple[str, ...] = ()) -> Callable[[str], Path]:
    """An argparse type: a file a tool will write (replacing it), checked before any work --
    not a folder (nor a name ending in ``/``), in a folder that can be written, with one of
    ``suffixes`` if any are given; ``~`` is expanded."""

    def parse(text: str) -> Path:
        path = Path(text).expanduser()
        if text.endswith(("/", os.sep)) or path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text}: must end in {' or '.join(suffixes)}")
        if path.exists():
            if not os.access(path, os.W_OK):
                raise argparse.ArgumentTypeError(f"{text}: cannot be written")
        else:
            _writable_parent(path)
        return path

    parse.__name__ = "output file"
    return parse


def output_dir(text: str) -> Path:
    """An argparse type: a folder a tool will write into (made if missing), checked before
    any work -- not a file, and one that can be written; ``~`` is expanded."""
    path = Path(text).expanduser()
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text}: cannot write in it")
    else:
        _writable_parent(path)
    return path


def replaced_dir(marker: str) -> Callable[[str], Path]:
    """An argparse type: a folder a tool removes and writes again (a ROS 2 bag), checked
    before any work -- missing, empty, or holding ``marker`` (what the tool wrote there
    before); never the working folder or one above it, and it can be written (its parent)."""

    def parse(text: str) -> Path:
        path = Path(text).expanduser()
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
        if path.is_dir():
            here = Path.cwd().resolve()
            if path.resolve() in (here, *here.parents):
                raise argparse.ArgumentTypeError(f"{text} is this folder or one above it")
            if any(path.iterdir()) and not (path / marker).exists():
                raise argparse.ArgumentTypeError(
                    f"{text} holds files but no {marker}: it would be replaced"
                )
        _writable_parent(path)
        return path

    parse.__name__ = "replaced folder"
    return parse


LOG_LEVELS = ("debug", "info", "warning", "error")
"""The ``--log-level`` choices (Python's logging levels)."""


def add_log_level(parser: argparse.ArgumentParser, default: str = "info") -> None:
    """The one ``--log-level`` option of every process."""
    parser.add_argument(
        "--log-level",
        default=default,
        choices=LOG_LEVELS,
        help=f"what the process logs to stderr (default {default})",
    )


def description(doc: str | None) -> str:
    """The first paragraph of a module docstring as ``--help`` shows it: without its reST
    markup (````x````, ``:mod:`x```) and on one line for argparse to wrap."""
    first = (doc or "").strip().split("\n\n")[0]
    plain = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", first).replace("``", "")
    return " ".join(plain.split())
