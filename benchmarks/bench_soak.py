"""Memory of a long run: every process's resident memory over time (``docs/design.md`` §5,
bounded memory), in realtime or lockstep, with either kernel backend.

A team of ``--robots`` agents and the emulator runs ``--minutes`` of virtual time (default 30;
in ``--mode lockstep`` as fast as it goes: ``--minutes 50`` is 60000 slots); every
``--every-s`` of wall time the resident set size (``VmRSS`` of ``/proc/<pid>/status``) of each
process is sampled and printed as a row. ``--backend numba`` runs every process on numba's
just-in-time kernels instead of the native module. Target: no process's memory grows by more
than ``--growth-mb`` (default 8 MB) from the sample at ``--settle-min`` of wall time (default
5 minutes in realtime, 1 in lockstep: the start-up, the kernels' loading and Zenoh's buffers
are done) to the end; the table also gives each process's growth projected to one hour of wall
time. Exits 1 when the target is missed or the run fails.

Usage: ``python benchmarks/bench_soak.py [--minutes M] [--robots N] [--mode lockstep]
[--backend numba]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team  # noqa: E402


def rss_mb(pid: int) -> float | None:
    """Resident set size of process ``pid`` [MB], None once it has gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="length of the run [min]")
    parser.add_argument("--robots", type=int, default=5)
    parser.add_argument("--every-s", type=float, default=60.0, help="sampling period [s]")
    parser.add_argument(
        "--settle-min", type=float, help="growth counted from [wall min] (realtime 5, lockstep 1)"
    )
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument(
        "--backend", choices=("native", "numba"), default="native", help="the processes' kernels"
    )
    parser.add_argument("--growth-mb", type=float, default=8.0, help="largest growth allowed [MB]")
    args = parser.parse_args(argv)
    if args.settle_min is None:
        args.settle_min = 5.0 if args.mode == "realtime" else 1.0
    if args.backend == "numba":
        os.environ["RFLOC_NATIVE"] = "0"  # this process's preparation and every child's
    seconds = args.minutes * 60.0
    emulator = EmulatorOptions(
        scenario="paper", duration_s=seconds, robots=args.robots, mode=args.mode, log_level="error"
    )
    robots = range(1, args.robots + 1)
    agents = [AgentOptions(r, range_timeout_s=0.03, log_level="error") for r in robots]
    rows: list[tuple[float, dict[str, float | None]]] = []
    with tempfile.TemporaryDirectory() as tmp, Team(Path(tmp), emulator, agents, cwd=ROOT) as team:
        procs = dict(team.processes)
        names = list(procs)
        print(
            f"{args.mode.capitalize()}, {args.robots} robots, {args.minutes:g} min of virtual "
            f"time ({round(seconds / 0.05)} slots), {args.backend} kernels; resident memory [MB]"
        )
        print(f"{'t [min]':>8} " + " ".join(f"{n:>9}" for n in names), flush=True)
        start = time.monotonic()
        while team.emulator.poll() is None:
            t = (time.monotonic() - start) / 60.0
            sample = {n: rss_mb(p.pid) for n, p in procs.items()}
            rows.append((t, sample))
            shown = " ".join(
                f"{v:>9.1f}" if v is not None else f"{'-':>9}" for v in sample.values()
            )
            print(f"{t:>8.1f} {shown}", flush=True)
            deadline = time.monotonic() + args.every_s
            while time.monotonic() < deadline and team.emulator.poll() is None:
                time.sleep(0.5)
            if time.monotonic() - start > seconds + 300:
                print("the run did not end in time", file=sys.stderr)
                return 1
        done = team.wait(120.0, agent_timeout_s=60.0)
    if done.failed or done.emulator_stats is None:
        print(f"the run failed: {done.exit_codes}", file=sys.stderr)
        return 1
    settled = [(t, s) for t, s in rows if t >= args.settle_min]
    if len(settled) < 2:
        print(f"too short to judge: fewer than 2 samples after {args.settle_min:g} min")
        return 1
    (t0, first), (t1, last) = settled[0], settled[-1]
    print()
    print(f"growth from {t0:.1f} to {t1:.1f} min (target <= {args.growth_mb:g} MB)")
    print(f"{'process':>10} {'at start':>9} {'at end':>9} {'growth':>8} {'per hour':>9}  verdict")
    ok = True
    for name in names:
        if first[name] is None or last[name] is None:
            print(f"{name:>10} (exited early)  MISSED")
            ok = False
            continue
        growth = last[name] - first[name]
        hit = growth <= args.growth_mb
        ok &= hit
        per_hour = growth / max(t1 - t0, 1e-9) * 60.0
        print(
            f"{name:>10} {first[name]:>9.1f} {last[name]:>9.1f} {growth:>8.1f} {per_hour:>9.1f}  "
            f"{'ok' if hit else 'MISSED'}"
        )
    stats = done.emulator_stats
    lat = stats["latency"].get("all", {})
    median, p99 = lat.get("median_ms", float("nan")), lat.get("p99_ms", float("nan"))
    print(
        f"\n{stats['slots']} slots in {stats['wall_s']:.0f} s; estimate latency median "
        f"{median:.2f} ms, p99 {p99:.2f} ms; late estimates {stats['late_estimates_realtime']}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
