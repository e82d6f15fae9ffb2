"""``rfloc-launch`` runs the paper scenario as processes and reports what the in-process
simulator reports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from reference import assert_same_report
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
    launched = tmp_path / "launch.json"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radio_emulator.tools.launch",
            *common,
            "--report-json",
            str(launched),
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
    reference = tmp_path / "sim.json"
    assert sim_main([*common, "--report-json", str(reference), "--no-progress"]) == 0
    a, b = json.loads(launched.read_text()), json.loads(reference.read_text())
    assert a["samples"] == b["samples"] > 0
    for key in (
        "mean_error_m",
        "median_error_m",
        "p90_error_m",
        "max_error_m",
        "rms_error_m",
        "nees_mean",
    ):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
        assert a["paper_frame"][key] == pytest.approx(b["paper_frame"][key], rel=1e-9), key
    assert a["nees_median"] == pytest.approx(b["nees_median"], rel=1e-9)
    assert a["coverage"] == b["coverage"]
    assert a["paper_frame"]["coverage"] == b["paper_frame"]["coverage"]
    for ra, rb in zip(a["per_run"], b["per_run"], strict=True):
        assert ra["all_links_measured_s"] == rb["all_links_measured_s"]
        assert ra["samples"] == rb["samples"]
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
