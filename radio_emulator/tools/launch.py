"""``rfloc-launch``: the multi-process demo on one machine.

For each run of the scenario it starts one ``radio-emulator`` process (a Zenoh router on a
loopback port) and one ``rfloc-agent`` process per robot (Zenoh clients of it), waits for the run
to finish, stops every process it started, and finally writes the report and the figures of all
runs together, as ``rfloc-sim`` does for the in-process simulation.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import signal
import sys
import time
from pathlib import Path

from radio_emulator.evaluation.report import build_report, present
from radio_emulator.evaluation.results_io import load_run
from radio_emulator.evaluation.sim_cli import add_scenario_arguments, scenario_name, scenario_runs
from radio_emulator.tools.harness import (
    AgentOptions,
    EmulatorOptions,
    ManagedProcess,
    Team,
    free_port,
    prepare_kernels,
    stop_processes,
    viewer_argv,
    viewer_port,
)
from radio_emulator.world.arena import ArenaError
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.trajectory import TrajectoryError
from rfloc_agent.argtypes import add_log_level, description, output_dir, port_number, positive_float
from rfloc_agent.options import add_estimator_arguments, estimator_config

VIEW_PORT = 8765
AGENT_EXIT_S = 15.0
"""How long the agents may take to exit after the emulator has finished a run [s]."""


def main(argv: list[str] | None = None, prog: str = "rfloc-launch") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    add_scenario_arguments(parser)
    add_estimator_arguments(parser, who="every agent")
    parser.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="TDMA pacing: lockstep (each slot waits for its rows and estimates; reproduces "
        "rfloc sim) or realtime (50-ms slots by the wall clock) (default lockstep)",
    )
    parser.add_argument(
        "--port", type=port_number, default=None, help="router port (default: a free one)"
    )
    parser.add_argument(
        "--deadline-s",
        type=positive_float,
        default=1.0,
        help="lockstep: wall-clock wait for a row or an estimate [s] (default 1)",
    )
    parser.add_argument(
        "--out",
        type=output_dir,
        default=Path("out/launch"),
        help="folder with one sub-folder per run (run0, run1, ...) holding each process's log, "
        "statistics and the run's scores",
    )
    add_log_level(parser, "warning")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--view",
        type=port_number,
        nargs="?",
        const=VIEW_PORT,
        default=None,
        metavar="PORT",
        help=f"serve a Foxglove live view of the runs (rfloc view) on ws://127.0.0.1:PORT "
        f"(default {VIEW_PORT}) and print the address to open; needs the 'view' extra",
    )
    parser.add_argument(
        "--record",
        type=output_dir,
        metavar="DIR",
        help="record each run to DIR/run<k>.mcap (rfloc recording record; needs the 'view' extra); "
        "rfloc recording report DIR/*.mcap gives the same report from the recordings",
    )
    args = parser.parse_args(argv)
    scenario = scenario_name(args)
    try:
        specs = scenario_runs(args, parser)
        measured = specs[0].ranges is not None
        agent_config = estimator_config(args, measured_ranges=measured)
        channel = ChannelConfig(delivery=args.delivery)
    except (TrajectoryError, ArenaError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    if args.record is not None:
        try:
            import foxglove  # noqa: F401  (rfloc-record's writer)
        except ImportError:
            print(
                f"{prog}: error: --record needs foxglove-sdk: pip install 'rfloc[view]'",
                file=sys.stderr,
            )
            return 2

    def on_term(*_) -> None:
        raise KeyboardInterrupt  # leaves the team's with block, which stops every process

    signal.signal(signal.SIGTERM, on_term)
    took = prepare_kernels(
        [agent_config.profile], args.mc_draws, say=lambda s: print(s, flush=True)
    )
    if took > 5.0:
        print(f"kernels ready in {took:.0f} s (kept for the next runs)", flush=True)
    results = []
    start = time.perf_counter()
    port = args.port
    with contextlib.ExitStack() as viewing:  # the viewer stops in every path
        if args.view is not None:
            port = port or free_port()  # one router port for every run: the viewer stays on
            viewer = _start_viewer(args.view, port, args.out)
            if viewer is None:
                return 2
            viewing.callback(stop_processes, [viewer])
        for r, spec in enumerate(specs):
            emulator = EmulatorOptions(
                scenario=None if args.trajectory else (args.scenario or "paper"),
                trajectory=args.trajectory,
                ranges=args.ranges,
                range_tolerance=args.range_tolerance if measured else None,
                duration_s=args.duration,
                robots=args.robots,
                delivery=args.delivery,
                warmup_s=args.warmup,
                run_index=r,
                seed=args.seed,
                mode=args.mode,
                deadline_s=args.deadline_s,
                log_level=args.log_level,
                progress=not args.no_progress,
                progress_label=f"run {r + 1}/{len(specs)}",
            )
            agents = [
                AgentOptions(
                    rid,
                    seed=spec.seed,
                    profile=agent_config.profile,
                    mc_draws=args.mc_draws,
                    ranging_schedule=args.ranging_schedule,
                    tof_bias=agent_config.ranging.tof_bias_m if measured else args.tof_bias,
                    range_offsets=args.range_offsets,
                    log_level=args.log_level,
                )
                for rid in spec.trajectory.ids
            ]
            workdir = args.out / f"run{r}"
            endpoint = f"tcp/127.0.0.1:{port}" if port else None
            try:
                recording = None if args.record is None else args.record / f"run{r}.mcap"
                with Team(
                    workdir, emulator, agents, endpoint=endpoint, recording=recording
                ) as team:
                    print(
                        f"run {r + 1}/{len(specs)}: {spec.label}, {len(agents)} agents + "
                        f"emulator on {team.endpoint}",
                        flush=True,
                    )
                    done = team.wait(120.0 + 20.0 * spec.duration_s, AGENT_EXIT_S, fail_fast=True)
            except KeyboardInterrupt:
                print(f"\n{prog}: interrupted; stopping the processes", file=sys.stderr)
                return 130
            except (TimeoutError, RuntimeError) as exc:  # RuntimeError: the recorder did not start
                print(f"{prog}: {exc}; stopping; see {workdir}", file=sys.stderr)
                return 1
            if done.failed:
                codes = ", ".join(
                    f"{name} exited with status {done.exit_codes[name]}" for name in done.failed
                )
                print(f"{prog}: {codes}; see {workdir}", file=sys.stderr)
                return 1
            late = [name for name, code in done.exit_codes.items() if code is None]
            if late:
                print(
                    f"{prog}: {', '.join(late)} did not exit in time; see {workdir}",
                    file=sys.stderr,
                )
                return 1
            if done.samples is None:
                print(f"{prog}: the emulator wrote no scores; see {workdir}", file=sys.stderr)
                return 1
            results.append(load_run(done.samples, spec))
            if recording is not None:
                print(f"recording: {recording}", flush=True)
    wall = time.perf_counter() - start
    report = build_report(
        results,
        scenario=scenario,
        profile=agent_config.profile,
        warmup_s=args.warmup,
        wall_s=wall,
        config={
            "seed": args.seed,
            "delivery": args.delivery,
            "mc_draws": args.mc_draws,
            "ranging_schedule": agent_config.ranging_schedule,
            "agent": dataclasses.asdict(agent_config),
            "mode": args.mode,
            "processes": len(specs[0].trajectory.ids) + 1,
            "channel": dataclasses.asdict(channel),
        },
    )
    present(report, results, args.report_json, args.plots)
    print(f"logs:   {args.out}{os.sep}")
    return 0


def _start_viewer(ws_port: int, router_port: int, out: Path) -> ManagedProcess | None:
    """Start ``rfloc-view`` of the runs' router and print the address to open (None, with an
    error printed, if it does not come up)."""
    import subprocess

    from radio_emulator.tools.view_cli import READY

    log = out / "view.log"
    argv = [sys.executable, "-m", *viewer_argv(f"tcp/127.0.0.1:{router_port}", ws_port)]
    with log.open("w") as handle:
        proc = ManagedProcess(
            "viewer", subprocess.Popen(argv, stdout=handle, stderr=subprocess.STDOUT), log
        )
    try:
        viewer_port(proc)
    except RuntimeError:
        stop_processes([proc])
        print(f"rfloc-launch: the live view did not start; see {log}", file=sys.stderr)
        return None
    line = next(x for x in log.read_text().splitlines() if READY in x)
    print(line[line.index(READY) :], flush=True)
    return proc


if __name__ == "__main__":
    sys.exit(main())
