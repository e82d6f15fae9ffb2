"""Figures of a simulation, as in the paper: Fig. 3 (error histogram and CDF), Fig. 4 (a snapshot
with 1/2/3-sigma ellipses over ground truth), Fig. 5 (coverage vs k against the ideal), and the
error over time. Uses matplotlib's non-interactive Agg backend; writes PNG files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Ellipse as EllipsePatch

from radio_emulator.evaluation.runs import RunResult
from radio_emulator.evaluation.scoring import SIGMAS, Samples
from rfloc_agent.estimator.alignment import align_least_squares
from rfloc_agent.estimator.ellipse import confidence_ellipse, coverage_probability


def write_plots(results: list[RunResult], report: dict, directory: str | Path) -> list[Path]:
    """Write the four figures into ``directory``; returns their paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    warmup = report["warmup_s"]
    samples = Samples.concatenate([r.samples.select(r.samples.t_s >= warmup) for r in results])
    title = f"scenario {report['scenario']}, profile {report['profile']}"
    paths = [
        _error_histogram(samples, results, warmup, title, out / "fig3_error_histogram.png"),
        _coverage(report, title, out / "fig5_coverage.png"),
        _error_over_time(results[0], warmup, title, out / "error_over_time.png"),
    ]
    if results[0].snapshot is not None:
        paths.insert(1, _snapshot(results[0], title, out / "fig4_snapshot.png"))
    return paths


def _error_histogram(
    samples: Samples, results: list[RunResult], warmup: float, title: str, path: Path
) -> Path:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    err = samples.error_m
    top = max(float(np.percentile(err, 99.5)), 1e-3) if err.size else 1.0
    ax1.hist(err, bins=60, range=(0, top), color="tab:blue", alpha=0.8)
    ax1.set_xlabel("position error [m]")
    ax1.set_ylabel("count")
    ax1.set_title(f"Error histogram ({title})")
    for frame, e, style in (
        ("least-squares frame", err, "-"),
        ("paper frame", samples.paper_error_m, "--"),
    ):
        x = np.sort(e)
        ax2.plot(x, np.arange(1, x.size + 1) / max(x.size, 1), style, label=frame)
    if len(results) > 1:
        for k, r in enumerate(results):
            x = np.sort(r.samples.error_m[r.samples.t_s >= warmup])
            ax2.plot(
                x,
                np.arange(1, x.size + 1) / max(x.size, 1),
                color="grey",
                lw=0.5,
                alpha=0.6,
                label="per run (LS frame)" if k == 0 else None,
            )
    ax2.axhline(0.9, color="grey", lw=0.8, ls=":")
    ax2.set_xlim(0, top)
    ax2.set_xlabel("position error [m]")
    ax2.set_ylabel("fraction of estimates")
    ax2.set_title("Error CDF (Fig. 3)")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _snapshot(result: RunResult, title: str, path: Path) -> Path:
    est, truth_world = result.snapshot
    i = est.ids.index(est.src)
    truth = align_least_squares(truth_world, est.pos_m, i).positions
    fig, ax = plt.subplots(figsize=(7, 6))
    for k, rid in enumerate(est.ids):
        ax.plot(*truth[k], "ko", ms=9, mfc="none")
        ax.plot(*est.pos_m[k], "bx", ms=8)
        ax.plot(*np.stack([truth[k], est.pos_m[k]]).T, ":", color="grey", lw=0.8)
        ax.annotate(str(rid), truth[k], textcoords="offset points", xytext=(6, 6))
        ax.annotate(
            str(rid), est.pos_m[k], textcoords="offset points", xytext=(-12, -12), color="blue"
        )
        if rid == est.src:
            continue
        for sigma, colour in ((1, "red"), (2, "gold"), (3, "green")):
            e = confidence_ellipse(est.cov_m2[k], sigma)
            ax.add_patch(
                EllipsePatch(
                    est.pos_m[k],
                    2 * e.semi_major_m,
                    2 * e.semi_minor_m,
                    angle=np.degrees(e.angle_rad),
                    fill=False,
                    color=colour,
                    lw=1.2,
                )
            )
    ax.plot([], [], "ko", mfc="none", label="ground truth")
    ax.plot([], [], "bx", label="estimate")
    for sigma, colour in ((1, "red"), (2, "gold"), (3, "green")):
        ax.plot([], [], color=colour, label=f"{sigma}-sigma ellipse")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x [m] (robot {est.src}'s frame)")
    ax.set_ylabel("y [m]")
    ax.set_title(f"Snapshot at t = {est.t:.1f} s, {result.spec.label} (Fig. 4)\n{title}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _coverage(report: dict, title: str, path: Path) -> Path:
    ks = np.array(SIGMAS)
    fig, ax = plt.subplots(figsize=(6, 4))
    fine = np.linspace(0, ks[-1], 200)
    ax.plot(fine, 100 * coverage_probability(fine), "k-", label="ideal 1 - exp(-k^2/2)")
    ax.plot(ks, [100 * report["coverage"][str(k)] for k in ks], "o-", label="least-squares frame")
    ax.plot(
        ks,
        [100 * report["paper_frame"]["coverage"][str(k)] for k in ks],
        "s--",
        label="paper frame",
    )
    ax.plot([3, 5], [80, 95], "r*", ms=10, label="paper (Fig. 5)")
    ax.set_xlabel("k (standard deviations)")
    ax.set_ylabel("ground truth inside k-sigma ellipse [%]")
    ax.set_ylim(0, 101)
    ax.set_title(f"Coverage (Fig. 5), {title}")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _error_over_time(result: RunResult, warmup: float, title: str, path: Path) -> Path:
    s = result.samples
    fig, ax = plt.subplots(figsize=(9, 4))
    for agent in np.unique(s.agent):
        m = s.agent == agent
        t, e = s.t_s[m], s.error_m[m]
        order = np.argsort(t, kind="stable")
        t, e = t[order], e[order]
        edges = np.unique(t)
        mean = np.bincount(np.searchsorted(edges, t), weights=e) / np.bincount(
            np.searchsorted(edges, t)
        )
        ax.plot(edges, mean, lw=0.7, label=f"agent {agent}")
    ax.axvline(warmup, color="grey", ls=":", label="end of warm-up")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("mean error over team mates [m]")
    ax.set_title(f"Error over time, {result.spec.label} ({title})")
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
