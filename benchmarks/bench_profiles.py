"""The two estimator profiles side by side, on the same seeds: accuracy, confidence, robustness.

Prints three tables and exits non-zero when an ``improved`` target is missed:

1. ``paper`` (9 runs x 300 s in the CyberRescue 2009 arenas) and ``mrclam6`` (MR.CLAM dataset 6,
   772 s), both profiles, least-squares frame, warm-up 10 s excluded: mean error, the
   improved/paper ratio (targets <= 0.75 on ``paper``, <= 0.85 on ``mrclam6``), coverage at 1, 2
   and 3 sigma (target: within 5 points of 39.3 / 86.5 / 98.9 %), mean NEES (target 1.6-2.4),
   median NEES, and the RMS error over the anchor-free Cramér-Rao bound.
2. Robustness, generated trajectories (``--sweep-runs`` runs of ``--sweep-duration`` s): delivery
   probability 0.94, 0.8, 0.6, 0.5 with 5 robots, and 3, 5, 8, 10 robots at 0.94. Targets: every
   error and covariance finite, no divergence (max error below the arena's diagonal, 31 m), and
   ``improved`` coverage within 10 points of the ideal at 1-3 sigma.

Usage: ``python benchmarks/bench_profiles.py [--jobs N] [--sweep-runs N] [--sweep-duration S]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import to_markdown

from radio_emulator.evaluation.scoring import Samples, ideal_coverage, summarise
from radio_emulator.evaluation.simulation import run
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.scenarios import build_runs
from radio_emulator.world.spec import RunSpec
from rfloc_agent.estimator.profiles import AgentConfig

PROFILES = ("paper", "improved")
WARMUP_S = 10.0
ERROR_RATIO_TARGET = {"paper": 0.75, "mrclam6": 0.85}
COVERAGE_TOLERANCE = 0.05
SWEEP_COVERAGE_TOLERANCE = 0.10
NEES_RANGE = (1.6, 2.4)
DIVERGED_M = 31.0
"""An error beyond the arena's diagonal (28 m x 14 m) counts as divergence [m]."""


def _one(job: tuple[RunSpec, str, float]) -> Samples:
    spec, profile, delivery = job
    return run(spec, AgentConfig(profile=profile), ChannelConfig(delivery=delivery)).samples


def evaluate(specs: list[RunSpec], profile: str, delivery: float, pool) -> dict:
    parts = list(pool.map(_one, [(s, profile, delivery) for s in specs]))
    samples = Samples.concatenate(parts)
    scored = samples.select(samples.t_s >= WARMUP_S)
    out = summarise(samples, WARMUP_S)
    out["finite"] = bool(
        np.all(np.isfinite(scored.error_m)) and np.all(np.isfinite(scored.mahalanobis2))
    )
    return out


def _coverage_ok(summary: dict, tolerance: float) -> bool:
    ideal = ideal_coverage()
    return all(abs(summary["coverage"][k] - ideal[k]) <= tolerance for k in ("1", "2", "3"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--sweep-runs", type=int, default=3)
    parser.add_argument("--sweep-duration", type=float, default=120.0)
    args = parser.parse_args(argv)
    ok = True
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        print("Both profiles, same seeds; least-squares frame, warm-up 10 s excluded")
        print(
            f"{'scenario':>9} {'profile':>9} {'mean [m]':>9} {'ratio':>6} {'cov 1s':>7}"
            f" {'2s':>6} {'3s':>6} {'NEES':>6} {'median':>7} {'RMS/CRB':>8}  verdict"
        )
        for scenario in ("paper", "mrclam6"):
            specs = build_runs(scenario)
            res = {p: evaluate(specs, p, 0.94, pool) for p in PROFILES}
            base = res["paper"]["mean_error_m"]
            for profile in PROFILES:
                r = res[profile]
                ratio = r["mean_error_m"] / base
                verdict = ""
                if profile == "improved":
                    misses = []
                    if ratio > ERROR_RATIO_TARGET[scenario]:
                        misses.append(f"ratio > {ERROR_RATIO_TARGET[scenario]}")
                    if not _coverage_ok(r, COVERAGE_TOLERANCE):
                        misses.append("coverage")
                    if not NEES_RANGE[0] <= r["nees_mean"] <= NEES_RANGE[1]:
                        misses.append("NEES")
                    verdict = "ok" if not misses else "MISSED: " + ", ".join(misses)
                    ok &= not misses
                c = r["coverage"]
                print(
                    f"{scenario:>9} {profile:>9} {r['mean_error_m']:>9.3f} {ratio:>6.2f}"
                    f" {100 * c['1']:>6.1f}% {100 * c['2']:>5.1f}% {100 * c['3']:>5.1f}%"
                    f" {r['nees_mean']:>6.3g} {r['nees_median']:>7.2f}"
                    f" {r['rms_over_crb']:>8.2f}  {verdict}"
                )
        ideal = ideal_coverage()
        print(
            f"{'ideal':>9} {'':>9} {'':>9} {'':>6} {100 * ideal['1']:>6.1f}%"
            f" {100 * ideal['2']:>5.1f}% {100 * ideal['3']:>5.1f}% {2.0:>6.3g}"
            f" {2 * math.log(2):>7.2f} {1.0:>8.2f}"
        )
        print()
        print(
            f"Robustness: generated trajectories, {args.sweep_runs} run(s) x "
            f"{args.sweep_duration:g} s per case"
        )
        print(
            f"{'robots':>6} {'delivery':>8} {'profile':>9} {'mean [m]':>9} {'max [m]':>8}"
            f" {'cov 1s':>7} {'2s':>6} {'3s':>6} {'NEES':>8} {'finite':>7}  verdict"
        )
        cases = [(5, d) for d in (0.94, 0.8, 0.6, 0.5)] + [(n, 0.94) for n in (3, 8, 10)]
        for robots, delivery in cases:
            specs = build_runs(
                "paper", args.sweep_runs, args.sweep_duration, seed=100, robots=robots
            )
            for profile in PROFILES:
                r = evaluate(specs, profile, delivery, pool)
                misses = []
                if not r["finite"]:
                    misses.append("non-finite")
                if not r["max_error_m"] < DIVERGED_M:
                    misses.append("diverged")
                if profile == "improved" and not _coverage_ok(r, SWEEP_COVERAGE_TOLERANCE):
                    misses.append("coverage")
                ok &= not misses
                c = r["coverage"]
                print(
                    f"{robots:>6} {delivery:>8.2f} {profile:>9} {r['mean_error_m']:>9.3f}"
                    f" {r['max_error_m']:>8.2f} {100 * c['1']:>6.1f}% {100 * c['2']:>5.1f}%"
                    f" {100 * c['3']:>5.1f}% {r['nees_mean']:>8.3g} {r['finite']!s:>7}"
                    f"  {'ok' if not misses else 'MISSED: ' + ', '.join(misses)}"
                )
    print(f"\n({time.perf_counter() - start:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
