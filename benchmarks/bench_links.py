"""Why large teams are hard: the agents' link estimates against the truth, by the age of the
link's last ToF (issue 12, item 1: "find out what limits it ... and measure each cause").

With round-robin ranging each directed link gets a ToF once every n(n - 1) slots (1 s at
n = 5, 19 s at n = 20); in between only RSSI, which at these distances says little, updates
the link's ranging filter. For every agent, slot (after the scoring's 10-s warm-up) and link
of an in-process simulation (generated trajectories of the paper scenario, ``improved``
profile), this compares the filter's distance with the true one and its variance with the
squared error: RMS error, claimed standard deviation and mean err^2/var (1 when the filter's
variance is honest) per age bin of the link's last own ToF.

``--rate-time-constant`` and ``--accel-noise`` replace the profile's link model (constant
velocity, ``q_a = 0.5 m^2/s^3``) to measure another, e.g. Singer's mean-reverting rate
(:class:`rfloc_agent.estimator.ranging.RangingConfig`).

A diagnostic: no target, exit status 0.

Usage: ``python benchmarks/bench_links.py [--teams 5,10,20] [--duration 60] [--seed 5]
[--rate-time-constant S] [--accel-noise Q]``
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.evaluation.simulation import Simulation  # noqa: E402
from radio_emulator.world.arena import cyberrescue_arena, generate_trajectory  # noqa: E402
from radio_emulator.world.spec import RunSpec  # noqa: E402
from rfloc_agent.estimator.profiles import AgentConfig, profile_ranging  # noqa: E402
from rfloc_agent.estimator.ranging import RangingConfig  # noqa: E402

WARMUP_S = 10.0
AGE_EDGES_S = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 12.0, 16.0, 20.0, np.inf)
MIN_SAMPLES = 20


def link_samples(
    n: int, duration_s: float, seed: int, ranging: RangingConfig | None = None
) -> np.ndarray:
    """Rows (age of the last own ToF [s], error [m], claimed variance [m^2]) over the run."""
    trajectory = generate_trajectory(cyberrescue_arena("F"), n, duration_s, seed=seed)
    spec = RunSpec(trajectory, seed, duration_s)
    ranging = ranging or profile_ranging("improved")
    sim = Simulation(
        spec, AgentConfig(profile="improved", ranging=ranging, ranging_schedule="round-robin")
    )
    schedule, medium = sim.schedule, sim.medium
    last_tof = {(a, b): -(10**9) for a in schedule.team for b in schedule.team if a != b}
    out = []
    for slot in range(spec.slots):
        sim.step(slot)
        last_tof[(schedule.owner(slot), schedule.ranging_target(slot))] = slot
        if slot * spec.slot_s < WARMUP_S:
            continue
        truth = medium.truth_m[slot]
        for rid, core in sim.agents.items():
            ok = core.links.initialised
            for k, mate in enumerate(core.mates):
                if not ok[k]:
                    continue
                d = float(np.hypot(*(truth[medium.index[rid]] - truth[medium.index[mate]])))
                age = (slot - last_tof[(rid, mate)]) * spec.slot_s
                out.append((age, core.links.x[k, 0] - d, core.links.P[k, 0, 0]))
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--teams", default="5,10,20", help="team sizes")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument(
        "--rate-time-constant", type=float, help="Singer's rate time constant tau [s]"
    )
    parser.add_argument("--accel-noise", type=float, help="q_a of the link filters [m^2/s^3]")
    args = parser.parse_args(argv)
    overrides = {}
    if args.rate_time_constant is not None:
        overrides["rate_time_constant_s"] = args.rate_time_constant
    if args.accel_noise is not None:
        overrides["accel_noise_m2_s3"] = args.accel_noise
    ranging = profile_ranging("improved", **overrides)
    print(
        f"link model: q_a {ranging.accel_noise_m2_s3:g} m^2/s^3, "
        + (
            "constant velocity"
            if ranging.rate_time_constant_s is None
            else f"rate time constant {ranging.rate_time_constant_s:g} s (Singer)"
        )
    )
    for n in (int(t) for t in args.teams.split(",")):
        a = link_samples(n, args.duration, args.seed, ranging)
        age, err, var = a[:, 0], a[:, 1], a[:, 2]
        print(
            f"\n{n} robots, {args.duration:.0f} s, seed {args.seed}: a directed link's ToF every "
            f"{n * (n - 1) * 0.05:.1f} s; all links: RMS error {np.sqrt(np.mean(err**2)):.2f} m,"
            f" claimed sd {np.sqrt(np.mean(var)):.2f} m, mean err^2/var "
            f"{np.mean(err**2 / var):.2f}"
        )
        print(
            f"{'last ToF [s]':>13} {'share':>6} {'RMS err [m]':>12} {'claimed sd':>11} "
            f"{'err^2/var':>10}"
        )
        for lo, hi in itertools.pairwise(AGE_EDGES_S):
            m = (age >= lo) & (age < hi)
            if m.sum() < MIN_SAMPLES:
                continue
            label = f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">= {lo:g}"
            print(
                f"{label:>13} {m.mean():>6.2f} {np.sqrt(np.mean(err[m] ** 2)):>12.2f} "
                f"{np.sqrt(np.mean(var[m])):>11.2f} {np.mean(err[m] ** 2 / var[m]):>10.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
