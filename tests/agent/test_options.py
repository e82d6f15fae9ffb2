"""Options defined once and command lines written by the parsers themselves
(``rfloc_agent.options``): what ``to_argv`` writes, each tool's parser reads back."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from radio_emulator.emulator.cli import build_parser as emulator_parser
from rfloc_agent.cli import build_parser as agent_parser
from rfloc_agent.options import MC_DRAWS, add_estimator_arguments, to_argv


def toy() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy")
    parser.add_argument("out")
    parser.add_argument("-n", "--count", type=int, default=3)
    parser.add_argument("--name")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--no-scenes", dest="scenes", action="store_false")
    parser.add_argument("--connect", action="append")
    parser.add_argument("--pair", nargs=2, type=float)
    return parser


@given(
    count=st.none() | st.integers(-5, 5),
    name=st.none() | st.text(st.characters(codec="ascii"), min_size=1),
    quiet=st.booleans(),
    scenes=st.booleans(),
    connect=st.none() | st.lists(st.sampled_from(["tcp/a:1", "tls/b:2"]), min_size=1),
    pair=st.none() | st.tuples(st.floats(0, 9), st.floats(0, 9)),  # nargs: no leading -
)
def test_what_to_argv_writes_the_parser_reads_back(count, name, quiet, scenes, connect, pair):
    values = dict(count=count, name=name, quiet=quiet, scenes=scenes, connect=connect, pair=pair)
    argv = to_argv(toy(), **values)
    assert "-n" not in argv  # the long spelling
    parsed = vars(toy().parse_args(["file", *argv]))
    for dest, value in values.items():
        want = toy().get_default(dest) if value is None else value
        got = parsed[dest]
        assert (list(got) if dest == "pair" and got is not None else got) == (
            list(want) if dest == "pair" and want is not None else want
        ), dest


def test_an_option_the_tool_does_not_have_fails_when_the_line_is_written():
    with pytest.raises(KeyError, match="toy has no option for colour, out"):
        to_argv(toy(), colour="red", out="positional")


def test_the_harness_lines_are_the_tools_own_flags():
    argv = to_argv(agent_parser(), robot_id=3, exit_at_end=True, connect=["tcp/127.0.0.1:7"])
    assert argv == ["--robot-id=3", "--exit-at-end", "--connect=tcp/127.0.0.1:7"]
    args = emulator_parser().parse_args(to_argv(emulator_parser(), clock_mode="realtime"))
    assert args.clock_mode == "realtime"  # the emulator spells it --mode
    assert to_argv(emulator_parser(), stats_json=Path("s.json")) == ["--stats-json=s.json"]
    # a value that begins with "-" is one word, not read as an option
    assert (
        agent_parser()
        .parse_args(["--robot-id=1", *to_argv(agent_parser(), tof_bias=-0.1)])
        .tof_bias
        == -0.1
    )


def test_the_estimator_options_are_one_definition_with_the_tools_defaults():
    tool, agent = argparse.ArgumentParser(), argparse.ArgumentParser()
    add_estimator_arguments(tool)
    add_estimator_arguments(agent, config_file=True)
    unset = {"ranging_schedule": None, "tof_bias": None, "range_offsets": None}
    assert vars(tool.parse_args([])) == {"profile": None, "mc_draws": MC_DRAWS, **unset}
    assert vars(agent.parse_args([])) == {"profile": None, "mc_draws": None, **unset}


def test_the_estimator_config_follows_the_runs_radio():
    """On measured ranges: the uwb profile and an uncalibrated ToF bias unless the options
    say otherwise; on the emulated radio the profile's own defaults."""
    from rfloc_agent.estimator.ranging import EMULATED_TOF_BIAS_M
    from rfloc_agent.options import estimator_config

    tool = argparse.ArgumentParser()
    add_estimator_arguments(tool)
    emulated = estimator_config(tool.parse_args([]))
    assert emulated.profile == "improved" and emulated.ranging.tof_bias_m == EMULATED_TOF_BIAS_M
    measured = estimator_config(tool.parse_args([]), measured_ranges=True)
    assert measured.profile == "uwb" and measured.ranging.tof_bias_m == 0.0
    assert measured.online_offsets and not emulated.online_offsets
    chosen = estimator_config(
        tool.parse_args(["--profile", "paper", "--tof-bias", "0.1"]), measured_ranges=True
    )
    assert chosen.profile == "paper" and chosen.ranging.tof_bias_m == 0.1
