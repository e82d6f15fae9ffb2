"""``rfloc-launch`` runs the paper scenario as processes and reports what the in-process
simulator reports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from reference import WALL_FIELDS, assert_same_report
from teams import ROOT, prepare

from radio_emulator.evaluation.sim_cli import main as sim_main
from radio_emulator.tools.report_cli import main as report_main

LAUNCH_TIMEOUT_S = 900.0
RUNS = 3


def test_launcher_paper_scenario_report_equals_in_process_report(tmp_path, capsys):
    """The paper scenario's runs (5 robots; 3 runs x 100 s, one in each arena: the README's
    demo is 9 x 300 s, 10 minutes of CI on this machine) as processes, in lockstep, each run
    recorded: the report equals the in-process simulator's, and the report of the
    recordings alone equals the launcher's."""
    prepare()
    common = ["--scenario", "paper", "--seed", "5", "--runs", str(RUNS), "--duration", "100"]
    launched = launch(tmp_path, common)
    reference = tmp_path / "sim.json"
    assert sim_main([*common, "--report-json", str(reference), "--no-progress"]) == 0
    a, b = launched, json.loads(reference.read_text())
    assert a["samples"] == b["samples"] > 0
    # every figure equal to the last bit: the emulator scores a slot's estimates in the
    # simulator's order whatever order they arrived in
    assert _figures(a) == _figures(b)
    assert sorted(p.name for p in (tmp_path / "launch").iterdir()) == [
        f"run{r}" for r in range(RUNS)
    ]
    recordings = [tmp_path / "recordings" / f"run{r}.mcap" for r in range(RUNS)]
    recorded = tmp_path / "recorded.json"
    assert report_main([*map(str, recordings), "--report-json", str(recorded)]) == 0
    capsys.readouterr()
    from_recordings = json.loads(recorded.read_text())
    # the same numbers; the configuration is the emulator's (the agents' draws and the
    # launcher's process count are not on the wire), and the run index is per run
    assert from_recordings.pop("config")["seed"] == a.pop("config")["seed"] == 5
    assert_same_report(a, from_recordings)
    assert _figures(a) == _figures(from_recordings)


def launch(tmp_path, common: list[str]) -> dict:
    """The report of ``rfloc-launch`` with ``common`` options, each run recorded into
    ``tmp_path/recordings``, the launcher stopped by its process group in every path."""
    report = tmp_path / "launch.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radio_emulator.tools.launch",
            *common,
            "--report-json",
            str(report),
            "--out",
            str(tmp_path / "launch"),
            "--record",
            str(tmp_path / "recordings"),
            "--no-progress",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=LAUNCH_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=20)
    assert proc.returncode == 0, out
    return json.loads(report.read_text())


def _figures(report: dict) -> dict:
    """A report without its wall-clock fields and configuration (which say how it was run)."""
    if isinstance(report, dict):
        return {k: _figures(v) for k, v in report.items() if k not in (*WALL_FIELDS, "config")}
    if isinstance(report, list):
        return [_figures(v) for v in report]  # type: ignore[return-value]
    return report


def test_launcher_on_measured_ranges_scores_exactly_as_the_simulator(tmp_path, capsys):
    """The real UWB session (``tiers4``, 7 robots, 20 s of it) as 8 processes in lockstep:
    every ranging query takes a recorded exchange through the emulator, and the report equals
    the in-process simulator's to the last bit."""
    prepare()
    common = ["--scenario", "tiers4", "--duration", "20", "--warmup", "5"]
    launched = launch(tmp_path, common)
    reference = tmp_path / "sim.json"
    assert sim_main([*common, "--report-json", str(reference), "--no-progress"]) == 0
    capsys.readouterr()
    a, b = launched, json.loads(reference.read_text())
    assert a["profile"] == b["profile"] == "uwb"
    assert a["samples"] == b["samples"] > 0
    assert a["measurements"] == b["measurements"]
    assert a["measurements"]["radio"].startswith("ToF (recorded")
    assert _figures(a) == _figures(b)
    # the recording alone reports the same, measurements included
    recorded = tmp_path / "recorded.json"
    assert (
        report_main([str(tmp_path / "recordings" / "run0.mcap"), "--report-json", str(recorded)])
        == 0
    )
    from_recording = json.loads(recorded.read_text())
    assert from_recording["measurements"] == a["measurements"]
    assert _figures(from_recording) == _figures(a)
