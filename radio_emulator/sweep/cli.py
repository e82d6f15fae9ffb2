"""``rfloc sweep STUDY.toml``: a study's every cell run with the in-process simulator, locally
or on a Dask cluster, into an output folder (``docs/design.md`` §6.4):

* ``study.json``: what the rows depend on (every cell's command line), to tell a changed study;
* ``results.csv``: one row per cell, appended as each finishes (:mod:`.table`);
* ``summary.csv``: per setting, the mean and 95 % interval across seeds of each figure;
* ``figures/``: each figure against each axis, one line per profile.

Re-running into the same folder skips the cells already there (finished, or failed but with
``--retry-failed``, which runs those again and adds their new rows) and refuses a study whose
cells changed, naming what changed.

Exit codes: 0 when every cell finished; 1 when some failed (their errors are in the table);
2 for a bad study file or options, a changed study or a scheduler out of reach; 130 on Ctrl-C
or SIGTERM (finished rows kept).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from radio_emulator.sweep.study import StudyError, changed, load_study
from rfloc_agent.argtypes import add_log_level, int_at_least, output_dir

log = logging.getLogger("rfloc.sweep")

IDENTITY = "study.json"
RESULTS = "results.csv"
SUMMARY = "summary.csv"
FIGURES = "figures"
DONE = "cells already done"
"""In the log line that says how many cells a re-run skips (tests read it)."""


def build_parser(prog: str = "rfloc sweep") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Run a study (a grid of rfloc sim settings and seeds) locally or on a Dask "
        "cluster: a results table, a summary with 95 % intervals, and figures.",
    )
    parser.add_argument("study", type=Path, help="the study file (TOML)")
    parser.add_argument(
        "--out",
        type=output_dir,
        help="output folder (default: sweeps/<study name>, or sweeps/<name>-quick)",
    )
    parser.add_argument("--quick", action="store_true", help="the study's [quick] size")
    parser.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=os.cpu_count() or 1,
        help="worker processes of the local pool (default: the cores)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed cluster, e.g. tcp://HOST:8786 (needs rfloc[sweep])",
    )
    parser.add_argument(
        "--retry-failed",
        action="store_true",
        help="run again the cells whose rows say failed (their new rows are added after)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_log_level(parser)
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc sweep") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s: %(message)s")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    with _sigterm_as_ctrl_c():
        return _sweep(args, prog)


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """SIGTERM (a batch system's stop) raises KeyboardInterrupt, as Ctrl-C does, while the sweep
    runs (in the main thread; the previous handler is put back after)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _sweep(args: argparse.Namespace, prog: str) -> int:
    try:
        study = load_study(args.study, quick=args.quick)
    except StudyError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("sweeps") / (study.name + ("-quick" if study.quick else ""))
    try:
        table = _open_output(out, study)
    except (StudyError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    if args.scheduler:
        from radio_emulator.sweep.engines import DaskCluster

        try:
            engine = DaskCluster(args.scheduler)
        except RuntimeError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
    else:
        from radio_emulator.sweep.engines import LocalPool

        engine = LocalPool(min(args.jobs, len(study.cells)))
    done = {k for k, r in table.latest.items() if r["status"] == "ok" or not args.retry_failed}
    todo = [c for c in study.cells if c.key not in done]
    if table.recovered_torn_row:
        log.warning("%s: dropped a last row cut short (the sweep stopped while writing it)", out)
    if done:
        log.info("%s: %d %s, %d to run", out, len(study.cells) - len(todo), DONE, len(todo))
    log.info(
        "%s: %d cells (%d settings x %d seeds) on %s",
        study.name,
        len(study.cells),
        len(study.cells) // len(study.seeds),
        len(study.seeds),
        engine.describe() if todo else "nothing",
    )
    from radio_emulator.sweep.engines import EngineError

    try:
        interrupted = _run(engine, todo, table, len(study.cells), not args.no_progress)
    except EngineError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    latest_rows = table.latest
    failed = [r for r in latest_rows.values() if r["status"] != "ok"]
    _finish(study, table, out)
    if interrupted:
        left = len(study.cells) - len(latest_rows)
        print(
            f"{prog}: interrupted: {len(latest_rows)} of {len(study.cells)} cells are in "
            f"{out / RESULTS}; the same command runs the {left} left",
            file=sys.stderr,
        )
        return 130
    for row in failed:
        log.error("cell %s failed: %s  (%s)", row["cell"], row.get("error"), row["command"])
    print(f"results: {out / RESULTS}\nsummary: {out / SUMMARY}\nfigures: {out / FIGURES}")
    return 1 if failed else 0


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


def _open_output(out: Path, study):
    """The output folder's results table, after checking that the folder holds this study
    (or nothing yet)."""
    from radio_emulator.sweep.table import ResultsTable

    out.mkdir(parents=True, exist_ok=True)
    identity = out / IDENTITY
    if identity.exists():
        stored = json.loads(identity.read_text(encoding="utf-8"))
        differences = changed(stored, study)
        if differences:
            raise StudyError(
                study.path,
                None,
                f"the study changed since {out} was started ({'; '.join(differences)}): "
                "give another --out, or remove the folder",
            )
    else:
        if (out / RESULTS).exists():
            raise ValueError(f"{out} has results of an unknown study (no {IDENTITY})")
        identity.write_text(json.dumps(study.identity(), indent=1) + "\n", encoding="utf-8")
        shutil.copyfile(study.path, out / "study.toml")
    table = ResultsTable(out / RESULTS)
    known = {c.key for c in study.cells}
    strays = [r["cell"] for key, r in table.latest.items() if key not in known]
    if strays:
        raise ValueError(f"{out / RESULTS}: rows of cells not in the study: {strays[:5]}")
    return table


def _run(engine, cells, table, total: int, progress: bool) -> bool:
    """Run ``cells`` on ``engine``, each row appended as it comes; True if interrupted."""
    from tqdm import tqdm

    start = time.perf_counter()
    show = progress and sys.stderr.isatty()
    with tqdm(
        total=total, initial=total - len(cells), unit="cell", disable=not show, desc="sweep"
    ) as bar:
        finished = [total - len(cells)]

        def on_row(row: dict) -> None:
            table.append(row)
            bar.update(1)
            finished[0] += 1
            if not show:
                log.info(
                    "cell %d %s in %.1f s (%d of %d)",
                    row["cell"],
                    row["status"],
                    row.get("cell_wall_s") or 0.0,
                    finished[0],
                    total,
                )

        try:
            if cells:
                engine.run(cells, on_row)
        except KeyboardInterrupt:
            return True
    log.info("ran %d cells in %.1f s", len(cells), time.perf_counter() - start)
    return False


def _finish(study, table, out: Path) -> None:
    from radio_emulator.sweep.figures import write_figures
    from radio_emulator.sweep.table import summarise, write_summary

    summary = summarise(study, table.iter_rows())
    write_summary(out / SUMMARY, summary)
    if any(line["seeds"] for line in summary):
        write_figures(study, summary, out / FIGURES)


if __name__ == "__main__":
    sys.exit(main())
