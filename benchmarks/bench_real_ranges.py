"""Real UWB ranges (the TIERS data, scenario ``tiers4``): rfloc's profiles against a naive
estimator, side by side in one run.

On test 3 (5 of 7 robots moving, 63.8 s), least-squares frame, each robot's view, warm-up 10 s
excluded, rows:

* ``naive``: every 0.5 s, per pair the median of the last 0.5 s of recorded ranges (every
  exchange, not only those the agents' TDMA would take), SMACOF with equal weights started from
  classical MDS and from the previous solution (the lower stress kept); no bias or outlier
  handling. No covariance: coverage and NEES are not given.
* ``paper``, ``improved``, ``uwb`` (the default on measured ranges): rfloc's profiles through
  the simulator (the agents' own code, 50 ms TDMA slots, 94 % frame delivery), on the recorded
  ranges only: ToF bias 0 (the radio is not calibrated), nothing learnt from the truth.
* ``improved + cal``, ``uwb + cal``: the same with the per-robot offsets that ``rfloc
  calibrate`` fits on the static test 1 (``--range-offsets``).
* ``naive - truth bias``: the naive estimator with the median of ``range - true distance``
  over the run subtracted from every range: a reference that uses the truth.
* ``factor-graph peer``: the estimator a user would otherwise write
  (:mod:`radio_emulator.evaluation.factor_graph`: a fixed-lag smoother, 10-s lag, Huber range
  factors, random-walk motion, one offset per robot), on the exchanges the team's TDMA took
  (one per slot, those the default profile's rows carried), its one setting ``q`` chosen on the
  tuning half of the variants (``--tune-peer``); and, not counted, the same on every exchange
  of the recording (about 7 per pair per second, 7x the TDMA's: a radio that ranges every
  pair on its own schedule).

Targets, for the default profile on measured ranges (``uwb``) online-only: mean error at most
0.19 m and at most the peer's on the same exchanges (issue 39), at most 0.6x the naive
estimator's, coverage within 5 points of the ideal at 1, 2 and 3 sigma, mean NEES
in [1.6, 2.6]; exit status 1 when one is missed. ``improved`` (the default on the emulated
radio) is checked against the same targets and reported, not counted.

The default profile is also run with seeds 1 to 4 (the frames' delivery draws and the agents'
keyed draws change; the recorded ranges do not): the range over the five seeds is printed, and
every seed must meet the targets.

Two more tables, not counted: what each part of ``uwb`` wins on test 3 (the profile without its
online offsets, without its noise fitted to the innovations, without the links' excess
variance), and the profiles on the static test 1 online-only (a team that never moves: what the
offsets and the shape absorb there never shows).

``--variants`` runs instead the held-out variants (:mod:`radio_emulator.world.variants`): from
test 3 and test 1, every subset of 3, 4 and 5 of the 7 robots, each at the raw rate and as
1-s per-pair means at 1 Hz, split into halves by a rule fixed before any setting was chosen
(the subset's ids summed: even, tuning; odd, held-out). Per variant the default profile on
measured ranges, online only, beside the naive estimator (its window the rate's: 0.5 s raw,
1 s for the 1-Hz means). The table shows both halves by test, team size and rate; the targets
hold on the held-out half: pooled coverage (every sample counts once) within 5 points of the
ideal at 1-3 sigma and pooled mean NEES in [1.6, 2.6]; no variant below 90 % at 3 sigma or
above NEES 4; every variant's mean error at most 1.05x the naive estimator's, and the variants
of 5 robots at most 0.8x it (their mean errors averaged); from 4 robots, every variant's mean
error at most the factor-graph peer's on the same exchanges and their average at most 0.9x the
peer's; three 3-robot variants no worse than 1.05x their figures at 63f8ee9 (issue 39).
``--profiles uwb,improved`` adds other profiles' tables, not counted; ``--workers N``
(default: the cores).

``--tune-peer [EVERY]`` prints the peer's mean error on the tuning half (every EVERY-th
variant) for each ``q`` of :data:`PEER_GRID`.

Usage: ``python benchmarks/bench_real_ranges.py [--variants | --tune-peer] [--markdown [FILE]]``
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: one BLAS thread per process

import argparse
import math
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import to_markdown

from radio_emulator.evaluation.factor_graph import PeerConfig, smooth
from radio_emulator.evaluation.runs import RunRecorder
from radio_emulator.evaluation.scoring import ideal_coverage, summarise
from radio_emulator.evaluation.simulation import run
from radio_emulator.tools.calibrate import calibrate, range_errors
from radio_emulator.world.scenarios import build_runs, tiers4
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.variants import HALVES, WINDOW_S, Variant, variants
from rfloc_agent.estimator.mds import classical_mds
from rfloc_agent.estimator.profiles import (
    DEFAULT_PROFILE,
    MEASURED_RANGES_PROFILE,
    AgentConfig,
    profile_ranging,
)
from rfloc_agent.estimator.smacof import weighted_smacof
from rfloc_agent.wire.messages import Estimate

WARMUP_S = 10.0
NAIVE_PERIOD_S = 0.5
NAIVE_WINDOW_S = 0.5
ERROR_RATIO_TARGET = 0.6
COVERAGE_TOLERANCE = 0.05
NEES_RANGE = (1.6, 2.6)
ALL_SEVEN_MAX_M = 0.19
"""Test 3, all 7 robots, raw: the default profile's mean error at most this [m] (issue 39)."""
SEEDS = (1, 2, 3, 4)
"""Seeds run beside seed 0 for the default profile's range."""


