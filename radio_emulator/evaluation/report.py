"""The evaluation report: a stable JSON document and a results table (docs/design.md §6).

Report JSON, schema version 1. Top-level fields (stable; more may be added):

===================  ==========================================================================
``schema_version``   1
``scenario``         scenario name (``paper``, ``mrclam6``, ``trajectory``)
``profile``          estimator profile
``runs``             number of runs
``robots``           team size
``simulated_s``      virtual time simulated, all runs [s]
``wall_s``           wall-clock time of the simulation, all runs [s]
``speed_x``          ``simulated_s / wall_s``
``warmup_s``         samples with ``t < warmup_s`` of each run are excluded from every metric
``samples``          number of scored (estimate, robot) pairs
``mean_error_m``     error statistics in the least-squares frame [m] (also ``median_error_m``,
                     ``p90_error_m``, ``max_error_m``, ``rms_error_m``)
``coverage``         ``{"1": f, ..., "10": f}``: fraction inside the k-sigma ellipse
``coverage_ideal``   ``1 - exp(-k^2/2)`` for the same keys
``nees_mean``        mean squared Mahalanobis distance (ideal 2)
``nees_median``      its median (ideal 2 ln 2 = 1.386)
``paper_frame``      the same error fields, ``coverage`` and ``nees_mean`` in the paper's frame
``per_run``          list of per-run objects: ``label``, ``seed``, ``duration_s``,
                     ``all_links_measured_s`` and the same metrics
``measurements``     what the radio measured: the channel model's ToF + RSSI, or a range file's
                     ToF (and RSSI if it has it), with the file's dropped rows by reason
``config``           delivery probability, Monte-Carlo draws, seed, trajectory sources (a
                     ``measurements`` entry given here, as a recording's, stands for the
                     runs' own)
===================  ==========================================================================
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from radio_emulator.evaluation.runs import RunResult
from radio_emulator.evaluation.scoring import Samples, ideal_coverage, summarise
from radio_emulator.world.spec import RunSpec

SCHEMA_VERSION = 1

PAPER_REPORTED = {
    "mean_error_m": 1.3,
    "p90_error_m": 5.0,
    "coverage": {"3": 0.80, "5": 0.95},
}
"""What the paper reports for its own simulation (section 4.3, Fig. 3 and 5): mean 1.3 m, 90 % of
errors under 5 m, over 80 % inside 3 sigma and about 95 % inside 5 sigma."""


def build_report(
    results: list[RunResult],
    *,
    scenario: str,
    profile: str,
    warmup_s: float,
    wall_s: float,
    config: dict,
) -> dict:
    """Assemble the report of a set of runs (see the module docstring for the fields)."""
    if not results:
        raise ValueError("no runs to report")
    robots = len(results[0].spec.trajectory.ids)
    simulated = sum(r.simulated_s for r in results)
    merged = Samples.concatenate([r.samples.select(r.samples.t_s >= warmup_s) for r in results])
    summary = summarise(merged, 0.0)
    per_run = []
    for r in results:
        s = summarise(r.samples, warmup_s)
        per_run.append(
            {
                "label": r.spec.label,
                "seed": r.spec.seed,
                "duration_s": r.simulated_s,
                "wall_s": r.wall_s,
                "all_links_measured_s": r.all_links_measured_s,
                **s,
            }
        )
    config = dict(config)
    measurements = config.pop("measurements", None) or measurements_of(results[0].spec)
    report = {
        "schema_version": SCHEMA_VERSION,
        "scenario": scenario,
        "profile": profile,
        "runs": len(results),
        "robots": robots,
        "simulated_s": simulated,
        "wall_s": wall_s,
        "speed_x": simulated / wall_s if wall_s > 0 else math.inf,
        "warmup_s": warmup_s,
        **summary,
        "coverage_ideal": ideal_coverage(),
        "measurements": measurements,
        "per_run": per_run,
        "config": {
            **config,
            "trajectories": sorted({r.spec.trajectory.source for r in results}),
        },
    }
    return report


def measurements_of(spec: RunSpec) -> dict:
    """The report's ``measurements``: what the run's radio measured, and for recorded ranges
    the file, its exchanges kept, its rows dropped by reason and the tolerance."""
    out: dict = {"radio": spec.measurements}
    if spec.ranges is not None:
        out.update(
            ranges=spec.ranges.source,
            exchanges=spec.ranges.exchanges,
            dropped=dict(spec.ranges.dropped),
            tolerance_s=spec.range_tolerance_s,
        )
    return out


def versions() -> dict[str, str]:
    """The versions a run's results depend on (rfloc, Python, numpy, scipy, Zenoh), for its
    metadata."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("rfloc", "numpy", "scipy", "eclipse-zenoh", "numba"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def json_safe(obj):
    """JSON-safe copy: non-finite floats become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def write_report(report: dict, path: str | Path) -> Path:
    """Write ``report`` as indented JSON (non-finite numbers as null); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    return path


