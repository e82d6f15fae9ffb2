"""Bad options on every verb: one line naming what is wrong and exit 2, when the options are
parsed -- before any run, any Zenoh session, any file written (``rfloc_agent/argtypes.py``) --
never a traceback. Also ``rfloc --version``, a closed output pipe and the old scripts."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from radio_emulator.command import COMMANDS, LEGACY_SCRIPTS, RECORDING, legacy, main

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 60.0


def _cases(tmp: Path) -> list[tuple[list[str], str, str]]:
    """(argv, option named in the error, what the error says): a folder where a file goes
    (``folder``, ``movie.gif``), a file where a folder goes (``file.txt``), a place under a
    file, a number out of range, a bad suffix."""
    folder = tmp / "folder"
    file = tmp / "file.txt"
    under_file = str(file / "x.json")
    f, d = str(folder), str(file)
    mcap = str(tmp / "run.mcap")
    return [
        (["sim", "--report-json", f], "--report-json", "is a folder, not a file"),
        (["sim", "--report-json", under_file], "--report-json", "is not a folder"),
        (["sim", "--plots", d], "--plots", "is a file, not a folder"),
        (["sim", "--warmup", "-5"], "--warmup", "must be >= 0"),
        (["sim", "--duration", "nan"], "--duration", "must be > 0"),
        (["sim", "--robots", "2"], "--robots", "must be >= 3"),
        (["sim", "--jobs", "0"], "--jobs", "must be >= 1"),
        (["sim", "--runs", "0"], "--runs", "must be >= 1"),
        (["sim", "--delivery", "1.5"], "--delivery", "must be in [0, 1]"),
        (["sim", "--seed", "x"], "--seed", "must be an integer"),
        (["launch", "--out", d], "--out", "is a file, not a folder"),
        (["launch", "--record", d], "--record", "is a file, not a folder"),
        (["launch", "--deadline-s", "0"], "--deadline-s", "must be > 0"),
        (["launch", "--port", "70000"], "--port", "1 to 65535"),
        (["launch", "--view", "0"], "--view", "1 to 65535"),
        (["launch", "--report-json", f], "--report-json", "is a folder, not a file"),
        (["emulator", "--warmup", "-1"], "--warmup", "must be >= 0"),
        (["emulator", "--join-timeout-s", "-1"], "--join-timeout-s", "must be > 0"),
        (["emulator", "--stats-json", f], "--stats-json", "is a folder, not a file"),
        (["emulator", "--samples-out", f], "--samples-out", "is a folder, not a file"),
        (["agent", "--robot-id", "1", "--range-timeout-s", "-1"], "--range-timeout-s",
         "must be > 0"),
        (["agent", "--robot-id", "1", "--claim-wait-s", "-1"], "--claim-wait-s", "must be >= 0"),
        (["agent", "--robot-id", "1", "--stats-json", f], "--stats-json", "is a folder"),
        (["calibrate", "--scenario", "tiers4-static", "--out", f], "--out", "is a folder"),
        (["animate", "--simulate", "paper", str(tmp / "x.txt")], "out", "must end in .gif or .mp4"),
        (["animate", "--simulate", "paper", str(tmp / "movie.gif")], "out", "is a folder"),
        (["animate", "--simulate", "paper", "a.gif", "--every", "0"], "--every", "must be >= 1"),
        (["animate", "--simulate", "paper", "a.gif", "--frame-png", "a.jpg"], "--frame-png",
         "must end in .png"),
        (["recording", "report", mcap, "--report-json", f], "--report-json", "is a folder"),
        (["recording", "report", mcap, "--plots", d], "--plots", "is a file"),
        (["recording", "record", f], "out", "is a folder, not a file"),
        (["recording", "record", mcap, "--wait-s", "0"], "--wait-s", "must be > 0"),
        (["recording", "to-ros2", mcap, d], "out", "is a file, not a folder"),
        (["recording", "to-ros2", mcap, str(tmp)], "out", "holds files but no metadata.yaml"),
        (["recording", "to-ros2", mcap, "."], "out", "is this folder or one above it"),
        (["sim", "--report-json", str(tmp / "new") + "/"], "--report-json", "is a folder"),
        (["sim", "--mc-draws", "1"], "--mc-draws", "must be >= 2"),
        (["sim", "--tof-bias", "nan"], "--tof-bias", "must be a finite number"),
        (["recording", "replay", mcap, "--speed", "-1"], "--speed", "must be >= 0"),
        (["certs", d, "--robots", "1", "--address", "x"], "folder", "is a file, not a folder"),
        (["certs", f, "--robots", "1", "--address", "x", "--days", "0"], "--days",
         "must be >= 1"),
        (["sweep", "study.toml", "--out", d], "--out", "is a file, not a folder"),
        (["sweep", "study.toml", "--jobs", "0"], "--jobs", "must be >= 1"),
    ]  # fmt: skip


VERBS = {" ".join(argv[:2] if argv[0] == "recording" else argv[:1]) for argv, *_ in _cases(Path())}


def test_every_verb_that_writes_or_takes_a_number_is_in_the_table():
    writers = {"sim", "launch", "emulator", "agent", "calibrate", "animate", "sweep"}
    writers |= {f"recording {v}" for v in ("report", "record", "to-ros2")}
    assert writers <= VERBS
    writers |= {"certs", "recording replay"}
    assert writers <= VERBS
    named = set(COMMANDS) | {f"recording {v}" for v in RECORDING}
    assert VERBS <= named


@pytest.mark.parametrize("index", range(len(_cases(Path()))))
def test_a_bad_option_is_one_line_and_exit_2_before_any_work(index, tmp_path, capsys):
    (tmp_path / "folder").mkdir()
    (tmp_path / "movie.gif").mkdir()
    (tmp_path / "file.txt").write_text("")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    argv, option, says = _cases(tmp_path)[index]
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    verb = " ".join(argv[:2] if argv[0] == "recording" else argv[:1])
    assert err[-1].startswith(f"rfloc {verb}: error: argument {option}"), err[-1]
    assert says in err[-1] and "Traceback" not in captured.err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written


def test_a_good_output_path_is_taken_even_where_its_folders_do_not_exist_yet(tmp_path):
    from rfloc_agent.argtypes import output_dir, output_file, replaced_dir

    assert output_file()(str(tmp_path / "a" / "b" / "report.json")) == tmp_path / "a/b/report.json"
    assert output_dir(str(tmp_path / "plots" / "run1")) == tmp_path / "plots/run1"
    assert output_dir(str(tmp_path)) == tmp_path
    assert not (tmp_path / "a").exists()  # checking makes nothing
    existing = tmp_path / "old.json"
    existing.write_text("{}")
    assert output_file()(str(existing)) == existing  # replaced
    assert output_file()("~/r.json") == Path.home() / "r.json"
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("")
    (bag / "bag_0.mcap").write_text("")
    assert replaced_dir("metadata.yaml")(str(bag)) == bag  # an earlier bag is replaced


def test_version_is_the_installed_packages(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert out == f"rfloc {project['version']}"


@pytest.mark.parametrize("argv", [["--help"], ["kernels", "--help"], ["sim", "--help"]])
def test_a_closed_output_pipe_ends_the_command_quietly(argv):
    """``rfloc … --help | head -1``: the reader is gone before the help is written (stdout
    buffered, as on a user's shell)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run(
            [sys.executable, "-c", "import sys; from radio_emulator.command import main; "
             f"sys.exit(main({argv!r}))"],
            stdout=write, stderr=subprocess.PIPE, text=True, timeout=TIMEOUT_S, env=env,
        )  # fmt: skip
    finally:
        os.close(write)
    assert done.returncode == 1 and done.stderr == "", done.stderr


def test_the_old_scripts_run_their_command_after_a_notice(capsys):
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    old = {name for name, target in scripts.items() if target == "radio_emulator.command:legacy"}
    assert old == set(LEGACY_SCRIPTS)
    assert {"rfloc", "rfloc-agent", "radio-emulator"} == set(scripts) - old
    for name, words in LEGACY_SCRIPTS.items():
        with pytest.raises(SystemExit) as done:
            legacy(["--help"], script=name)
        assert done.value.code == 0
        captured = capsys.readouterr()
        assert (
            captured.err
            == f"{name}: deprecated, use 'rfloc {' '.join(words)}' (the same options)\n"
        )
        assert re.match(rf"usage: rfloc {' '.join(words)}\b", captured.out)
    assert legacy([], script="rfloc-nothing") == 2
