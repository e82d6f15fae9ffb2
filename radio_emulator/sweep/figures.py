"""A sweep's figures (``docs/design.md`` §6.4): each figure field of the study against each
axis, one line per profile (and per value of any other axis), the mean across seeds with its
95 % interval shaded; a coverage figure also shows the ideal Gaussian coverage."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from radio_emulator.sweep.study import Study

IDEAL_COVERAGE = {k: 1.0 - math.exp(-k * k / 2.0) for k in range(1, 11)}
"""Share of a 2-D Gaussian inside its k-sigma ellipse: ``1 - exp(-k²/2)``."""
LINES_BY = "profile"
"""The axis drawn as lines rather than along x."""


def _label(field: str) -> str:
    if field.startswith("coverage."):
        return f"coverage at {field.split('.', 1)[1]} sigma"
    return field.replace("_", " ")


def _numeric(values) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def write_figures(study: Study, summary: list[dict], directory: str | Path) -> list[Path]:
    """One PNG per figure field and axis (but the profile axis, which is the lines) of more
    than one value: ``<field>-vs-<axis>.png`` under ``directory``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for axis, values in study.axes.items():
        if (axis == LINES_BY and len(study.axes) > 1) or len(values) < 2:
            continue
        others = [a for a in study.axes if a != axis]
        for field in study.figures:
            out.append(_figure(study, summary, axis, values, others, field, directory))
    return out


def _figure(study, summary, axis, values, others, field, directory) -> Path:
    numeric = _numeric(values)
    positions = {v: (v if numeric else k) for k, v in enumerate(values)}
    lines: dict[tuple, list[tuple]] = {}
    for row in summary:
        group = tuple((a, row[f"cell.{a}"]) for a in others)
        lines.setdefault(group, []).append(
            (
                positions[row[f"cell.{axis}"]],
                row[f"{field}.mean"],
                row[f"{field}.ci95_low"],
                row[f"{field}.ci95_high"],
            )
        )
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for group, points in lines.items():
        points.sort()
        x = [p[0] for p in points]
        label = ", ".join(f"{a} {v}" for a, v in group) or field
        (line,) = ax.plot(x, [p[1] for p in points], marker="o", label=label)
        low = [p[2] for p in points]
        if not all(math.isnan(v) for v in low):
            ax.fill_between(x, low, [p[3] for p in points], color=line.get_color(), alpha=0.2, lw=0)
    if field.startswith("coverage."):
        k = field.split(".", 1)[1]
        if k.isdigit() and int(k) in IDEAL_COVERAGE:
            ideal = IDEAL_COVERAGE[int(k)]
            ax.axhline(ideal, color="k", ls=":", lw=1, label=f"ideal ({100 * ideal:.1f} %)")
    if not numeric:
        ax.set_xticks(list(positions.values()), [str(v) for v in values])
    ax.set_xlabel(axis.replace("_", " "))
    ax.set_ylabel(_label(field))
    seeds = len(study.seeds)
    ax.set_title(
        f"{study.name}: {_label(field)} against {axis.replace('_', ' ')} "
        f"({seeds} seed{'s' if seeds > 1 else ''}, 95 % interval)",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = directory / f"{field}-vs-{axis}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