def _pct(x: float | None) -> str:
    return "     -" if x is None or not math.isfinite(x) else f"{100 * x:5.1f}%"


def _m(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "     -"
    return f"{x:6.2f}" if abs(x) < 1e5 else f"{x:9.2e}"


def format_table(report: dict) -> str:
    """A plain-text results table: both frames beside the paper's figures and the ideal."""
    pf = report["paper_frame"]
    ideal = report["coverage_ideal"]
    head = (
        f"scenario {report['scenario']}, profile {report['profile']}: {report['runs']} run(s), "
        f"{report['robots']} robots, {report['simulated_s']:.0f} s simulated in "
        f"{report['wall_s']:.1f} s ({report['speed_x']:.0f}x real time); "
        f"warm-up {report['warmup_s']:g} s excluded; {report['samples']} samples"
    )
    measured = report.get("measurements")
    if measured is not None:
        head += f"\nmeasurements: {measured['radio']}"
        if "exchanges" in measured:
            dropped = ", ".join(f"{v} {k}" for k, v in measured["dropped"].items())
            head += (
                f"; {measured['exchanges']} exchanges, nearest within "
                f"{measured['tolerance_s']:g} s, dropped: {dropped or 'none'}"
            )
    if report["samples"] == 0:
        per_run = report["simulated_s"] / max(report["runs"], 1)
        return f"{head}\n\nnothing to score: each run's {per_run:g} s " + (
            f"lie within the {report['warmup_s']:g}-s warm-up (--warmup, or a longer --duration)"
            if per_run <= report["warmup_s"]
            else "gave no estimate with a team mate in it"
        )
    lines = [head, "", f"{'metric':<22}{'LS frame':>10}{'paper frame':>13}{'paper':>9}{'ideal':>9}"]
    lines.append("-" * 63)
    for key, label in (
        ("mean_error_m", "mean error [m]"),
        ("median_error_m", "median error [m]"),
        ("p90_error_m", "p90 error [m]"),
        ("max_error_m", "max error [m]"),
        ("rms_error_m", "rms error [m]"),
    ):
        paper = PAPER_REPORTED.get(key)
        lines.append(
            f"{label:<22}{_m(report[key]):>10}{_m(pf[key]):>13}"
            f"{(_m(paper) if paper is not None else '     -'):>9}{'':>9}"
        )
    for k in ("1", "2", "3", "5", "10"):
        paper = PAPER_REPORTED["coverage"].get(k)
        lines.append(
            f"{'coverage ' + k + ' sigma':<22}{_pct(report['coverage'][k]):>10}"
            f"{_pct(pf['coverage'][k]):>13}{_pct(paper):>9}{_pct(ideal[k]):>9}"
        )
    lines.append(
        f"{'mean NEES':<22}{_m(report['nees_mean']):>10}{_m(pf['nees_mean']):>13}"
        f"{'     -':>9}{_m(2.0):>9}"
    )
    lines.append(
        f"{'median NEES':<22}{_m(report['nees_median']):>10}{'':>13}"
        f"{'     -':>9}{_m(2 * math.log(2)):>9}"
    )
    if report.get("crb_samples"):
        lines.append(f"{'CRB rms [m]':<22}{_m(report['crb_rms_m']):>10}")
        lines.append(
            f"{'rms error / CRB':<22}{_m(report['rms_over_crb']):>10}{'':>13}{'     -':>9}"
            f"{_m(1.0):>9}"
        )
    if report.get("crb_actual_samples"):
        lines.append(f"{'CRB actual rms [m]':<22}{_m(report['crb_actual_rms_m']):>10}")
        lines.append(
            f"{'rms error / CRB actual':<22}{_m(report['rms_over_crb_actual']):>10}{'':>13}"
            f"{'     -':>9}{_m(1.0):>9}"
        )
    return "\n".join(lines)


def present(
    report: dict, results: list[RunResult], report_json: Path | None, plots: Path | None
) -> None:
    """Print the results table, then write the report and the figures where asked, printing
    their paths."""
    print(format_table(report))
    if report_json:
        print(f"\nreport: {write_report(report, report_json)}")
    if plots:
        from radio_emulator.evaluation.plots import write_plots

        for path in write_plots(results, report, plots):
            print(f"plot:   {path}")