def naive(spec: RunSpec, subtract_m: float = 0.0, window_s: float = NAIVE_WINDOW_S) -> dict:
    """The naive estimator's scores (module docstring): per pair the median of the last
    ``window_s`` [s] of exchanges."""
    assert spec.ranges is not None
    truth = spec.trajectory
    ids = truth.ids
    n = len(ids)
    index = {rid: k for k, rid in enumerate(ids)}
    recorder = RunRecorder(spec, truth.at_slots(spec.slots, spec.slot_s))
    every = round(NAIVE_PERIOD_S / spec.slot_s)
    previous = None
    equal = np.ones((n, n))
    for slot in range(every, spec.slots, every):
        t = truth.t_s[0] + slot * spec.slot_s
        G = np.zeros((n, n))
        complete = True
        for (i, j), pair in spec.ranges.pairs.items():
            recent = (pair.t_s > t - window_s) & (pair.t_s <= t)
            if not recent.any():
                complete = False
                break
            G[index[i], index[j]] = G[index[j], index[i]] = (
                np.median(pair.range_m[recent]) - subtract_m
            )
        if not complete or len(spec.ranges.pairs) < n * (n - 1) // 2:
            continue
        starts = [classical_mds(G)] + ([previous] if previous is not None else [])
        X = min((weighted_smacof(G, equal, X0) for X0 in starts), key=lambda r: r[1])[0]
        previous = X
        cov = np.tile(np.eye(2), (n, 1, 1))  # not scored: the naive estimator has none
        for k, rid in enumerate(ids):
            c = cov.copy()
            c[k] = 0.0
            recorder.add(Estimate(rid, slot, slot * spec.slot_s, ids, X - X[k], c, "naive"))
        recorder.forget(slot)
    return summarise(recorder.result(spec.slots, 0.0).samples, WARMUP_S)


def profile_samples(
    spec: RunSpec,
    name: str,
    calibration: tuple = (),
    ranging: dict | None = None,
    exchanges: list | None = None,
    **fields,
):
    """A profile's samples through the simulator, uncalibrated radio (ToF bias 0); the
    exchanges the team's rows carried appended to ``exchanges`` as ``(t, i, j, range_m)``."""
    config = AgentConfig(
        profile=name,
        ranging=profile_ranging(name, tof_bias_m=0.0, **(ranging or {})),
        range_offsets_m=calibration,
        **fields,
    )

    def heard(row) -> None:
        if exchanges is not None and row.exchange is not None:
            exchanges.append((row.slot * spec.slot_s, row.src, *row.exchange))

    return run(spec, config, on_row=heard).samples


