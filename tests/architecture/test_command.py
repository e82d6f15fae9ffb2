"""``rfloc <command>``: every command reaches its tool's ``main`` under its own name, unknown
commands are refused, and ``rfloc --help`` loads none of the tools."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

from radio_emulator.command import COMMANDS, RECORDING, Command, main

ALL = [(name, c) for name, c in COMMANDS.items() if isinstance(c, Command)] + [
    (f"recording {name}", c) for name, c in RECORDING.items()
]


def test_the_commands_are_the_tools_of_the_guide():
    assert set(COMMANDS) == {
        "agent", "emulator", "launch", "sim", "sweep", "view", "animate", "certs", "calibrate",
        "ros2", "recording", "kernels",
    }  # fmt: skip
    assert set(RECORDING) == {"record", "replay", "report", "to-ros2"}


@pytest.mark.parametrize(("name", "command"), ALL, ids=[n for n, _ in ALL])
def test_each_command_shows_its_help_under_its_rfloc_name(name, command, capsys):
    main_function = getattr(importlib.import_module(command.module), command.function)
    assert "prog" in inspect.signature(main_function).parameters
    with pytest.raises(SystemExit) as done:
        main([*name.split(), "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: rfloc {name}")


def test_an_unknown_command_is_refused_with_the_list(capsys):
    assert main(["simulate"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'simulate'" in err and "launch" in err
    assert main(["recording", "play"]) == 2
    assert "unknown command 'play'" in capsys.readouterr().err
    assert main([]) == 2


def test_a_command_returns_its_tools_exit_status(tmp_path, capsys):
    # a bad trajectory file: rfloc sim names the file and exits 2, as rfloc-sim does
    bad = tmp_path / "team.csv"
    bad.write_text("t,robot,x\n0,1,0\n")
    assert main(["sim", "--trajectory", str(bad), "--no-progress"]) == 2
    assert str(bad) in capsys.readouterr().err


def test_rfloc_help_loads_no_tool():
    code = (
        "import sys\n"
        "from radio_emulator.command import main\n"
        "main(['--help'])\n"
        "print(' '.join(sorted(sys.modules)), file=sys.stderr)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "commands:" in done.stdout
    loaded = set(done.stderr.split())
    assert "radio_emulator.command" in loaded
    heavy = {"numba", "zenoh", "numpy", "matplotlib", "rfloc_agent.estimator.jit"}
    assert not heavy & loaded, heavy & loaded
