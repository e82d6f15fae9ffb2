"""Command-line options shared by rfloc's tools, defined once, and command lines written from the
parsers themselves.

* :func:`add_estimator_arguments`: ``--profile``, ``--mc-draws``, ``--ranging-schedule``,
  ``--tof-bias`` and ``--range-offsets``, as ``rfloc agent``, ``rfloc sim`` and ``rfloc launch``
  take them; :func:`estimator_config` makes the agents' configuration from them (over an
  agent's TOML file, for ``rfloc agent --config``).
* :func:`to_argv`: the command line that a parser parses back to given values, each option
  spelled as the parser spells it. The team harness writes the emulator's and the agents'
  command lines with it, so a renamed flag needs no change there and a value for an option
  the tool does not have fails when the line is written, naming it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rfloc_agent.argtypes import finite_float, int_at_least
from rfloc_agent.estimator.profiles import (
    DEFAULT_PROFILE,
    MEASURED_RANGES_PROFILE,
    PROFILES,
    AgentConfig,
    profile_ranging,
)
from rfloc_agent.wire.tdma import RANGING_SCHEDULES, RANGING_SCHEDULES_HELP

MC_DRAWS = 10
"""Monte-Carlo MDS runs per estimate by default (Eq. 16-17)."""


def add_estimator_arguments(
    parser: argparse.ArgumentParser, *, config_file: bool = False, who: str = "each robot"
) -> None:
    """Add the estimator's options to ``parser``, in a group of their own.

    Parameters
    ----------
    parser : ArgumentParser
    config_file : bool
        The tool also reads them from a configuration file (``rfloc agent --config``): their
        defaults are then None, so that the file's values stand unless the flags are given.
    who : str
        Whose estimator the options set, for their help.
    """
    group = parser.add_argument_group("estimator")
    group.add_argument(
        "--profile",
        choices=PROFILES,
        default=None,
        help=f"estimator profile of {who} (default {DEFAULT_PROFILE}"
        + (")" if config_file else f"; {MEASURED_RANGES_PROFILE} on measured ranges)"),
    )
    group.add_argument(
        "--mc-draws",
        type=int_at_least(2),
        default=None if config_file else MC_DRAWS,
        metavar="Q",
        help=f"Monte-Carlo MDS runs per estimate, Eq. 16-17 (default {MC_DRAWS})",
    )
    group.add_argument(
        "--ranging-schedule",
        choices=RANGING_SCHEDULES,
        default=None,
        help=f"whom {who} ranges in its slot: {RANGING_SCHEDULES_HELP}",
    )
    group.add_argument(
        "--tof-bias",
        type=finite_float,
        default=None,
        metavar="M",
        help="the radio's calibrated ToF bias b [m], z = d + b + v (default: the emulated "
        "radio's 0.243 m; 0 on measured ranges, whose radio is not calibrated)",
    )
    group.add_argument(
        "--range-offsets",
        type=Path,
        default=None,
        metavar="FILE",
        help="per-robot range offsets (robot,offset_m) from rfloc calibrate, added to the "
        "ToF bias of every link of the robot",
    )


def estimator_config(
    args: argparse.Namespace, measured_ranges: bool = False, config_file: Path | None = None
) -> AgentConfig:
    """The agents' configuration from :func:`add_estimator_arguments`' options, over an
    optional TOML file's.

    Parameters
    ----------
    args : Namespace
        Parsed options; each one given overrides the file.
    measured_ranges : bool
        The run plays a real radio's recorded ranges: the profile is then
        :data:`~rfloc_agent.estimator.profiles.MEASURED_RANGES_PROFILE` unless ``--profile``
        (or the file) names one, and the ToF bias 0 unless ``--tof-bias`` (or the file) gives
        it (the emulated radio's calibration is not that radio's).
    config_file : Path, optional
        A TOML file with an ``[agent]`` table (:class:`AgentConfig`'s fields) and a
        ``[ranging]`` table (:class:`~rfloc_agent.estimator.ranging.RangingConfig`'s).

    Raises
    ------
    ValueError
        For a bad value, file or offsets file (the message names the file, line and field).
    """
    from rfloc_agent.calibration import read_range_offsets

    agent, ranging = _config_file_fields(config_file) if config_file else ({}, {})
    default = MEASURED_RANGES_PROFILE if measured_ranges else DEFAULT_PROFILE
    from_file = agent.pop("profile", None)
    profile = args.profile or from_file or default
    if args.tof_bias is not None:
        ranging["tof_bias_m"] = args.tof_bias
    elif measured_ranges:
        ranging.setdefault("tof_bias_m", 0.0)
    if args.mc_draws is not None:
        agent["mc_draws"] = args.mc_draws
    if args.ranging_schedule is not None:
        agent["ranging_schedule"] = args.ranging_schedule
    if args.range_offsets is not None:
        agent["range_offsets_m"] = read_range_offsets(args.range_offsets)
    try:
        return AgentConfig(profile=profile, ranging=profile_ranging(profile, **ranging), **agent)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{config_file or 'options'}: {exc}") from None


def _config_file_fields(path: Path) -> tuple[dict, dict]:
    """The ``[agent]`` and ``[ranging]`` fields of a TOML file (lists as tuples); ValueError
    naming the file and the table or field."""
    import dataclasses
    import tomllib

    from rfloc_agent.estimator.ranging import RangingConfig

    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    unknown = set(data) - {"agent", "ranging"}
    if unknown:
        raise ValueError(f"{path}: unknown table(s) {sorted(unknown)}")
    out: tuple[dict, dict] = ({}, {})
    for (table, cls), fields in zip(
        (("agent", AgentConfig), ("ranging", RangingConfig)), out, strict=True
    ):
        names = {f.name for f in dataclasses.fields(cls)} - {"ranging"}
        for k, v in data.get(table, {}).items():
            if k not in names:
                raise ValueError(f"{path}: [{table}] unknown field {k!r}")
            fields[k] = tuple(v) if isinstance(v, list) else v
    return out


def to_argv(parser: argparse.ArgumentParser, **values: Any) -> list[str]:
    """The options that make ``parser`` parse to ``values`` (option destinations to values).

    A value of None leaves its option out (the tool's default); for a flag (``store_true`` or
    ``store_false``) the flag is written when the value differs from the flag's default; a list
    is written as the option's values (``nargs``: none of them may begin with ``-``) or as the
    option once per value (``append``). Options are written in the parser's order, each with
    its value as one word (``--seed=3``).

    Raises
    ------
    KeyError
        If a destination is not one of the parser's options (a positional argument, or none).
    """
    actions = {a.dest: a for a in parser._actions if a.option_strings}
    unknown = sorted(set(values) - set(actions))
    if unknown:
        raise KeyError(f"{parser.prog} has no option for {', '.join(unknown)}")
    argv: list[str] = []
    for dest, action in actions.items():
        if dest not in values or values[dest] is None:
            continue
        value = values[dest]
        strings = action.option_strings
        flag = next((s for s in strings if s.startswith("--")), strings[0])
        if isinstance(action, argparse._StoreConstAction | argparse._StoreTrueAction):
            if bool(value) != bool(action.default):
                argv.append(flag)
        elif isinstance(action, argparse._AppendAction):
            argv += [_joined(flag, item) for item in _items(value)]
        elif action.nargs in ("+", "*") or isinstance(action.nargs, int):
            argv += [flag, *(str(item) for item in _items(value))]
        else:
            argv.append(_joined(flag, value))
    return argv


def _joined(flag: str, value: Any) -> str:
    """``--flag=value``: one word, so that a value that begins with ``-`` is not read as an
    option."""
    return f"{flag}={value}"


def _items(value: Any) -> Sequence[Any]:
    return list(value) if isinstance(value, list | tuple) else [value]
