"""``rfloc-launch``: the multi-process demo on one machine.

For each run of the scenario it starts one ``radio-emulator`` process (a Zenoh router on a
loopback port) and one ``rfloc-agent`` process per robot (Zenoh clients of it), waits for the run
to finish, stops every process it started, and finally writes the report and the figures of all
runs together, as ``rfloc-sim`` does for the in-process simulation.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from radio_emulator.arena import ArenaError
from radio_emulator.channel import ChannelConfig
from radio_emulator.report import build_report, present
from radio_emulator.results_io import load_run
from radio_emulator.scenarios import build_runs
from radio_emulator.sim_cli import add_scenario_arguments
from radio_emulator.trajectory import TrajectoryError
from rfloc_agent.profiles import DEFAULT_PROFILE, PROFILES


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_processes(procs: list[subprocess.Popen], timeout_s: float = 5.0) -> None:
    """SIGTERM every process still running, wait, then SIGKILL what is left."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


def prepare_kernels(profile: str = DEFAULT_PROFILE, mc_draws: int = 10) -> float:
    """Load the compiled kernels that the agents of ``profile`` and the emulator use, compiling
    them first in a fresh checkout; returns the time it took [s].

    numba keeps them in its on-disk cache, so the processes started afterwards only load them
    (about a second). Without this, the first run of a fresh checkout would have every agent
    compile the same kernels side by side (about 30 s each, alone on 2 cores) while the
    emulator waits for them only ``--join-timeout-s`` (30 s).
    """
    from radio_emulator.channel import warm_up_draws
    from rfloc_agent.config import AgentConfig
    from rfloc_agent.core import warm_up

    start = time.perf_counter()
    warm_up(AgentConfig(profile=profile, mc_draws=mc_draws))
    warm_up_draws()
    return time.perf_counter() - start


def scenario_args(args: argparse.Namespace) -> list[str]:
    out = ["--duration", str(args.duration)] if args.duration else []
    if args.trajectory:
        out += ["--trajectory", str(args.trajectory)]
    else:
        out += ["--scenario", args.scenario or "paper"]
    return out + [
        "--robots",
        str(args.robots),
        "--delivery",
        str(args.delivery),
        "--warmup",
        str(args.warmup),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="rfloc-launch", description=__doc__.split("\n")[0])
    add_scenario_arguments(parser)
    parser.add_argument(
        "--profile",
        choices=PROFILES,
        default=DEFAULT_PROFILE,
        help=f"estimator profile of every agent (default {DEFAULT_PROFILE})",
    )
    parser.add_argument("--mc-draws", type=int, default=10)
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--port", type=int, default=None, help="router port (default: a free one)")
    parser.add_argument("--deadline-s", type=float, default=1.0)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/launch"),
        help="folder for per-run scores and process logs",
    )
    parser.add_argument(
        "--log-level", default="warning", choices=("debug", "info", "warning", "error")
    )
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    scenario = args.scenario or ("trajectory" if args.trajectory else "paper")
    try:
        specs = build_runs(
            scenario, args.runs, args.duration, args.seed, args.trajectory, robots=args.robots
        )
        channel = ChannelConfig(delivery=args.delivery)
    except (TrajectoryError, ArenaError, ValueError) as exc:
        print(f"rfloc-launch: error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)

    def on_term(*_) -> None:
        raise KeyboardInterrupt  # run the cleanup in the finally blocks below

    signal.signal(signal.SIGTERM, on_term)
    print("loading the compiled kernels (a fresh checkout compiles them first: ~30 s)", flush=True)
    took = prepare_kernels(args.profile, args.mc_draws)
    if took > 5.0:
        print(f"compiled in {took:.0f} s (cached for the next runs)", flush=True)
    results = []
    start = time.perf_counter()
    py = sys.executable
    for r, spec in enumerate(specs):
        port = args.port or free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        samples = args.out / f"run{r}.npz"
        samples.unlink(missing_ok=True)
        logs = [open(args.out / f"run{r}-emulator.log", "w")]
        emulator_cmd = [
            py,
            "-m",
            "radio_emulator.emulator_cli",
            *scenario_args(args),
            "--run-index",
            str(r),
            "--seed",
            str(args.seed),
            "--mode",
            args.mode,
            "--listen",
            endpoint,
            "--samples-out",
            str(samples),
            "--deadline-s",
            str(args.deadline_s),
            "--log-level",
            args.log_level,
            *(["--no-progress"] if args.no_progress else []),
        ]
        procs: list[subprocess.Popen] = []
        print(
            f"run {r + 1}/{len(specs)}: {spec.label}, {len(spec.trajectory.ids)} agents + "
            f"emulator on {endpoint}",
            flush=True,
        )
        try:
            procs.append(subprocess.Popen(emulator_cmd, stdout=logs[0], stderr=None))
            for rid in spec.trajectory.ids:
                log = open(args.out / f"run{r}-agent{rid}.log", "w")
                logs.append(log)
                procs.append(
                    subprocess.Popen(
                        [
                            py,
                            "-m",
                            "rfloc_agent.cli",
                            "--robot-id",
                            str(rid),
                            "--seed",
                            str(spec.seed),
                            "--profile",
                            args.profile,
                            "--mc-draws",
                            str(args.mc_draws),
                            "--connect",
                            endpoint,
                            "--log-level",
                            args.log_level,
                        ],
                        stdout=log,
                        stderr=log,
                    )
                )
            limit = time.monotonic() + 120.0 + 20.0 * spec.duration_s
            while (code := procs[0].poll()) is None:
                failed = [p for p in procs[1:] if p.poll() not in (None, 0)]
                if failed:
                    print(
                        f"rfloc-launch: agent {failed[0].args[4]} exited with status "
                        f"{failed[0].returncode}; see {args.out}",
                        file=sys.stderr,
                    )
                    return 1
                if time.monotonic() > limit:
                    raise subprocess.TimeoutExpired(emulator_cmd, limit)
                time.sleep(0.1)
            if code != 0:
                print(
                    f"rfloc-launch: the emulator exited with status {code}; see {logs[0].name}",
                    file=sys.stderr,
                )
                return 1
            for p in procs[1:]:
                p.wait(timeout=15)
        except KeyboardInterrupt:
            print("\nrfloc-launch: interrupted; stopping the processes", file=sys.stderr)
            return 130
        except subprocess.TimeoutExpired:
            print("rfloc-launch: a process did not finish in time; stopping", file=sys.stderr)
            return 1
        finally:
            stop_processes(procs)
            for f in logs:
                f.close()
        bad = [p.args[4] for p in procs[1:] if p.returncode not in (0, -signal.SIGTERM)]
        if bad:
            print(f"rfloc-launch: agent(s) {bad} failed; see {args.out}", file=sys.stderr)
        results.append(load_run(samples, spec))
    wall = time.perf_counter() - start
    report = build_report(
        results,
        scenario=scenario,
        profile=args.profile,
        warmup_s=args.warmup,
        wall_s=wall,
        config={
            "seed": args.seed,
            "delivery": args.delivery,
            "mc_draws": args.mc_draws,
            "mode": args.mode,
            "processes": len(specs[0].trajectory.ids) + 1,
            "channel": dataclasses.asdict(channel),
        },
    )
    present(report, results, args.report_json, args.plots)
    print(f"logs:   {args.out}{os.sep}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