PEER = PeerConfig(q_m2_s=30.0)
"""The factor-graph peer's one setting, chosen on the tuning half (``--tune-peer 4``: every 4th
variant, the lowest mean error of :data:`PEER_GRID`; 0.812, 0.731, 0.601, 0.511, 0.447 and
0.432 m from 0.1 to 30 m^2/s): a motion prior so loose it is nearly none -- stiffer, the
smoother locked into folded shapes it never left."""


def peer_samples(spec: RunSpec, exchanges: list, config: PeerConfig = PEER):
    """The factor-graph peer's samples (:mod:`radio_emulator.evaluation.factor_graph`) on the
    exchanges the team took, every slot, each robot's view: the others relative to it, with
    the covariance of the differences."""
    ids = spec.trajectory.ids
    n = len(ids)
    if not exchanges:
        raise ValueError(f"{spec.label}: the team took no exchange for the peer")
    t, i, j, z = (np.array(c) for c in zip(*sorted(exchanges), strict=True))
    recorder = RunRecorder(spec, spec.trajectory.at_slots(spec.slots, spec.slot_s))
    out_t = np.arange(spec.slots) * spec.slot_s
    for t_out, X, C in smooth(ids, t, i, j, z, out_t, config):
        slot = round(t_out / spec.slot_s)
        blocks = C.reshape(n, 2, n, 2).transpose(0, 2, 1, 3)  # (n, n, 2, 2)
        diag = blocks[np.arange(n), np.arange(n)]
        for k, rid in enumerate(ids):
            cov = diag + diag[k] - blocks[:, k] - blocks[k, :]
            cov[k] = 0.0
            recorder.add(Estimate(rid, slot, t_out, ids, X - X[k], cov, "peer"))
        recorder.forget(slot)
    return recorder.result(spec.slots, 0.0).samples


def profile(spec: RunSpec, name: str, *args, **kwargs) -> dict:
    """A profile's scores (:func:`profile_samples`)."""
    return summarise(profile_samples(spec, name, *args, **kwargs), WARMUP_S)


def ablation(spec: RunSpec) -> dict[str, dict]:
    """``uwb`` whole and without each of its parts."""
    from rfloc_agent.estimator.offsets import OffsetConfig

    base = AgentConfig(profile="uwb")
    return {
        "uwb": profile(spec, "uwb"),
        "  without online offsets": profile(spec, "uwb", online_offsets=False),
        "  without the noise fit": profile(spec, "uwb", ranging={"noise_scale_window": None}),
        "  without excess variance": profile(
            spec, "uwb", offsets=OffsetConfig(**{**vars(base.offsets), "excess_time_s": None})
        ),
        "  without the window": profile(spec, "uwb", positions_window=False),
    }


def print_short(title: str, rows: dict[str, dict]) -> None:
    """Mean, coverage and NEES of each row."""
    print(title)
    head = f"{'':<28}{'mean':>7}{'p90':>7}{'1 sig':>8}{'2 sig':>8}{'3 sig':>8}{'NEES':>7}"
    print(head)
    print("-" * len(head))
    for label, r in rows.items():
        cov = "".join(f"{100 * r['coverage'][k]:7.1f}%" for k in ("1", "2", "3"))
        print(
            f"{label:<28}{r['mean_error_m']:7.3f}{r['p90_error_m']:7.3f}{cov}{r['nees_mean']:7.2f}"
        )


