"""Memory of a long run: every process's resident memory over time (``docs/design.md`` §5,
bounded memory), in realtime or lockstep, with either kernel backend.

A team of ``--robots`` agents and the emulator runs in each of ``--modes`` with each of
``--backends`` (default: all four): ``--realtime-minutes`` (default 30) of realtime, and
``--lockstep-minutes`` (default 50: 60000 slots) of virtual time in lockstep, as fast as it
goes. Every ``--every-s`` of wall time the resident set size (``VmRSS`` of
``/proc/<pid>/status``) of each process is sampled and printed as a row; ``numba`` runs every
process on numba's just-in-time kernels instead of the native module. Target: no process's
memory grows by more than ``--growth-mb`` (default 8 MB) from the sample at ``--settle-min`` of
wall time (default 5 minutes in realtime, 1 in lockstep: the start-up, the kernels' loading and
Zenoh's buffers are done) to the run's final clock (after it, the emulator reads its scores
back for the report: the run's data, not growth); the table also gives each process's growth
projected to one hour of wall time. Exits 1 when a target is missed or a run fails.

Usage: ``python benchmarks/bench_soak.py [--modes lockstep] [--backends numba]
[--realtime-minutes M] [--robots N]``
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
    parser.add_argument(
        "--modes", default="realtime,lockstep", help="comma-separated: realtime, lockstep"
    )
    parser.add_argument(
        "--backends", default="native,numba", help="comma-separated: the processes' kernels"
    )
    lengths = {
        "--realtime-minutes": (30.0, "length of a realtime run [min]"),
        "--lockstep-minutes": (50.0, "virtual length of a lockstep run [min] (50: 60000 slots)"),
    }
    for flag, (minutes, text) in lengths.items():
        parser.add_argument(flag, type=float, default=minutes, help=text)
    parser.add_argument("--robots", type=int, default=5)
    parser.add_argument(
        "--every-s", type=float, help="sampling period [s] (realtime 60, lockstep 10)"
    )
    parser.add_argument(
        "--settle-min", type=float, help="growth counted from [wall min] (realtime 5, lockstep 1)"
    )
    parser.add_argument("--growth-mb", type=float, default=8.0, help="largest growth allowed [MB]")
    args = parser.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    backends = [b for b in args.backends.split(",") if b]
    if not set(modes) <= {"realtime", "lockstep"} or not set(backends) <= {"native", "numba"}:
        parser.error("--modes takes realtime and lockstep, --backends native and numba")
    verdicts = []
    for mode in modes:
        for backend in backends:
            realtime = mode == "realtime"
            ok = soak(
                mode,
                backend,
                args.realtime_minutes if realtime else args.lockstep_minutes,
                args.robots,
                args.every_s if args.every_s is not None else (60.0 if realtime else 10.0),
                args.settle_min if args.settle_min is not None else (5.0 if realtime else 1.0),
                args.growth_mb,
            )
            verdicts.append((mode, backend, ok))
            print()
    print("mode      backend  verdict")
    for mode, backend, ok in verdicts:
        print(f"{mode:<9} {backend:<8} {'ok' if ok else 'MISSED'}")
    return 0 if all(ok for *_, ok in verdicts) else 1


def soak(
    mode: str,
    backend: str,
    minutes: float,
    robots_n: int,
    every_s: float,
    settle_min: float,
    growth_mb: float,
) -> bool:
    """One run: its memory table and growth; True when every process met the target."""
    seconds = minutes * 60.0
    emulator = EmulatorOptions(
        scenario="paper", duration_s=seconds, robots=robots_n, mode=mode, log_level="error"
    )
    robots = range(1, robots_n + 1)
    agents = [AgentOptions(r, range_timeout_s=0.03, log_level="error") for r in robots]
    rows: list[tuple[float, float, dict[str, float | None]]] = []
    env = dict(os.environ, RFLOC_NATIVE="0" if backend == "numba" else "1")
    with (
        tempfile.TemporaryDirectory() as tmp,
        Team(Path(tmp), emulator, agents, cwd=ROOT, env=env) as team,
    ):
        procs = dict(team.processes)
        names = list(procs)
        print(
            f"{mode.capitalize()}, {robots_n} robots, {minutes:g} min of virtual time "
            f"({round(seconds / 0.05)} slots), {backend} kernels; resident memory [MB]"
        )
        print(f"{'t [min]':>8} " + " ".join(f"{n:>9}" for n in names), flush=True)
        start = time.monotonic()
        while team.emulator.poll() is None:
            t = (time.monotonic() - start) / 60.0
            sample = {n: rss_mb(p.pid) for n, p in procs.items()}
            rows.append((t, time.time(), sample))
            shown = " ".join(
                f"{v:>9.1f}" if v is not None else f"{'-':>9}" for v in sample.values()
            )
            print(f"{t:>8.1f} {shown}", flush=True)
            deadline = time.monotonic() + every_s
            while time.monotonic() < deadline and team.emulator.poll() is None:
                time.sleep(0.5)
            if time.monotonic() - start > seconds + 300:
                print("the run did not end in time", file=sys.stderr)
                return False
        done = team.wait(120.0, agent_timeout_s=60.0)
    if done.failed or done.emulator_stats is None:
        print(f"the run failed: {done.exit_codes}", file=sys.stderr)
        return False
    stats = done.emulator_stats
    final_clock = stats["first_clock_unix"] + stats["run_wall_s"]
    settled = [(t, s) for t, unix, s in rows if t >= settle_min and unix <= final_clock]
    if len(settled) < 2:
        print(f"too short to judge: fewer than 2 samples after {settle_min:g} min")
        return False
    (t0, first), (t1, last) = settled[0], settled[-1]
    print()
    print(f"growth from {t0:.1f} to {t1:.1f} min (target <= {growth_mb:g} MB)")
    print(f"{'process':>10} {'at start':>9} {'at end':>9} {'growth':>8} {'per hour':>9}  verdict")
    ok = True
    for name in names:
        if first[name] is None or last[name] is None:
            print(f"{name:>10} (exited early)  MISSED")
            ok = False
            continue
        growth = last[name] - first[name]
        hit = growth <= growth_mb
        ok &= hit
        per_hour = growth / max(t1 - t0, 1e-9) * 60.0
        print(
            f"{name:>10} {first[name]:>9.1f} {last[name]:>9.1f} {growth:>8.1f} {per_hour:>9.1f}  "
            f"{'ok' if hit else 'MISSED'}"
        )
    lat = stats["latency"].get("all", {})
    median, p99 = lat.get("median_ms", float("nan")), lat.get("p99_ms", float("nan"))
    print(
        f"\n{stats['slots']} slots in {stats['wall_s']:.0f} s; estimate latency median "
        f"{median:.2f} ms, p99 {p99:.2f} ms; late estimates {stats['late_estimates_realtime']}"
    )
    return ok


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
