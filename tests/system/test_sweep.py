"""``rfloc sweep`` end to end (``radio_emulator/sweep``): a small study's rows are the same on a
local pool, on a real Dask cluster (a ``LocalCluster`` of two worker processes) and from
``rfloc sim`` run on each cell by hand; a worker killed mid-study, a failing cell and Ctrl-C
lose nothing; a changed study is refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from radio_emulator.evaluation import sim_cli
from radio_emulator.sweep import cli
from radio_emulator.sweep.engines import DaskCluster, LocalPool
from radio_emulator.sweep.study import load_study
from radio_emulator.sweep.table import ResultsTable, engine_dependent, flatten

STUDY = """
[study]
name = "small"
seeds = 2
figures = ["mean_error_m", "coverage.3"]

[settings]
scenario = "paper"
runs = 1
duration = 4
warmup = 1
mc-draws = 5

[axes]
delivery = [0.6, 1.0]
profile = ["paper", "improved"]
"""
CELLS = 8
TRUTH = "t,robot,x,y\n" + "".join(
    f"{t},{r},{x + 0.1 * t},{y}\n"
    for t in range(6)
    for r, x, y in ((1, 0, 0), (2, 4, 0), (3, 0, 3))
)
"""A 6-s trajectory of three robots, robot 1 moving (a cell's file of its own)."""
WAIT_S = 240.0
"""The longest any wait of these tests lasts [s]."""


def _same(row: dict) -> dict:
    """A row without the columns that depend on where and how fast it ran."""
    return {k: v for k, v in row.items() if not engine_dependent(k)}


def _by_cell(rows: list[dict]) -> dict[str, dict]:
    return {r["cell_key"]: _same(r) for r in rows}


@pytest.fixture(scope="module")
def study_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("study") / "small.toml"
    path.write_text(textwrap.dedent(STUDY), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def local_rows(study_file, tmp_path_factory) -> dict[str, dict]:
    out = tmp_path_factory.mktemp("local")
    assert cli.main([str(study_file), "--out", str(out), "--jobs", "2", "--no-progress"]) == 0
    rows = ResultsTable(out / cli.RESULTS).rows
    assert len(rows) == CELLS and all(r["status"] == "ok" for r in rows)
    assert (out / cli.SUMMARY).exists()
    assert {p.name for p in (out / cli.FIGURES).iterdir()} == {
        "mean_error_m-vs-delivery.png",
        "coverage.3-vs-delivery.png",
    }
    return _by_cell(rows)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
    )
    try:
        yield cluster
    finally:
        cluster.close(timeout=60)


def _worker_pids(address: str, busy: bool = False) -> dict[str, int]:
    """The cluster's worker processes by address (``busy``: only those running a cell)."""
    from distributed import Client

    with Client(address, timeout=60, set_as_default=False) as client:
        pids = client.run(os.getpid)
        if busy:
            running = client.processing()
            pids = {a: p for a, p in pids.items() if running.get(a)}
        return pids


def test_the_rows_are_the_same_on_dask_on_the_local_pool_and_by_hand(
    study_file, local_rows, cluster, tmp_path
):
    out = tmp_path / "dask"
    argv = [str(study_file), "--out", str(out), "--scheduler", cluster.scheduler_address]
    assert cli.main([*argv, "--no-progress"]) == 0
    rows = _by_cell(ResultsTable(out / cli.RESULTS).rows)
    for key, row in rows.items():
        assert {k: v for k, v in row.items() if v != local_rows[key].get(k)} == {}, key
    assert rows == local_rows
    # rfloc sim on each cell's command line, by hand (the first as its own process, the rest
    # through the command's main): the row holds its report, field for field
    for k, cell in enumerate(load_study(study_file).cells):
        report = tmp_path / f"{cell.key}.json"
        argv = [*cell.argv, "--no-progress", "--report-json", str(report)]
        if k == 0:
            done = subprocess.run(
                [sys.executable, "-m", "radio_emulator.evaluation.sim_cli", *argv],
                capture_output=True,
                text=True,
                timeout=WAIT_S,
                check=False,
            )
            assert done.returncode == 0, done.stderr
        else:
            assert sim_cli.main(argv) == 0
        fields = flatten(json.loads(report.read_text()))
        row = local_rows[cell.key]
        assert row["command"] == cell.command
        assert {k: row[k] for k in fields if not engine_dependent(k)} == {
            k: v for k, v in fields.items() if not engine_dependent(k)
        }


def _kill_the_other_worker(pids_of, kill_log: list[int]):
    """An ``on_row`` that, at the first row, kills a worker other than the one that sent it
    (so, one in the middle of a cell)."""
    rows: list[dict] = []

    def on_row(row: dict) -> None:
        rows.append(row)
        if not kill_log:
            finished = int(row["worker"].rsplit(":", 1)[1])
            victim = next(p for p in pids_of() if p != finished)
            os.kill(victim, signal.SIGKILL)
            kill_log.append(victim)

    return rows, on_row


def test_a_dask_worker_killed_mid_study_loses_no_cell(study_file, local_rows, cluster):
    cells = load_study(study_file).cells
    killed: list[int] = []
    address = cluster.scheduler_address
    rows, on_row = _kill_the_other_worker(lambda: _worker_pids(address, busy=True).values(), killed)
    DaskCluster(address).run(cells, on_row)
    assert len(killed) == 1 and killed[0] not in _worker_pids(address).values()
    assert len(rows) == CELLS and all(r["status"] == "ok" for r in rows)
    assert _by_cell(rows) == local_rows


def _spawned() -> set[int]:
    """The worker processes this process has spawned (``multiprocessing``'s, not its resource
    tracker)."""
    return {
        p.pid
        for p in psutil.Process().children(recursive=True)
        if "spawn_main" in " ".join(p.cmdline()) and "resource_tracker" not in " ".join(p.cmdline())
    }


def test_a_local_worker_killed_mid_study_loses_no_cell(study_file, local_rows):
    cells = load_study(study_file).cells
    killed: list[int] = []
    others = _spawned()  # the Dask cluster's workers, say
    rows, on_row = _kill_the_other_worker(lambda: _spawned() - others, killed)
    pool = LocalPool(2)
    pool.run(cells, on_row)
    assert len(killed) == 1 and pool.restarts == 1
    assert len(rows) == CELLS and all(r["status"] == "ok" for r in rows)
    assert _by_cell(rows) == local_rows


def test_a_cell_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path):
    (tmp_path / "a.csv").write_text(TRUTH)
    (tmp_path / "b.csv").write_text(TRUTH)
    path = tmp_path / "files.toml"
    path.write_text('[settings]\nwarmup = 0\n[axes]\ntrajectory = ["a.csv", "b.csv"]\n')
    cells = load_study(path).cells
    (tmp_path / "b.csv").unlink()  # gone from this worker after the study was checked
    rows: list[dict] = []
    LocalPool(1).run(cells, rows.append)
    ok, failed = sorted(rows, key=lambda r: r["cell"])
    assert ok["status"] == "ok" and ok["samples"] > 0
    assert failed["status"] == "failed" and "b.csv" in failed["error"]
    assert failed["command"] == cells[1].command