def misses(row: dict, naive_mean: float) -> list[str]:
    """The targets a row misses."""
    out = []
    if not row["mean_error_m"] <= ERROR_RATIO_TARGET * naive_mean:
        out.append(f"mean {row['mean_error_m']:.3f} m > {ERROR_RATIO_TARGET} x naive")
    ideal = ideal_coverage()
    for k in ("1", "2", "3"):
        if abs(row["coverage"][k] - ideal[k]) > COVERAGE_TOLERANCE:
            out.append(f"coverage {k} sigma {100 * row['coverage'][k]:.1f} %")
    low, high = NEES_RANGE
    if not low <= row["nees_mean"] <= high:
        out.append(f"mean NEES {row['nees_mean']:.2f}")
    return out


VARIANT_NEES_MAX = 4.0
VARIANT_COVERAGE3_MIN = 0.90
VARIANT_RATIO_MAX = 1.05
LARGE_TEAM = 5
LARGE_RATIO_MAX = 0.8
PEER_TEAM = 4
"""From this many robots each held-out variant's mean error is at most the peer's ..."""
PEER_POOLED_MAX = 0.9
"""... and their mean errors, averaged, at most this times the peer's (issue 39)."""
BASELINE_MAX = 1.05
BASELINE_63F8EE9 = {
    "test3 r3,5,7 raw": 0.374,
    "test3 r3,4,5 1hz": 0.936,
    "test3 r5,6,7 1hz": 0.419,
}
"""Three-robot variants' mean errors [m] at 63f8ee9 (issue 39's table): no worse than
:data:`BASELINE_MAX` times them, in either half (a bound to keep, not evidence)."""


@dataclass
class Scored:
    """One variant's scores: its mean error and the counts that pool, rfloc's and the peer's."""

    variant: Variant
    mean_m: float
    naive_m: float
    samples: int
    inside: tuple[int, int, int]
    """Samples within 1, 2 and 3 sigma."""
    nees_sum: float
    peer_m: float = math.nan
    peer_samples: int = 0
    peer_inside: tuple[int, int, int] = (0, 0, 0)
    peer_nees_sum: float = 0.0

    @property
    def coverage3(self) -> float:
        return self.inside[2] / self.samples

    @property
    def nees(self) -> float:
        return self.nees_sum / self.samples


_SESSIONS: dict[int, tuple] = {}


def variant_spec(v: Variant) -> RunSpec:
    """A variant's run: its robots' truth and recorded ranges (sessions read once a process)."""
    if v.test not in _SESSIONS:
        _SESSIONS[v.test] = tiers4(v.test)
    truth, ranges = v.build(*_SESSIONS[v.test])
    return RunSpec(truth, 0, truth.duration_s, v.label, ranges=ranges)


def counts(samples) -> tuple[float, int, tuple[int, int, int], float]:
    """Mean error, samples, samples within 1-3 sigma and the NEES sum, after the warm-up
    (a non-finite Mahalanobis distance counts outside every ellipse, 10^6 in the sum)."""
    s = samples.select(samples.t_s >= WARMUP_S)
    m2 = np.where(np.isfinite(s.mahalanobis2), s.mahalanobis2, np.inf)
    inside = tuple(int(np.count_nonzero(m2 <= k * k)) for k in (1, 2, 3))
    return float(np.mean(s.error_m)), len(m2), inside, float(np.sum(np.minimum(m2, 1e6)))


def score_variant(job: tuple[Variant, str]) -> Scored:
    """A variant's scores with profile ``name`` (online only), the factor-graph peer's on the
    exchanges the team took, and the naive estimator's."""
    v, name = job
    spec = variant_spec(v)
    exchanges: list = []
    mean, samples, inside, nees = counts(profile_samples(spec, name, exchanges=exchanges))
    peer = counts(peer_samples(spec, exchanges))
    window = NAIVE_WINDOW_S if v.rate == "raw" else WINDOW_S
    naive_m = naive(spec, window_s=window)["mean_error_m"]
    return Scored(v, mean, naive_m, samples, inside, nees, *peer)


PEER_GRID = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)
"""The peer's random-walk intensities tried on the tuning half [m^2/s]."""


