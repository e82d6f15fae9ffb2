"""Speed of the in-process simulator and of one agent's per-slot estimate.

Prints two tables and exits non-zero when a target is missed:

* ``speed_x`` of the simulator: 5 robots, all estimating, one generated CyberRescue run; median
  of ``--repeat`` runs. Targets: >= 100x real time with the ``paper`` profile (q = 10
  Monte-Carlo runs), >= 50x with ``improved``.
* the per-slot cost of one agent's estimate (``AgentCore.finish_slot``; ``paper``: rows, Eq.
  3-4, MDS and its q Monte-Carlo runs, Eq. 6-9, tracker; ``improved``: fused rows, two weighted
  SMACOF starts, the fold search and the Fisher covariance) at n = 5, 10, 20 robots, median
  over slots, beside the
  same MDS step (the measurement and its q runs) done with scikit-learn's SMACOF
  (``sklearn.manifold.MDS``, ``init="classical_mds"``) and ``ClassicalMDS`` -- the library a user
  would reach for. scikit-learn is optional (``pip install -e '.[bench]'``).

Timings on a shared virtual machine vary by +-15 % from run to run; the medians are what count.

Usage: ``python benchmarks/bench_sim.py [--duration S] [--repeat N] [--slots N]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import to_markdown

from radio_emulator.evaluation.simulation import Simulation, run
from radio_emulator.world.arena import cyberrescue_arena, generate_trajectory
from radio_emulator.world.spec import RunSpec
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.estimator.rows import select_connected, symmetrise
from rfloc_agent.wire.tdma import SLOT_S

SPEED_TARGET_X = {"paper": 100.0, "improved": 50.0}
PROFILES = tuple(SPEED_TARGET_X)


def simulator_speed(duration_s: float, repeat: int, profile: str) -> list[float]:
    trajectory = generate_trajectory(cyberrescue_arena("1"), 5, duration_s, seed=0)
    config = AgentConfig(profile=profile, mc_draws=10)
    run(RunSpec(trajectory, 0, 1.0), config)  # load the compiled kernels
    speeds = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = run(RunSpec(trajectory, 0, duration_s), config)
        assert len(result.samples) > 0
        speeds.append(duration_s / (time.perf_counter() - start))
    return speeds


def estimate_cost(n: int, slots: int, profile: str) -> tuple[float, list[np.ndarray]]:
    """Median wall time [us] of robot 1's finish_slot, and a sample of its symmetric G matrices."""
    duration_s = 60.0 + slots * SLOT_S
    trajectory = generate_trajectory(cyberrescue_arena("2"), n, duration_s, seed=1)
    sim = Simulation(RunSpec(trajectory, 1, duration_s), AgentConfig(profile=profile))
    warmup = 40 * n  # every link ranged at least once
    for k in range(warmup):
        sim.step(k)
    agent = sim.agents[1]
    times, matrices = [], []
    original = agent.finish_slot

    def timed(*args):
        t0 = time.perf_counter()
        out = original(*args)
        times.append(time.perf_counter() - t0)
        return out

    agent.finish_slot = timed
    for k in range(warmup, warmup + slots):
        sim.step(k)
        if k % 50 == 0:
            G, W = symmetrise(agent.D, agent.V)
            if select_connected(W, agent.self_index).all():
                matrices.append((G, W))
    return 1e6 * statistics.median(times), matrices


def sklearn_cost(matrices: list, q: int) -> tuple[float, float] | None:
    try:
        from sklearn.manifold import MDS, ClassicalMDS
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    smacof, classical = [], []
    for G, W in matrices[:20]:
        n = G.shape[0]
        iu = np.triu_indices(n, 1)
        batch = [G]
        for _ in range(q):
            P = np.zeros_like(G)
            P[iu] = np.maximum(G[iu] + rng.normal(size=iu[0].size) * np.sqrt(W[iu]), 0)
            batch.append(P + P.T)
        t0 = time.perf_counter()
        for D in batch:
            MDS(n_components=2, metric="precomputed", init="classical_mds").fit_transform(D)
        smacof.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for D in batch:
            ClassicalMDS(n_components=2, metric="precomputed").fit_transform(D)
        classical.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(smacof), 1e6 * statistics.median(classical)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=300.0, help="simulated s per run")
    parser.add_argument("--repeat", type=int, default=3, help="simulator runs (median counts)")
    parser.add_argument("--slots", type=int, default=1000, help="slots timed per team size")
    args = parser.parse_args(argv)

    ok = True
    print("Simulator, 5 robots all estimating")
    print(
        f"{'profile':>9} {'runs':>5} {'simulated [s]':>14} {'speed_x min':>12} {'median':>8}"
        f" {'max':>8} {'target':>8}  verdict"
    )
    for profile in PROFILES:
        speeds = simulator_speed(args.duration, args.repeat, profile)
        median = statistics.median(speeds)
        hit = median >= SPEED_TARGET_X[profile]
        ok &= hit
        print(
            f"{profile:>9} {len(speeds):>5} {args.duration:>14.0f} {min(speeds):>12.1f}"
            f" {median:>8.1f} {max(speeds):>8.1f} {SPEED_TARGET_X[profile]:>8.0f}"
            f"  {'ok' if hit else 'MISSED'}"
        )
    print()
    print("One agent's estimate per slot, median [us] (paper: q = 10)")
    print(
        f"{'n':>4} {'paper':>8} {'improved':>9} {'sklearn SMACOF x11':>20}"
        f" {'sklearn ClassicalMDS x11':>25}"
    )
    for n in (5, 10, 20):
        ours, matrices = estimate_cost(n, args.slots, "paper")
        improved, _ = estimate_cost(n, args.slots, "improved")
        sk = sklearn_cost(matrices, 10)
        sk_text = ("(not installed)", "") if sk is None else (f"{sk[0]:.0f}", f"{sk[1]:.0f}")
        print(f"{n:>4} {ours:>8.0f} {improved:>9.0f} {sk_text[0]:>20} {sk_text[1]:>25}")
    print(
        "\n(sklearn columns: only the MDS of the measurement and its 10 Monte-Carlo runs, "
        "without alignment, covariance or tracking)"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
