"""Large teams: accuracy, calibration and cost of both profiles at n = 10, 15 and 20 robots.

Generated trajectories of the paper scenario (``--runs`` runs of ``--duration`` s per team
size, delivery 0.94, seed ``--seed``, default 400: not a seed the profiles were tuned on),
in-process simulator, least-squares frame, warm-up 10 s excluded. One row per team size and profile:
mean and p90 error, coverage at 1/2/3 sigma, mean NEES, RMS error over the bound with the
agents' own link variances (RMS/CRB) and with the links' actual errors (RMS/CRBa), the
simulator's speed and one agent's mean estimation time per slot. ``improved`` runs with its
own ranging schedule (``auto``: round robin in teams of fewer than 10 robots, the owner's most
uncertain link from 10 on) and, for comparison, with the others of ``--schedules``.

Targets (``improved``, every n): coverage within 5 points of 39.3 / 86.5 / 98.9 %, mean NEES
in [1.6, 2.6]; at n = 20 mean error <= 1.6 m and one agent's time per slot < 2 ms. Exits 1
when one is missed by a profile's own row; the other schedules' rows say their verdict too.

Usage: ``python benchmarks/bench_teams.py [--jobs N] [--runs N] [--duration S] [--sizes 10,15,20]
[--schedules auto,round-robin]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import to_markdown  # noqa: E402

from radio_emulator.evaluation.scoring import Samples, ideal_coverage, summarise  # noqa: E402
from radio_emulator.evaluation.simulation import run  # noqa: E402
from radio_emulator.world.scenarios import build_runs  # noqa: E402
from radio_emulator.world.spec import RunSpec  # noqa: E402
from rfloc_agent.estimator.profiles import AgentConfig, profile_class  # noqa: E402
from rfloc_agent.wire.tdma import RANGING_SCHEDULES  # noqa: E402

PROFILES = ("paper", "improved")
WARMUP_S = 10.0
COVERAGE_TOLERANCE = 0.05
NEES_RANGE = (1.6, 2.6)
MEAN_ERROR_AT_20_M = 1.6
SLOT_CPU_AT_20_MS = 2.0


def _one(job: tuple[RunSpec, str, str]) -> tuple[Samples, float, float]:
    spec, profile, schedule = job
    start = time.process_time()
    result = run(spec, AgentConfig(profile=profile, ranging_schedule=schedule))
    cpu = time.process_time() - start
    return result.samples, result.simulated_s / result.wall_s, cpu


def evaluate(n: int, profile: str, schedule: str, args, pool) -> dict:
    specs = build_runs("paper", args.runs, args.duration, args.seed, robots=n)
    parts = list(pool.map(_one, [(s, profile, schedule) for s in specs]))
    out = summarise(Samples.concatenate([p[0] for p in parts]), WARMUP_S)
    out["speed_x"] = sum(p[1] for p in parts) / len(parts)
    slots = sum(s.slots for s in specs)
    out["agent_ms_per_slot"] = 1e3 * sum(p[2] for p in parts) / (slots * n)  # the team's CPU
    return out


def verdict(n: int, profile: str, r: dict) -> tuple[bool, str]:
    """Whether the row meets the targets, and what it misses."""
    if profile != "improved":
        return True, ""
    missed = []
    ideal = ideal_coverage()
    for k in ("1", "2", "3"):
        if abs(r["coverage"][k] - ideal[k]) > COVERAGE_TOLERANCE:
            missed.append(f"cov {k}s")
    if not NEES_RANGE[0] <= r["nees_mean"] <= NEES_RANGE[1]:
        missed.append("NEES")
    if n >= 20 and r["mean_error_m"] > MEAN_ERROR_AT_20_M:
        missed.append("mean")
    if n >= 20 and r["agent_ms_per_slot"] >= SLOT_CPU_AT_20_MS:
        missed.append("ms/slot")
    return not missed, "ok" if not missed else "MISSED " + ", ".join(missed)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument(
        "--seed",
        type=int,
        default=400,
        help="base seed (400: held out; 300 helped choose settings)",
    )
    parser.add_argument("--sizes", default="10,15,20", help="team sizes, comma-separated")
    parser.add_argument(
        "--schedules",
        default="auto,round-robin",
        help="ranging schedules of the improved rows, comma-separated (paper: its own, "
        "round-robin)",
    )
    args = parser.parse_args(argv)
    sizes = [int(x) for x in args.sizes.split(",")]
    schedules = args.schedules.split(",")
    for s in schedules:
        if s not in RANGING_SCHEDULES:
            parser.error(f"--schedules: {s!r} is not one of {', '.join(RANGING_SCHEDULES)}")
    own = {profile: profile_class(profile).ranging_schedule for profile in PROFILES}
    variants = [("paper", own["paper"])] + [("improved", s) for s in schedules]
    print(
        f"Teams, generated paper-scenario trajectories, {args.runs} run(s) x {args.duration:g} s, "
        f"delivery 0.94, seed {args.seed}; LS frame, warm-up {WARMUP_S:g} s excluded"
    )
    head = (
        f"{'robots':>6} {'profile':>9} {'schedule':>11} {'mean [m]':>9} {'p90 [m]':>8} "
        f"{'cov 1s':>7} {'2s':>6} "
        f"{'3s':>6} {'NEES':>8} {'RMS/CRB':>8} {'RMS/CRBa':>9} {'speed':>6} {'ms/slot':>8}"
    )
    print(f"{head}  verdict")
    ok = True
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for n in sizes:
            for profile, schedule in variants:
                r = evaluate(n, profile, schedule, args, pool)
                hit, said = verdict(n, profile, r)
                if schedule == own[profile]:
                    ok &= hit
                elif said:
                    said += " (option)"
                c = r["coverage"]
                print(
                    f"{n:>6} {profile:>9} {schedule:>11} {r['mean_error_m']:>9.2f} "
                    f"{r['p90_error_m']:>8.2f} "
                    f"{100 * c['1']:>6.1f}% {100 * c['2']:>5.1f}% {100 * c['3']:>5.1f}% "
                    f"{r['nees_mean']:>8.3g} {r['rms_over_crb']:>8.2f} "
                    f"{r['rms_over_crb_actual']:>9.2f} {r['speed_x']:>5.1f}x "
                    f"{r['agent_ms_per_slot']:>8.2f}  {said}",
                    flush=True,
                )
    ideal = ideal_coverage()
    print(
        f"{'ideal':>16} {'':>30} {100 * ideal['1']:>6.1f}% {100 * ideal['2']:>5.1f}% "
        f"{100 * ideal['3']:>5.1f}% {2:>8}"
    )
    print(
        "(ms/slot: the simulator's CPU per slot over the team's agents, the emulation included; "
        "speed: simulated over wall time, per run)"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