def tune_peer_variant(v: Variant) -> list[float]:
    """The peer's mean error on a variant for each of :data:`PEER_GRID` (the exchanges from a
    run of ``improved``, whose round-robin schedule takes the same ones as every profile's)."""
    spec = variant_spec(v)
    exchanges: list = []
    profile_samples(spec, "improved", exchanges=exchanges)
    return [counts(peer_samples(spec, exchanges, PeerConfig(q_m2_s=q)))[0] for q in PEER_GRID]


def main_tune_peer(workers: int, every: int = 1) -> int:
    """The peer's setting on the tuning half (every ``every``-th variant of it): its mean
    error over the variants, averaged."""
    tuning = [v for v in variants() if v.half == "tuning"][::every]
    with ProcessPoolExecutor(workers) as pool:
        errors = np.array(list(pool.map(tune_peer_variant, tuning, chunksize=2)))
    print(f"factor-graph peer on the tuning half ({len(tuning)} variants), mean error [m]")
    print(f"{'q [m^2/s]':>10}{'mean':>8}{'4+ robots':>11}")
    large = np.array([len(v.robots) >= 4 for v in tuning])
    for k, q in enumerate(PEER_GRID):
        print(f"{q:>10g}{errors[:, k].mean():8.3f}{errors[large, k].mean():11.3f}")
    best = PEER_GRID[int(np.argmin(errors.mean(axis=0)))]
    print(f"chosen: q = {best:g} m^2/s (the lowest mean over the tuning half)")
    return 0


def pooled(rows: list[Scored]) -> dict:
    """Pooled figures of some variants: coverage and NEES over their samples, mean errors
    averaged over the variants, and the worst variant of each kind."""
    n = sum(r.samples for r in rows)
    return {
        "variants": len(rows),
        "mean": float(np.mean([r.mean_m for r in rows])),
        "naive": float(np.mean([r.naive_m for r in rows])),
        "peer": float(np.mean([r.peer_m for r in rows])),
        "worst_peer": max(rows, key=lambda r: r.mean_m / r.peer_m),
        "coverage": [sum(r.inside[k] for r in rows) / n for k in range(3)],
        "nees": sum(r.nees_sum for r in rows) / n,
        "worst_cov3": min(rows, key=lambda r: r.coverage3),
        "worst_nees": max(rows, key=lambda r: r.nees),
        "worst_ratio": max(rows, key=lambda r: r.mean_m / r.naive_m),
    }


def print_variant_table(rows: list[Scored]) -> None:
    """Both halves, by test, team size and rate, each half pooled."""
    head = (
        f"{'half':<9}{'test':>5}{'size':>5}{'rate':>5}{'vars':>5}{'mean':>7}{'naive':>7}"
        f"{'ratio':>6}{'peer':>7}{'/peer':>6}{'max/peer':>9}{'1 sig':>7}{'2 sig':>7}"
        f"{'3 sig':>7}{'NEES':>6}{'min 3s':>8}{'max NEES':>9}{'max ratio':>10}"
    )
    print(head)
    print("-" * len(head))
    for h in HALVES:
        mine = [r for r in rows if r.variant.half == h]
        groups: dict[tuple, list[Scored]] = defaultdict(list)
        for r in mine:
            groups[(r.variant.test, len(r.variant.robots), r.variant.rate)].append(r)
        for key in sorted(groups, key=lambda k: (-k[0], k[1], k[2] != "raw")):
            print_pooled(h, *key, pooled(groups[key]))
        print_pooled(h, "all", "", "", pooled(mine))
        print()
    ideal = ideal_coverage()
    print(
        f"{'ideal':<9}{'':>65}"
        + "".join(f"{100 * ideal[k]:6.1f}%" for k in ("1", "2", "3"))
        + f"{2.0:6.2f}"
    )


