"""What ``rfloc sweep``'s engines cost and win (``docs/design.md`` §6.4).

1. **Speed-up**: a study of 40 cells (10 delivery rates x 2 profiles x 2 seeds, 1-2 s each)
   on 1 worker and on 2, alternated ``--rounds`` times in this run (these VMs drift by a tenth
   or more within minutes), on the local pool and (with Dask installed) on a Dask
   ``LocalCluster``. Target: the mean wall time on 2 workers at least 1.7x shorter than on 1.
2. **Overhead per cell**: cells of 5 s or more (``--overhead-duration`` simulated seconds) on a
   one-worker engine. A cell's engine time is the time between consecutive rows (the first row,
   which pays the worker's start, is left out: the time to it is printed apart); the overhead is
   that time over the simulator's own time for the cell, called directly in the worker
   (``sim_cli``'s parse, plan and simulate, as ``rfloc sim`` runs them), less one. Target:
   under 5 %. Beside it, the same cells called directly in this process, half before and half
   after the engine's run: a check that a worker runs the simulator as fast, within the
   machine's drift (a tenth or more within minutes on these VMs).

Exit status 1 when a target is missed.

Usage: ``python benchmarks/bench_sweep.py [--engines local,dask] [--overhead-cells N]``
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.evaluation.sim_cli import plan, simulate  # noqa: E402
from radio_emulator.sweep.engines import DaskCluster, LocalPool  # noqa: E402
from radio_emulator.sweep.study import load_study, sim_parser  # noqa: E402

PROFILER = "distributed.worker.profile.enabled"
PROFILE = False
"""Dask workers sample their own stacks every 10 ms by default, which slows a cell's Python by
about a tenth; the guide starts workers without it, and so does this benchmark
(``--dask-profiler`` measures them with it)."""
SPEEDUP_TARGET = 1.7
OVERHEAD_TARGET = 0.05
SPEED_STUDY = """
[study]
name = "bench-speed"
seeds = 2
[settings]
scenario = "paper"
runs = 1
duration = {duration}
warmup = 5
[axes]
delivery = [0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0]
profile = ["paper", "improved"]
"""
OVERHEAD_STUDY = """
[study]
name = "bench-overhead"
seeds = {seeds}
[settings]
scenario = "paper"
runs = 1
duration = {duration}
profile = "improved"
"""


def _study(tmp: Path, name: str, text: str):
    path = tmp / f"{name}.toml"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return load_study(path)


def _timed(engine, cells) -> tuple[float, list[float], list[dict]]:
    """Run ``cells`` on ``engine``: the wall time, each row's arrival time since the start,
    the rows."""
    rows: list[dict] = []
    arrivals: list[float] = []
    start = time.perf_counter()

    def on_row(row: dict) -> None:
        arrivals.append(time.perf_counter() - start)
        rows.append(row)

    engine.run(cells, on_row)
    failed = [r for r in rows if r["status"] != "ok"]
    if failed or len(rows) != len(cells):
        raise RuntimeError(f"the benchmark's cells failed: {failed[:1]}")
    return time.perf_counter() - start, arrivals, rows


def _engines(names: list[str], workers: int, cluster_of):
    for name in names:
        if name == "local":
            yield name, LocalPool(workers), None
        else:
            cluster = cluster_of(workers)
            yield name, DaskCluster(cluster.scheduler_address), cluster


def _local_cluster(workers: int):
    import dask
    from distributed import LocalCluster

    with dask.config.set({PROFILER: PROFILE}):
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address=None,
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--engines", default=None, help="local,dask (default: both, dask if installed)"
    )
    parser.add_argument(
        "--speed-duration", type=float, default=40.0, help="simulated s per speed-up cell"
    )
    parser.add_argument(
        "--overhead-duration", type=float, default=220.0, help="simulated s per overhead cell"
    )
    parser.add_argument("--overhead-cells", type=int, default=8)
    parser.add_argument(
        "--rounds", type=int, default=2, help="1- and 2-worker runs, alternated (default 2)"
    )
    parser.add_argument(
        "--parts", default="speedup,overhead", help="what to measure (default: both)"
    )
    parser.add_argument(
        "--dask-profiler", action="store_true", help="Dask workers with their stack profiler on"
    )
    args = parser.parse_args(argv)
    global PROFILE
    PROFILE = args.dask_profiler
    parts = args.parts.split(",")
    if args.engines is None:
        try:
            import distributed  # noqa: F401

            names = ["local", "dask"]
        except ImportError:
            names = ["local"]
    else:
        names = args.engines.split(",")
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        speed = _study(tmp, "speed", SPEED_STUDY.format(duration=args.speed_duration))
        cells = speed.cells
        if "speedup" in parts:
            print(f"speed-up: {len(cells)} cells of {args.speed_duration:g} simulated s")
            print(f"{'engine':<8}{'1 worker':>12}{'2 workers':>12}{'speed-up':>10}{'target':>9}")
        for name in names if "speedup" in parts else []:
            walls: dict[int, list[float]] = {1: [], 2: []}
            for _ in range(args.rounds):  # 1, 2, 1, 2, ...: the machine's drift on both
                for workers in (1, 2):
                    ((_, engine, cluster),) = _engines([name], workers, _local_cluster)
                    try:
                        walls[workers].append(_timed(engine, cells)[0])
                    finally:
                        if cluster is not None:
                            cluster.close(timeout=60)
            one, two = statistics.mean(walls[1]), statistics.mean(walls[2])
            gain = one / two
            met = gain >= SPEEDUP_TARGET
            ok &= met
            spread = ", ".join(f"{a / b:.2f}" for a, b in zip(walls[1], walls[2], strict=True))
            print(
                f"{name:<8}{one:11.1f}s{two:11.1f}s{gain:9.2f}x"
                f"{'>= 1.7x':>9} {'ok' if met else 'MISSED'}  (rounds: {spread})"
            )

        if "overhead" in parts:
            over = _study(
                tmp,
                "overhead",
                OVERHEAD_STUDY.format(seeds=args.overhead_cells, duration=args.overhead_duration),
            )
            parser_ = sim_parser()

            def direct(cells) -> list[float]:
                out = []
                for cell in cells:  # what rfloc sim does: its options parsed, planned, run
                    start = time.perf_counter()
                    a = parser_.parse_args(list(cell.argv))
                    simulate(a, plan(a, parser_))
                    out.append(time.perf_counter() - start)
                return out

            direct(over.cells[:1])  # the kernels loaded, as in a worker after its first cell
            print()
            print(
                f"overhead per cell: {len(over.cells)} cells of {args.overhead_duration:g} "
                "simulated s on one worker, against the same cells called directly in this "
                "process before and after"
            )
            print(
                f"{'engine':<8}{'per cell':>10}{'in worker':>11}{'overhead':>10}{'directly':>10}"
                f"{'vs direct':>11}{'first row':>11}{'target':>9}"
            )
            for name, engine, cluster in _engines(names, 1, _local_cluster):
                half = len(over.cells) // 2
                before = direct(over.cells[1 : half + 1])
                try:
                    _, arrivals, rows = _timed(engine, over.cells)
                finally:
                    if cluster is not None:
                        cluster.close(timeout=60)
                after = direct(over.cells[half + 1 :])
                per_cell = statistics.mean(b - a for a, b in itertools.pairwise(arrivals))
                inner = statistics.mean(
                    r["cell_wall_s"] for r in sorted(rows, key=lambda r: r["cell"])[1:]
                )
                directly = statistics.mean(before + after)
                overhead = per_cell / inner - 1
                met = overhead < OVERHEAD_TARGET
                ok &= met
                print(
                    f"{name:<8}{per_cell:9.2f}s{inner:10.2f}s{100 * overhead:9.1f}%"
                    f"{directly:9.2f}s{100 * (per_cell / directly - 1):10.1f}%"
                    f"{arrivals[0]:10.1f}s{'< 5%':>9} {'ok' if met else 'MISSED'}"
                )
    print()
    print("all met" if ok else "MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