def _rows_in(path: Path) -> int:
    try:
        return max(len(path.read_text().splitlines()) - 1, 0)
    except FileNotFoundError:
        return 0


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_stop_keeps_every_finished_row_and_a_re_run_skips_them(
    study_file, local_rows, tmp_path, stop
):
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "radio_emulator.sweep.cli", str(study_file), "--out", str(out)]
    argv += ["--jobs", "1", "--no-progress"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + WAIT_S
        while _rows_in(out / cli.RESULTS) < 3 and proc.poll() is None:
            assert time.monotonic() < deadline, "the sweep wrote no rows in time"
            time.sleep(0.05)
        workers = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(stop)
        output, _ = proc.communicate(timeout=WAIT_S)
        _, alive = psutil.wait_procs(workers, timeout=30)
        assert not alive, "the sweep left worker processes behind"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 130, output
    kept = ResultsTable(out / cli.RESULTS).rows
    assert 3 <= len(kept) < CELLS and all(r["status"] == "ok" for r in kept)
    assert "interrupted" in output
    again = subprocess.run(argv, capture_output=True, text=True, timeout=WAIT_S, check=False)
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} {cli.DONE}, {CELLS - len(kept)} to run" in again.stderr
    rows = ResultsTable(out / cli.RESULTS).rows
    assert len(rows) == CELLS and _by_cell(rows) == local_rows


def test_a_changed_study_is_refused_naming_what_changed(study_file, tmp_path, capsys):
    out = tmp_path / "out"
    one = tmp_path / "one.toml"
    text = textwrap.dedent(STUDY).replace("seeds = 2", "seeds = 1").replace("[0.6, 1.0]", "[1.0]")
    one.write_text(text.replace('["paper", "improved"]', '["paper"]'))
    assert cli.main([str(one), "--out", str(out), "--jobs", "1", "--no-progress"]) == 0
    one.write_text(text.replace('["paper", "improved"]', '["improved"]'))
    assert cli.main([str(one), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "the study changed" in err and "axes.profile: ['paper'] -> ['improved']" in err
    assert len(ResultsTable(out / cli.RESULTS).rows) == 1  # the rows are untouched


def test_a_scheduler_out_of_reach_is_a_clear_error(study_file):
    from radio_emulator.sweep.engines import EngineError
    from radio_emulator.tools.harness import free_port

    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    with pytest.raises(EngineError, match=f"cannot reach the Dask scheduler at {address}"):
        DaskCluster(address, timeout_s=2.0).run(load_study(study_file).cells, print)


def test_retry_failed_runs_the_failed_cells_again(tmp_path):
    (tmp_path / "a.csv").write_text(TRUTH)
    path = tmp_path / "files.toml"
    path.write_text('[settings]\nwarmup = 0\ntrajectory = "a.csv"\n[axes]\ndelivery = [0.8, 1.0]\n')
    study = load_study(path)
    out = tmp_path / "out"
    (tmp_path / "a.csv").unlink()  # the first sweep's cells fail
    cli._open_output(out, study)
    table = ResultsTable(out / cli.RESULTS)
    LocalPool(1).run(study.cells, table.append)
    assert [r["status"] for r in table.rows] == ["failed", "failed"]
    (tmp_path / "a.csv").write_text(TRUTH)
    argv = [str(path), "--out", str(out), "--jobs", "1", "--no-progress"]
    assert cli.main(argv) == 1  # skipped: their rows say failed
    assert len(ResultsTable(out / cli.RESULTS).rows) == 2
    assert cli.main([*argv, "--retry-failed"]) == 0
    rows = ResultsTable(out / cli.RESULTS).rows
    assert [r["status"] for r in rows] == ["failed", "failed", "ok", "ok"]
    summary = (out / cli.SUMMARY).read_text().splitlines()
    assert len(summary) == 3 and all(",1,0," in line for line in summary[1:])  # 1 seed, 0 failed
