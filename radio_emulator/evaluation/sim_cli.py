"""``rfloc-sim``: the in-process simulator's command line.

Runs a scenario with every robot estimating in every slot, prints a results table, and optionally
writes the report JSON (``--report-json``) and the paper's figures (``--plots``).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple

from tqdm import tqdm

from radio_emulator.evaluation.report import build_report, present
from radio_emulator.evaluation.runs import RunResult
from radio_emulator.evaluation.simulation import run
from radio_emulator.world.arena import ArenaError
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.ranges import DEFAULT_TOLERANCE_S
from radio_emulator.world.scenarios import SCENARIOS, build_runs
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import TrajectoryError
from rfloc_agent.argtypes import (
    int_at_least,
    non_negative_float,
    output_dir,
    output_file,
    positive_float,
    probability,
)
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.options import add_estimator_arguments, estimator_config


def scenario_runs(
    args: argparse.Namespace, parser: argparse.ArgumentParser, runs: int | None = None
) -> list[RunSpec]:
    """The runs that :func:`add_scenario_arguments`' options name, ``runs`` of them (default
    ``--runs``, else the scenario's); ``parser.error`` for a bad combination of options,
    ValueError for a bad value or file."""
    scenario = scenario_name(args)
    if args.trajectory and scenario != "trajectory":
        parser.error("--trajectory goes with --scenario trajectory (or no --scenario)")
    if args.ranges is not None and args.trajectory is None:
        parser.error("--ranges needs --trajectory, the truth of the same session")
    if runs is None:
        runs = getattr(args, "runs", None)
    return build_runs(
        scenario,
        runs,
        args.duration,
        args.seed,
        args.trajectory,
        robots=args.robots,
        ranges_path=args.ranges,
        range_tolerance_s=args.range_tolerance,
    )


def scenario_name(args: argparse.Namespace) -> str:
    """The scenario the options name: ``--scenario``, else ``trajectory`` with a trajectory
    file, else ``paper``."""
    return args.scenario or ("trajectory" if args.trajectory else "paper")


def add_scenario_arguments(parser: argparse.ArgumentParser, runs: bool = True) -> None:
    """Scenario options shared by ``rfloc-sim``, the emulator and the launcher."""
    g = parser.add_argument_group("scenario")
    g.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default=None,
        help="named scenario (default: paper; 'trajectory' if --trajectory is given)",
    )
    g.add_argument(
        "--trajectory",
        type=Path,
        metavar="CSV",
        help="ground-truth CSV with header t,robot,x,y (seconds, metres)",
    )
    g.add_argument(
        "--ranges",
        type=Path,
        metavar="CSV",
        help="a real radio's recorded ranges, header t,i,j,range_m[,rssi_dbm], on the time base "
        "of --trajectory: every ranging query takes the pair's nearest recorded exchange",
    )
    g.add_argument(
        "--range-tolerance",
        type=positive_float,
        default=DEFAULT_TOLERANCE_S,
        metavar="S",
        help="farthest in time a recorded exchange may be from the query it answers "
        f"(default {DEFAULT_TOLERANCE_S:g} s; none within it: the exchange is lost)",
    )
    if runs:
        g.add_argument(
            "--runs",
            type=int_at_least(1),
            default=None,
            help="number of runs (paper: 9 = 3 arenas x 3 seeds; others: 1)",
        )
    else:
        g.add_argument(
            "--run-index",
            type=int_at_least(0),
            default=0,
            help="which run of the scenario (paper: arena r mod 3, seed seed+r)",
        )
    g.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        metavar="S",
        help="simulated seconds per run (paper: 300; others: the whole trajectory)",
    )
    g.add_argument("--seed", type=int_at_least(0), default=0, help="base seed; run r uses seed+r")
    g.add_argument(
        "--robots", type=int_at_least(3), default=5, help="team size of generated trajectories"
    )
    g.add_argument(
        "--delivery",
        type=probability,
        default=0.94,
        help="probability that a frame or ranging exchange gets through",
    )
    g.add_argument(
        "--warmup",
        type=non_negative_float,
        default=10.0,
        metavar="S",
        help="seconds at the start of each run excluded from the scores",
    )
    g.add_argument(
        "--report-json", type=output_file(), metavar="PATH", help="write the report here"
    )
    g.add_argument("--plots", type=output_dir, metavar="DIR", help="write PNG figures here")


def _run_one(args: tuple[RunSpec, AgentConfig, ChannelConfig]) -> RunResult:
    spec, agent, channel = args
    return run(spec, agent, channel)


def build_parser(prog: str = "rfloc-sim", parser_class=argparse.ArgumentParser):
    """The options of ``rfloc sim`` (``parser_class``: an ``ArgumentParser`` subclass, such as
    one whose ``error`` raises instead of exiting)."""
    parser = parser_class(
        prog=prog,
        description="Simulate a robot team ranging by RF and estimating relative positions, "
        "in one process, and score the estimates.",
    )
    add_scenario_arguments(parser)
    add_estimator_arguments(parser)
    parser.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=1,
        help="runs simulated in parallel processes (default 1)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


class Plan(NamedTuple):
    """What a simulation will run: its runs, the agents' and the channel's settings."""

    specs: list[RunSpec]
    agent: AgentConfig
    channel: ChannelConfig


def plan(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Plan:
    """What the options ``args`` (parsed by :func:`build_parser`) name. ``parser.error`` for a
    bad combination of options; ValueError (with TrajectoryError and ArenaError) for a bad
    value or file."""
    specs = scenario_runs(args, parser)
    agent = estimator_config(args, measured_ranges=specs[0].ranges is not None)
    return Plan(specs, agent, ChannelConfig(delivery=args.delivery))


def simulate(
    args: argparse.Namespace, planned: Plan, progress: bool = False
) -> tuple[dict, list[RunResult]]:
    """Run a :func:`plan` of ``args`` and score it: the report
    (:mod:`radio_emulator.evaluation.report`) and each run's results. ``progress`` shows a
    progress bar on a terminal."""
    specs, agent, channel = planned
    scenario = scenario_name(args)
    total_slots = sum(s.slots for s in specs)
    show = progress and sys.stderr.isatty()
    start = time.perf_counter()
    with tqdm(total=total_slots, unit="slot", disable=not show, desc="simulating") as bar:
        if args.jobs == 1:
            results = [run(s, agent, channel, progress=bar.update) for s in specs]
        else:
            with ProcessPoolExecutor(max_workers=min(args.jobs, os.cpu_count() or 1)) as pool:
                results = []
                for r in pool.map(_run_one, [(s, agent, channel) for s in specs]):
                    results.append(r)
                    bar.update(r.slots)
    wall = time.perf_counter() - start
    report = build_report(
        results,
        scenario=scenario,
        profile=agent.profile,
        warmup_s=args.warmup,
        wall_s=wall,
        config={
            "seed": args.seed,
            "delivery": args.delivery,
            "mc_draws": args.mc_draws,
            "jobs": args.jobs,
            "agent": dataclasses.asdict(agent),
            "channel": dataclasses.asdict(channel),
        },
    )
    return report, results


def main(argv: list[str] | None = None, prog: str = "rfloc-sim") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        planned = plan(args, parser)
    except (TrajectoryError, ArenaError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    report, results = simulate(args, planned, progress=not args.no_progress)
    present(report, results, args.report_json, args.plots)
    return 0


if __name__ == "__main__":
    sys.exit(main())
