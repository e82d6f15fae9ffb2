"""Argument types of rfloc's command lines: a bad value is refused when the options are parsed,
in one line naming the option, with exit status 2, before any work starts (the shipped systemd
units, ``deploy/systemd``, restart an agent on every exit status but 2).

* numbers: :func:`positive_float`, :func:`non_negative_float`, :func:`probability`,
  :func:`int_at_least`, :func:`port_number`;
* where a tool will write: :func:`output_file` and :func:`output_dir`, checked before a run
  (a folder where a file goes, a file where a folder goes, a place that cannot be written),
  not after it.

Light on purpose (the standard library only): every tool's parser imports it, ``--help``
included. A wing of its own at the bottom of the import rule (``docs/design.md`` §9), beneath
the agent, the evaluation, the sweep, the emulator and the tools alike.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _number(text: str, kind: type) -> Any:
    try:
        return kind(text)
    except ValueError:
        name = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"must be {name}, got {text!r}") from None


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = _number(text, float)
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = _number(text, float)
    if not 0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def probability(text: str) -> float:
    """An argparse type: a number in [0, 1]."""
    value = _number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        value = _number(text, int)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text}")
        return value

    parse.__name__ = f"integer >= {low}"  # argparse names the type in its messages
    return parse


def port_number(text: str) -> int:
    """An argparse type: a TCP or UDP port, 1 to 65535."""
    value = _number(text, int)
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port, 1 to 65535, got {text}")
    return value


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
    not a folder, in a folder that can be written, with one of ``suffixes`` if any are given."""

    def parse(text: str) -> Path:
        path = Path(text)
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text}: must end in {' or '.join(suffixes)}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{text} is a folder, not a file")
        if path.exists() and not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"{text}: cannot be written")
        _writable_parent(path)
        return path

    parse.__name__ = "output file"
    return parse


def output_dir(text: str) -> Path:
    """An argparse type: a folder a tool will write into (made if missing), checked before
    any work -- not a file, and one that can be written."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text}: cannot write in it")
    else:
        _writable_parent(path)
    return path