def print_pooled(half: str, test, size, rate, p: dict) -> None:
    cov = "".join(f"{100 * c:6.1f}%" for c in p["coverage"])
    worst_ratio = p["worst_ratio"].mean_m / p["worst_ratio"].naive_m
    worst_peer = p["worst_peer"].mean_m / p["worst_peer"].peer_m
    print(
        f"{half:<9}{test!s:>5}{size!s:>5}{rate:>5}{p['variants']:>5}{p['mean']:7.3f}"
        f"{p['naive']:7.3f}{p['mean'] / p['naive']:6.2f}{p['peer']:7.3f}"
        f"{p['mean'] / p['peer']:6.2f}{worst_peer:9.2f}{cov}{p['nees']:6.2f}"
        f"{100 * p['worst_cov3'].coverage3:7.1f}%{p['worst_nees'].nees:9.2f}{worst_ratio:10.2f}"
    )


def variant_misses(rows: list[Scored]) -> list[str]:
    """The held-out half's missed targets (module docstring)."""
    held = [r for r in rows if r.variant.half == "held-out"]
    p = pooled(held)
    ideal = ideal_coverage()
    out = []
    for k, c in zip(("1", "2", "3"), p["coverage"], strict=True):
        if abs(c - ideal[k]) > COVERAGE_TOLERANCE:
            out.append(f"pooled coverage {k} sigma {100 * c:.1f} %")
    if not NEES_RANGE[0] <= p["nees"] <= NEES_RANGE[1]:
        out.append(f"pooled mean NEES {p['nees']:.2f}")
    for r in held:
        if r.coverage3 < VARIANT_COVERAGE3_MIN:
            out.append(f"{r.variant.label}: 3 sigma {100 * r.coverage3:.1f} %")
        if r.nees > VARIANT_NEES_MAX:
            out.append(f"{r.variant.label}: NEES {r.nees:.2f}")
        if r.mean_m > VARIANT_RATIO_MAX * r.naive_m:
            out.append(f"{r.variant.label}: mean {r.mean_m / r.naive_m:.2f} x naive")
    four = [r for r in held if len(r.variant.robots) >= PEER_TEAM]
    for r in four:
        if r.mean_m > r.peer_m:
            out.append(f"{r.variant.label}: mean {r.mean_m / r.peer_m:.2f} x the peer")
    if four:
        ratio = np.mean([r.mean_m for r in four]) / np.mean([r.peer_m for r in four])
        if ratio > PEER_POOLED_MAX:
            out.append(f"variants of {PEER_TEAM}+ robots: mean {ratio:.2f} x the peer")
    for r in rows:
        base = BASELINE_63F8EE9.get(r.variant.label)
        if base is not None and r.mean_m > BASELINE_MAX * base:
            out.append(f"{r.variant.label}: mean {r.mean_m:.3f} m > {BASELINE_MAX} x {base} m")
    large = [r for r in held if len(r.variant.robots) >= LARGE_TEAM]
    if large:
        ratio = np.mean([r.mean_m for r in large]) / np.mean([r.naive_m for r in large])
        if ratio > LARGE_RATIO_MAX:
            out.append(f"variants of {LARGE_TEAM} robots: mean {ratio:.2f} x naive")
    return out


