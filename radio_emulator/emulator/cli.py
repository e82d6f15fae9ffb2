"""``radio-emulator``: the emulated radio medium and TDMA clock as a process (see
:mod:`radio_emulator.emulator.runtime`).

Exit codes: 0 when the run completed (or was stopped cleanly by SIGINT/SIGTERM); 1 on a runtime
failure; 2 on bad options, configuration or trajectory.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from radio_emulator.evaluation.histogram import LogHistogram
from radio_emulator.evaluation.report import build_report, measurements_of, present, versions
from radio_emulator.evaluation.sim_cli import add_scenario_arguments, scenario_name, scenario_runs
from radio_emulator.world.arena import ArenaError
from radio_emulator.world.channel import ChannelConfig
from radio_emulator.world.trajectory import TrajectoryError
from rfloc_agent.argtypes import add_log_level, description, output_file, positive_float
from rfloc_agent.net.transport import (
    DEFAULT_ENDPOINT,
    add_team_arguments,
    add_zenoh_arguments,
    configure_logging,
    spare_the_team_from_viewers,
    use_lean_runtime,
    zenoh_config,
)
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import RunInfo

if TYPE_CHECKING:
    from radio_emulator.emulator.runtime import EmulatorStats
    from radio_emulator.emulator.zenoh_log import AccessDenials
    from radio_emulator.world.spec import RunSpec

log = logging.getLogger("rfloc.emulator")


def latency_summary(stats) -> dict:
    """Median and p99 of clock(k+1) -> estimate(k) latencies per robot and overall [ms]
    (to within 0.6 %: :class:`~radio_emulator.evaluation.histogram.LogHistogram`)."""
    out = {}
    every = LogHistogram()
    for rid, hist in sorted(stats.latency_s.items()):
        out[str(rid)] = _in_ms(hist)
        every.merge(hist)
    if every.count:
        out["all"] = _in_ms(every)
    return out


def _in_ms(hist: LogHistogram) -> dict:
    s = hist.summary(1e3)
    return {"median_ms": s["median"], "p99_ms": s["p99"], "count": s["count"]}


JOIN_TIMEOUT_S = 120.0
"""How long the emulator waits for the team's agents by default [s]: agents started on a fresh
install compile their kernels first (about 30 s on 2 cores, more on a robot computer)."""


def build_parser(prog: str = "radio-emulator") -> argparse.ArgumentParser:
    """The command line of ``radio-emulator``."""
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    add_scenario_arguments(parser, runs=False)
    parser.add_argument(
        "--mode",
        dest="clock_mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="TDMA pacing (default lockstep)",
    )
    parser.add_argument(
        "--deadline-s",
        type=positive_float,
        default=1.0,
        help="lockstep: wall-clock wait for a row or an estimate [s]",
    )
    parser.add_argument(
        "--join-timeout-s",
        type=positive_float,
        default=JOIN_TIMEOUT_S,
        help=f"wait this long for every robot's agent before slot 0 [s] (default "
        f"{JOIN_TIMEOUT_S:.0f}: long enough for agents that compile their kernels first)",
    )
    parser.add_argument("--samples-out", type=output_file(), help="write the run's scores (.npz)")
    parser.add_argument("--stats-json", type=output_file(), help="write timing and drop statistics")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--progress-label", default="emulating", help="what the progress bar says it counts"
    )
    parser.add_argument(
        "--no-acl",
        action="store_true",
        help="with --tls-dir: authenticate links but apply no access control",
    )
    parser.add_argument(
        "--no-denial-log",
        action="store_true",
        help="under access control: do not read Zenoh's decisions to log and count what it "
        "denies (they cost the router some CPU per message; docs/design.md §8)",
    )
    add_log_level(parser)
    add_team_arguments(parser)
    add_zenoh_arguments(parser, default_mode="router", mode_flag="--zenoh-mode")
    return parser


def main(argv: list[str] | None = None, prog: str = "radio-emulator") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    scenario = scenario_name(args)
    try:
        specs = scenario_runs(args, parser, runs=args.run_index + 1)
        spec = specs[args.run_index]
        channel = ChannelConfig(delivery=args.delivery)
        keys = protocol.Keys.for_team(args.team, args.prefix)
        if args.clock_mode == "lockstep":  # in realtime, Zenoh's own pools (use_lean_runtime)
            use_lean_runtime()
        zconf = zenoh_config(
            args, default_mode="router", default_listen=[DEFAULT_ENDPOINT], default_connect=[]
        )
        spare_the_team_from_viewers(zconf, keys)
        if args.tls_dir is not None:
            from rfloc_agent.net import security

            acl = None if args.no_acl else security.access_control(keys, spec.trajectory.ids)
            security.apply_router_tls(zconf, args.tls_dir, acl)
    except (TrajectoryError, ArenaError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2

    from rfloc_agent.estimator.jit import compile_notice

    notice = compile_notice()
    if notice:
        print(f"{prog}: {notice}", file=sys.stderr, flush=True)

    import zenoh

    from radio_emulator.emulator.runtime import EmulatorRuntime

    report_config = {
        "seed": args.seed,
        "run_index": args.run_index,
        "delivery": args.delivery,
        "mode": args.clock_mode,
        "channel": dataclasses.asdict(channel),
    }

    # refused TLS handshakes (unknown CA, expired, no certificate) are Zenoh warnings: shown;
    # under access control its decisions are read back and the denials counted (design §8)
    zenoh_log, denials = "error", contextlib.nullcontext(None)
    if args.tls_dir is not None:
        zenoh_log += ",zenoh_link_tls=warn"
        if not (args.no_acl or args.no_denial_log):
            from radio_emulator.emulator.zenoh_log import AccessDenials
            from rfloc_agent.net.security import ACL_TRACE

            zenoh_log += "," + ACL_TRACE
            denials = AccessDenials(keys)
    zenoh.init_log_from_env_or(zenoh_log)
    show = not args.no_progress and sys.stderr.isatty()
    start = time.perf_counter()
    try:
        with (
            denials as denied,
            zenoh.open(zconf) as session,
            tqdm(total=spec.slots, unit="slot", disable=not show, desc=args.progress_label) as bar,
        ):
            runtime = EmulatorRuntime(
                session,
                spec,
                keys,
                channel,
                mode=args.clock_mode,
                deadline_s=args.deadline_s,
                join_timeout_s=args.join_timeout_s,
                progress=bar.update,
                run_info=RunInfo(
                    scenario,
                    spec.label,
                    spec.seed,
                    spec.duration_s,
                    spec.slot_s,
                    args.warmup,
                    {
                        **report_config,
                        "versions": versions(),
                        "trajectory": spec.trajectory.source,
                        "team": list(spec.trajectory.ids),
                        "measurements": measurements_of(spec),
                    },
                ),
            )
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: runtime.stop())
            result = runtime.run()
    except Exception:
        log.exception("emulator failed")
        return 1
    wall = time.perf_counter() - start
    stats = runtime.stats
    log.info(
        "done: %d slots, %d frames relayed, ranging %d ok / %d lost, %d dropped messages",
        stats.slots,
        stats.relayed,
        stats.ranging_replies,
        stats.ranging_lost,
        sum(stats.drops.values()),
    )
    if denied is not None and denied.total:
        log.warning("access control denied %d messages or declarations in all", denied.total)
    if args.samples_out:
        from radio_emulator.evaluation.results_io import save_run

        save_run(result, args.samples_out)
    if args.stats_json:
        write_stats(args.stats_json, runtime.stats, args.clock_mode, spec, wall, denied)
    if result.estimates and (args.report_json or args.plots):
        report = build_report(
            [result],
            scenario=scenario,
            profile=runtime.recorder.profiles.most_common(1)[0][0]
            if runtime.recorder.profiles
            else "unknown",
            warmup_s=args.warmup,
            wall_s=wall,
            config=report_config,
        )
        present(report, [result], args.report_json, args.plots)
    if not result.estimates:
        unwritten = "; no report written" if args.report_json or args.plots else ""
        print(
            f"{prog}: error: the run ended with no estimate scored "
            f"({stats.slots} of {spec.slots} slots run){unwritten}",
            file=sys.stderr,
        )
        return 1
    return 0


def write_stats(
    path: Path,
    stats: EmulatorStats,
    mode: str,
    spec: RunSpec,
    wall: float,
    denied: AccessDenials | None,
) -> None:
    """Write the run's timing, ranging, lateness, drop and latency statistics as JSON to
    ``path`` (``--stats-json``; the team harness reads them back)."""
    import json

    pacing = stats.pacing_error_s.summary(1e3) if stats.pacing_error_s.count else None
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        json.dumps(
            {
                "run": stats.run,
                "mode": mode,
                "slots": stats.slots,
                "wall_s": wall,
                "run_wall_s": stats.run_wall_s,
                "run_cpu_s": stats.run_cpu_s,
                "first_clock_unix": stats.first_clock_unix,
                "speed_x": stats.slots * spec.slot_s / stats.run_wall_s
                if stats.run_wall_s
                else None,
                "relayed": stats.relayed,
                "ranging_replies": stats.ranging_replies,
                "ranging_lost": stats.ranging_lost,
                "late_rows": stats.late_rows,
                "missing_rows": stats.missing_rows,
                "late_estimates_realtime": stats.late_after_next_clock,
                "estimates_over_a_minute_late": stats.forgotten_estimates,
                "late_estimates": {str(k): v for k, v in stats.late_estimates.items()},
                "drops": stats.drops,
                "drops_total": sum(stats.drops.values()),
                "acl_denials": None if denied is None else denied.snapshot(),
                "latency": latency_summary(stats),
                "pacing_error_ms": None
                if pacing is None
                else {k: pacing[k] for k in ("median", "p99", "max")},
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    sys.exit(main())
