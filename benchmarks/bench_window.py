"""The windowed positions stage alone (``docs/design.md`` §4.11): time per slot at 7 and at 20
robots, against the slot.

A made-up moving team (each robot on its own ellipse, 0.2-0.5 m/s, ranges with 0.1 m of noise
and offsets of up to 0.5 m), one exchange per 50-ms slot in round robin, as a team's rows carry
them. Per slot the ``uwb`` profile's measurement step with its window running: the window's
Gauss-Newton step, its covariance and the online offsets' update when due; the slot's
distances ``G`` and variances ``W`` are the truth's (the stage does not fit them). Only slots
the window solves are timed, from 2 s on (before its first solve the slot's shape measures).

Targets: p99 at most 5 ms per slot at 7 robots and 25 ms at 20 (issue 39); exit status 1 when
one is missed. BLAS runs on one thread, as the agents do.

Usage: ``python benchmarks/bench_window.py [--markdown [FILE]]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import to_markdown

from rfloc_agent.estimator.profiles import AgentConfig, profile_class
from rfloc_agent.wire.tdma import SLOT_S

SECONDS = 40.0
UNTIMED_S = 2.0
"""Not timed before this [s], nor before the window's first solve (it starts once it holds a
link's worth of exchanges: 1 s at 7 robots, 9.5 s at 20)."""
TARGETS_MS = {7: 5.0, 20: 25.0}


def paths(n: int, t: float) -> np.ndarray:
    """The team at ``t`` [s]: (n, 2) [m]."""
    angle = np.arange(n) * 2 * math.pi / n
    radius = 2.0 + 0.5 * n
    base = np.stack([radius * np.cos(angle), 0.6 * radius * np.sin(angle)], axis=1)
    phase = np.arange(n, dtype=float)
    return base + 1.2 * np.stack([np.cos(0.3 * t + phase), np.sin(0.25 * t + 2 * phase)], 1)


def time_stage(n: int, seed: int = 0) -> np.ndarray:
    """Seconds per timed slot of the stage for a team of ``n``."""
    rng = np.random.default_rng(seed)
    config = AgentConfig(profile="uwb")
    profile = profile_class("uwb")(config, 1, seed, n, 0, SLOT_S)
    offsets = rng.uniform(0.0, 0.5, n)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    W = np.full((n, n), 0.05)
    np.fill_diagonal(W, 0.0)
    voters = np.ones(n, dtype=bool)
    voters[0] = False
    reference = paths(n, 0.0) - paths(n, 0.0)[0]
    times = []
    for slot in range(round(SECONDS / SLOT_S)):
        t = slot * SLOT_S
        X = paths(n, t)
        a, b = pairs[slot % len(pairs)]
        z = float(np.linalg.norm(X[a] - X[b]) + offsets[a] + offsets[b] + rng.normal(0, 0.1))
        profile.exchange(t, a, b, z)
        G = np.linalg.norm(X[:, None] - X[None], axis=2)
        window_on = profile.window is not None and profile.window.initialised
        start = time.perf_counter()
        reference, _ = profile.measure(G, W, reference, voters, 0, slot)
        if window_on and t >= UNTIMED_S:
            times.append(time.perf_counter() - start)
    assert profile.window is not None and profile.window.initialised
    return np.array(times)


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args(argv)
    print(
        f"the windowed positions stage alone (uwb profile), {SECONDS:g} s of a moving team, "
        f"one exchange per {1000 * SLOT_S:g}-ms slot; the slots the window solves, from "
        f"{UNTIMED_S:g} s"
    )
    print()
    head = f"{'robots':>7}{'slots':>7}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}{'target':>9}"
    print(head)
    print("-" * len(head))
    status = 0
    for n, target in TARGETS_MS.items():
        ms = 1000 * time_stage(n)
        p99 = float(np.percentile(ms, 99))
        ok = p99 <= target
        status = status if ok else 1
        print(
            f"{n:>7}{ms.size:>7}{np.median(ms):11.2f}{p99:9.2f}{ms.max():9.2f}"
            f"{'<= ' + format(target, 'g'):>9}{'' if ok else '  MISSED'}"
        )
    print()
    print("all met" if status == 0 else "missed")
    return status


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
