"""``rfloc calibrate``: per-robot range offsets from a session with known positions, as UWB users
calibrate their radios (``docs/design.md`` §4.10).

The robots stand (or move) where the truth says; every recorded exchange of robots ``i`` and
``j`` then gives ``range - |p_i - p_j| = o_i + o_j + v``. The offsets are first fitted to each
pair's median error (robust while fewer than half a pair's readings are non-line-of-sight),
then by least squares over the exchanges within :data:`OUTLIER_SIGMAS` robust standard
deviations of that fit, twice. They are
written as a range-offsets file (:mod:`rfloc_agent.calibration`) that ``rfloc agent``,
``rfloc sim`` and ``rfloc launch`` load with ``--range-offsets FILE``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from radio_emulator.world.ranges import MeasuredRanges
from radio_emulator.world.trajectory import Trajectory

OUTLIER_SIGMAS = 3.0
"""Exchanges whose residual is beyond this many robust standard deviations are left out."""


@dataclass(frozen=True)
class Calibration:
    """Per-robot range offsets fitted against the truth.

    Attributes
    ----------
    offsets_m : dict of int to float
        Each robot's offset [m].
    used, left_out : int
        Exchanges fitted, and left out as outliers.
    spread_m : float
        Robust standard deviation of the residuals after the fit [m].
    bias_before_m : float
        Median of ``range - distance`` before any correction [m].
    """

    offsets_m: dict[int, float]
    used: int
    left_out: int
    spread_m: float
    bias_before_m: float


def range_errors(
    truth: Trajectory, ranges: MeasuredRanges
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Every exchange's ``range - true distance`` [m], with its robots' indices in the truth."""
    index = {rid: k for k, rid in enumerate(truth.ids)}
    a, b, e = [], [], []
    for (i, j), pair in ranges.pairs.items():
        p = truth.sampled(pair.t_s - truth.t_s[0])
        d = np.hypot(*(p[:, index[i]] - p[:, index[j]]).T)
        a.append(np.full(d.size, index[i]))
        b.append(np.full(d.size, index[j]))
        e.append(pair.range_m - d)
    return np.concatenate(a), np.concatenate(b), np.concatenate(e)


def calibrate(truth: Trajectory, ranges: MeasuredRanges) -> Calibration:
    """Fit every robot's range offset (module docstring).

    Raises
    ------
    ValueError
        If the exchanges do not determine every robot's offset (a robot ranged by nobody, or
        only pairs that leave the offsets' sum and difference apart undetermined).
    """
    a, b, e = range_errors(truth, ranges)
    n = len(truth.ids)
    A = np.zeros((e.size, n))
    A[np.arange(e.size), a] = 1.0
    A[np.arange(e.size), b] = 1.0
    if np.linalg.matrix_rank(A) < n:
        raise ValueError(
            f"{ranges.source}: the exchanges do not determine every robot's offset (each needs "
            "links to two others that are linked to each other)"
        )
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    Ap = np.zeros((len(pairs), n))
    Ap[np.arange(len(pairs)), pairs[:, 0]] = 1.0
    Ap[np.arange(len(pairs)), pairs[:, 1]] = 1.0
    medians = [np.median(e[(a == i) & (b == j)]) for i, j in pairs]
    o = np.linalg.lstsq(Ap, np.array(medians), rcond=None)[0]
    for _ in range(2):
        r = e - A @ o
        sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        keep = np.abs(r) <= OUTLIER_SIGMAS * max(sigma, 1e-3)
        o = np.linalg.lstsq(A[keep], e[keep], rcond=None)[0]
    r = (e - A @ o)[keep]
    spread = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return Calibration(
        {rid: float(o[k]) for k, rid in enumerate(truth.ids)},
        int(keep.sum()),
        int((~keep).sum()),
        spread,
        float(np.median(e)),
    )


def main(argv: list[str] | None = None, prog: str = "rfloc calibrate") -> int:
    from radio_emulator.world.scenarios import TIERS_TESTS, load_ranges, tiers4
    from radio_emulator.world.trajectory import load_csv
    from rfloc_agent.argtypes import output_file
    from rfloc_agent.calibration import write_range_offsets

    parser = argparse.ArgumentParser(
        prog=prog,
        description="Fit per-robot range offsets from a session with known positions and write "
        "them for --range-offsets.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--scenario", choices=sorted(TIERS_TESTS), help="a shipped session with measured ranges"
    )
    source.add_argument("--trajectory", type=Path, metavar="CSV", help="the session's truth")
    parser.add_argument("--ranges", type=Path, metavar="CSV", help="its ranges (with --trajectory)")
    parser.add_argument(
        "--out", type=output_file(), required=True, metavar="FILE", help="offsets file"
    )
    args = parser.parse_args(argv)
    if (args.trajectory is None) != (args.ranges is None):
        parser.error("--trajectory and --ranges go together")
    try:
        if args.scenario is not None:
            truth, ranges = tiers4(TIERS_TESTS[args.scenario])
        else:
            truth = load_csv(args.trajectory)
            ranges = load_ranges(args.ranges, truth)
        result = calibrate(truth, ranges)
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    path = write_range_offsets(
        args.out,
        result.offsets_m,
        (
            f"range offsets from {ranges.source} against {truth.source}",
            f"{result.used} exchanges fitted, {result.left_out} left out as outliers; residual "
            f"spread {result.spread_m:.3f} m (robust sd); median error before "
            f"{result.bias_before_m:+.3f} m",
        ),
    )
    print(f"{'robot':>5}  offset [m]")
    for rid, o in sorted(result.offsets_m.items()):
        print(f"{rid:>5}  {o:+.3f}")
    print(
        f"{result.used} exchanges fitted, {result.left_out} left out; residual spread "
        f"{result.spread_m:.3f} m; median error before {result.bias_before_m:+.3f} m"
    )
    print(f"offsets: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