def main_variants(profiles: list[str], workers: int) -> int:
    """The held-out variants (module docstring)."""
    every = variants()
    status = 0
    for name in profiles:
        with ProcessPoolExecutor(workers) as pool:
            rows = list(pool.map(score_variant, [(v, name) for v in every], chunksize=2))
        counted = name == MEASURED_RANGES_PROFILE
        print(
            f"profile {name}{'' if counted else ' (not counted)'}, online only: "
            f"{len(every)} variants of TIERS case 4 (tests 3 and 1; 3, 4 and 5 of 7 robots; raw "
            f"and 1-s means at 1 Hz); LS frame, warm-up {WARMUP_S:g} s"
        )
        print()
        print_variant_table(rows)
        if not counted:
            print()
            continue
        missed = variant_misses(rows)
        print()
        print(
            f"targets on the held-out half: pooled coverage within "
            f"{100 * COVERAGE_TOLERANCE:.0f} points at 1-3 sigma, pooled mean NEES in "
            f"[{NEES_RANGE[0]}, {NEES_RANGE[1]}]; every variant >= "
            f"{100 * VARIANT_COVERAGE3_MIN:.0f} % at 3 sigma, NEES <= {VARIANT_NEES_MAX:g}, "
            f"mean <= {VARIANT_RATIO_MAX} x naive; {LARGE_TEAM} robots: mean <= "
            f"{LARGE_RATIO_MAX} x naive"
        )
        print("  all met" if not missed else "  missed: " + "; ".join(missed))
        status = 1 if missed else status
        print()
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", action="store_true", help="the held-out variants instead")
    parser.add_argument(
        "--profiles",
        default=MEASURED_RANGES_PROFILE,
        help="with --variants: comma-separated profiles (default %(default)s; only it counts)",
    )
    parser.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="with --variants: processes"
    )
    parser.add_argument(
        "--tune-peer",
        type=int,
        nargs="?",
        const=1,
        metavar="EVERY",
        help="choose the peer's setting on the tuning half (every EVERY-th variant of it)",
    )
    args = parser.parse_args(argv)
    if args.tune_peer is not None and args.tune_peer < 1:
        parser.error(f"--tune-peer takes every EVERY-th variant, EVERY >= 1; got {args.tune_peer}")
    if args.tune_peer:
        return main_tune_peer(max(1, args.workers), args.tune_peer)
    if args.variants:
        return main_variants(args.profiles.split(","), max(1, args.workers))
    spec = build_runs("tiers4")[0]
    static_truth, static_ranges = tiers4(1)
    offsets = tuple(calibrate(static_truth, static_ranges).offsets_m.items())
    bias = float(np.median(range_errors(spec.trajectory, spec.ranges)[2]))
    rows = {"naive": naive(spec)}
    exchanges: list = []
    for name in ("paper", "improved", "uwb"):
        heard = exchanges if name == MEASURED_RANGES_PROFILE else None
        rows[name] = profile(spec, name, exchanges=heard)
    rows["factor-graph peer"] = summarise(peer_samples(spec, exchanges), WARMUP_S)
    rows["  on every exchange"] = summarise(peer_samples(spec, recorded(spec)), WARMUP_S)
    for name in ("improved", "uwb"):
        rows[f"{name} + cal"] = profile(spec, name, offsets)
    rows[f"naive - truth bias ({bias:.2f} m)"] = naive(spec, bias)
    ideal = ideal_coverage()
    naive_mean = rows["naive"]["mean_error_m"]
    print(
        f"tiers4 (TIERS case 4, test 3): {len(spec.trajectory.ids)} robots, "
        f"{spec.duration_s:.1f} s, {spec.ranges.exchanges} exchanges; LS frame, warm-up "
        f"{WARMUP_S:g} s; calibration: rfloc calibrate on test 1"
    )
    print()
    head = f"{'estimator':<28}{'mean':>7}{'/naive':>8}{'p90':>7}{'1 sig':>8}{'2 sig':>8}"
    print(head + f"{'3 sig':>8}{'NEES':>7}")
    print("-" * (len(head) + 15))
    for label, r in rows.items():
        has_cov = not label.startswith("naive")
        cov = (
            "".join(f"{100 * r['coverage'][k]:7.1f}%" for k in ("1", "2", "3"))
            if has_cov
            else f"{'-':>8}" * 3
        )
        nees = f"{r['nees_mean']:7.2f}" if has_cov else f"{'-':>7}"
        print(
            f"{label:<28}{r['mean_error_m']:7.3f}{r['mean_error_m'] / naive_mean:8.2f}"
            f"{r['p90_error_m']:7.3f}{cov}{nees}"
        )
    print(
        f"{'ideal':<28}{'':>7}{'':>8}{'':>7}"
        + "".join(f"{100 * ideal[k]:7.1f}%" for k in ("1", "2", "3"))
        + f"{2.0:7.2f}"
    )
    print()
    print(
        f"targets (default profile on measured ranges '{MEASURED_RANGES_PROFILE}', "
        f"online-only): mean <= "
        f"{ERROR_RATIO_TARGET} x naive ({ERROR_RATIO_TARGET * naive_mean:.3f} m), coverage "
        f"within {100 * COVERAGE_TOLERANCE:.0f} points at 1-3 sigma, mean NEES in "
        f"[{NEES_RANGE[0]}, {NEES_RANGE[1]}]"
    )
    status = 0
    default = rows[MEASURED_RANGES_PROFILE]["mean_error_m"]
    peer = rows["factor-graph peer"]["mean_error_m"]
    window_missed = []
    if default > ALL_SEVEN_MAX_M:
        window_missed.append(f"mean {default:.3f} m > {ALL_SEVEN_MAX_M} m")
    if default > peer:
        window_missed.append(f"mean {default / peer:.2f} x the peer")
    print(
        f"  {MEASURED_RANGES_PROFILE}: mean <= {ALL_SEVEN_MAX_M} m and <= the factor-graph peer "
        f"on the same exchanges: "
        + ("all met" if not window_missed else "missed: " + "; ".join(window_missed))
    )
    status = 1 if window_missed else 0
    for name in (MEASURED_RANGES_PROFILE, DEFAULT_PROFILE):
        missed = misses(rows[name], naive_mean)
        verdict = "all met" if not missed else "missed: " + "; ".join(missed)
        counted = "" if name == MEASURED_RANGES_PROFILE else " (not counted)"
        print(f"  {name:<10}{verdict}{counted}")
        if name == MEASURED_RANGES_PROFILE and missed:
            status = 1
    seeds = [rows[MEASURED_RANGES_PROFILE]] + [
        profile(build_runs("tiers4", seed=seed)[0], MEASURED_RANGES_PROFILE) for seed in SEEDS
    ]
    spans = {
        "mean": [r["mean_error_m"] for r in seeds],
        "1 sig": [100 * r["coverage"]["1"] for r in seeds],
        "2 sig": [100 * r["coverage"]["2"] for r in seeds],
        "3 sig": [100 * r["coverage"]["3"] for r in seeds],
        "NEES": [r["nees_mean"] for r in seeds],
    }
    print(
        f"  {MEASURED_RANGES_PROFILE}, seeds 0-{SEEDS[-1]}: "
        + ", ".join(f"{k} {min(v):.3g}-{max(v):.3g}" for k, v in spans.items())
    )
    missed_seeds = [k for k, r in enumerate(seeds) if misses(r, naive_mean)]
    if missed_seeds:
        print(f"  seeds missing a target: {missed_seeds}")
        status = 1
    print()
    print_short("what each part of uwb wins (test 3, online-only; not counted)", ablation(spec))
    print()
    static = build_runs("tiers4-static")[0]
    print_short(
        f"the static session (test 1, {static.duration_s:.1f} s, online-only; not counted)",
        {name: profile(static, name) for name in ("paper", "improved", "uwb")},
    )
    finite = all(math.isfinite(r["mean_error_m"]) for r in rows.values())
    return status if finite else 1


def recorded(spec: RunSpec) -> list:
    """Every exchange of the recording within the run, ``(t, i, j, range_m)``, ``t`` on the
    run's time (the truth's first time is 0): what a radio ranging every pair at its own rate
    gives, beside the one exchange per slot that the TDMA takes."""
    assert spec.ranges is not None
    t0 = spec.trajectory.t_s[0]
    out = []
    for (i, j), pair in spec.ranges.pairs.items():
        t = pair.t_s - t0
        keep = (t >= 0) & (t < spec.slots * spec.slot_s)
        kept = zip(t[keep], pair.range_m[keep], strict=True)
        out.extend((float(tk), i, j, float(z)) for tk, z in kept)
    return out


if __name__ == "__main__":
    section = "bench_real_ranges --variants" if "--variants" in sys.argv else None
    sys.exit(to_markdown.main(main, name=section))
