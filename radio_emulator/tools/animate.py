"""``rfloc-animate``: a picture of a run -- an animation (GIF, or MP4 with ffmpeg) of the
estimates with their 1/2/3-σ ellipses over the truth, one robot's view or every robot's
(placed by the scoring's alignment, ``radio_emulator/tools/view.py``), with the mean error over time
beneath (``docs/design.md`` §6.2).

The run comes from a recording (``rfloc-record``) or is simulated in-process
(``--simulate SCENARIO``). ``--frame-png`` also writes one frame as a PNG (the README's).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rfloc_agent.argtypes import int_at_least, output_file, positive_float
from rfloc_agent.estimator.alignment import rotation_matrix
from rfloc_agent.estimator.ellipse import confidence_ellipse

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def build_parser(prog: str = "rfloc-animate") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Animate a run: estimates with their ellipses over the truth, error beneath.",
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--recording", type=Path, help="an MCAP recording (rfloc recording record)")
    source.add_argument("--simulate", metavar="SCENARIO", help="simulate a scenario's first run")
    parser.add_argument(
        "out", type=output_file((".gif", ".mp4")), help="the animation (.gif, or .mp4 with ffmpeg)"
    )
    parser.add_argument("--duration", type=positive_float, default=60.0, help="simulated time [s]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation")
    parser.add_argument("--robot", type=int, default=None, help="one robot's view (default all)")
    parser.add_argument("--every", type=int_at_least(1), default=10, help="one frame every N slots")
    parser.add_argument("--fps", type=int_at_least(1), default=10, help="frames per second")
    parser.add_argument(
        "--frame-png", type=output_file((".png",)), help="also write the middle frame as a PNG"
    )
    return parser


def simulated(scenario: str, duration: float, seed: int):
    """Estimates and truth of a simulated run (the first of ``scenario``)."""
    from radio_emulator.evaluation.simulation import Simulation
    from radio_emulator.world.scenarios import build_runs

    spec = build_runs(scenario, 1, duration, seed)[0]
    sim = Simulation(spec)
    estimates, truth = [], {}
    for k in range(spec.slots):
        truth[k] = sim.medium.truth(k)
        estimates.extend(sim.step(k))
    estimates.extend(sim.finish())
    return estimates, truth, spec.label


def frames_of(estimates, truth, robot: int | None, every: int):
    """Per shown slot: the truth and the placed views (of ``robot`` or all), and the mean
    error of every slot so far."""
    from radio_emulator.tools.view import view_of

    by_slot: dict[int, list] = {}
    errors: dict[int, list[float]] = {}
    for est in estimates:
        if (robot is not None and est.src != robot) or est.slot not in truth:
            continue
        view = view_of(est, truth[est.slot])
        if view is None:
            continue
        by_slot.setdefault(est.slot, []).append(view)
        errors.setdefault(est.slot, []).extend(view.error_m.values())
    slots = sorted(truth)
    mean_err = np.array([np.mean(errors[k]) if k in errors else np.nan for k in slots])
    shown = [k for k in slots[::every] if k in by_slot]
    return shown, by_slot, slots, mean_err


def main(argv: list[str] | None = None, prog: str = "rfloc-animate") -> int:
    args = build_parser(prog).parse_args(argv)
    if args.recording is not None:
        try:
            from radio_emulator.tools.recording import RecordingError, read_recording

            rec = read_recording(args.recording)
        except ImportError as exc:
            print(
                f"{prog}: error: {exc.name} is not installed: pip install 'rfloc[view]'",
                file=sys.stderr,
            )
            return 2
        except RecordingError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        estimates, truth, label = rec.estimates, rec.truth, rec.info.label
    else:
        try:
            estimates, truth, label = simulated(args.simulate, args.duration, args.seed)
        except ValueError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
    shown, by_slot, slots, mean_err = frames_of(estimates, truth, args.robot, args.every)
    if not shown:
        print(f"{prog}: error: no estimate to show (a run inside its first slots?)")
        return 1
    write_animation(args, shown, by_slot, truth, slots, mean_err, label)
    return 0


def write_animation(args, shown, by_slot, truth, slots, mean_err, label) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Ellipse
    from tqdm import tqdm

    from radio_emulator.tools.view import to_world

    all_pos = np.concatenate([truth[k].pos_m for k in slots])
    lo, hi = all_pos.min(axis=0) - 3.0, all_pos.max(axis=0) + 3.0
    t = np.array([truth[k].t for k in slots])
    fig, (ax, ax_err) = plt.subplots(
        2, 1, figsize=(7, 6.5), gridspec_kw={"height_ratios": [3, 1]}, layout="constrained"
    )
    who = "every robot's view" if args.robot is None else f"robot {args.robot}'s view"

    def draw(slot: int) -> None:
        ax.clear()
        ax_err.clear()
        tr = truth[slot]
        ax.scatter(tr.pos_m[:, 0], tr.pos_m[:, 1], s=60, c="0.3", marker="s", label="truth")
        for rid, (x, y) in zip(tr.ids, tr.pos_m, strict=True):
            ax.annotate(str(rid), (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
        for view in by_slot[slot]:
            colour = COLOURS[tr.ids.index(view.src) % len(COLOURS)]
            world = to_world(view)
            R = rotation_matrix(view.yaw_rad)
            for k, rid in enumerate(view.ids):
                if rid == view.src:
                    continue
                cov = R.T @ view.cov_m2[k] @ R
                for sigma in (1, 2, 3):
                    e = confidence_ellipse(cov, sigma)
                    ax.add_patch(
                        Ellipse(
                            world[k],
                            2 * e.semi_major_m,
                            2 * e.semi_minor_m,
                            angle=np.degrees(e.angle_rad),
                            fill=False,
                            lw=0.8,
                            alpha=0.9 / sigma,
                            color=colour,
                        )
                    )
                ax.plot(*world[k], "o", ms=3, color=colour)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"{label}: {who}, 1/2/3-sigma ellipses, t = {tr.t:5.1f} s", fontsize=10)
        upto = t <= tr.t
        ax_err.plot(t[upto], mean_err[upto], lw=0.8)
        ax_err.set_xlim(t[0], t[-1])
        ax_err.set_ylim(0, max(np.nanmax(mean_err) * 1.1, 0.5))
        ax_err.set_xlabel("t [s]")
        ax_err.set_ylabel("mean error [m]")

    if args.frame_png is not None:
        args.frame_png.parent.mkdir(parents=True, exist_ok=True)
        draw(shown[len(shown) // 2])
        fig.savefig(args.frame_png, dpi=90)
        print(f"frame: {args.frame_png}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    writer = (
        animation.FFMpegWriter(fps=args.fps)
        if args.out.suffix == ".mp4"
        else animation.PillowWriter(fps=args.fps)
    )
    with writer.saving(fig, str(args.out), dpi=80):
        for slot in tqdm(shown, unit="frame", disable=not sys.stderr.isatty()):
            draw(slot)
            writer.grab_frame()
    plt.close(fig)
    print(f"animation: {args.out} ({len(shown)} frames)")


if __name__ == "__main__":
    sys.exit(main())
