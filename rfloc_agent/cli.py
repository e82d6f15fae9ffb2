"""``rfloc-agent``: one robot's estimator as a process.

An agent outlives runs: after a run's final clock it waits for the next run (a robot computer
keeps one agent up across runs); ``--exit-at-end`` makes it exit after its first run instead
(the launcher and the tests).

Exit codes: 0 after the run's end with ``--exit-at-end``, or a clean stop on SIGINT/SIGTERM;
1 on a runtime failure; 2 on bad options or configuration, when another agent already runs
for this robot, or when the robot is not in the run's team.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

from rfloc_agent.argtypes import (
    add_log_level,
    description,
    non_negative_float,
    output_file,
    positive_float,
)
from rfloc_agent.net.transport import (
    DEFAULT_ENDPOINT,
    add_team_arguments,
    add_zenoh_arguments,
    configure_logging,
    open_session,
    use_lean_runtime,
    zenoh_config,
)
from rfloc_agent.options import add_estimator_arguments, estimator_config
from rfloc_agent.runtime import CLAIM_WAIT_S, AgentRuntime
from rfloc_agent.session.slots import EARLY_QUERY_WAIT_S
from rfloc_agent.wire import protocol

log = logging.getLogger("rfloc.agent")


def build_parser(prog: str = "rfloc-agent") -> argparse.ArgumentParser:
    """The command line of ``rfloc-agent``."""
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    parser.add_argument("--robot-id", type=int, required=True, help="this robot's id")
    add_estimator_arguments(parser, config_file=True, who="this robot")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Monte-Carlo draws")
    parser.add_argument("--config", type=Path, help="TOML file with [agent] and [ranging] tables")
    parser.add_argument(
        "--range-timeout-s",
        type=positive_float,
        default=2.0,
        help="how long a ranging exchange may take once its slot has started [s] (the query "
        f"goes out a slot early and may wait up to {EARLY_QUERY_WAIT_S:g} s more for its slot); "
        "use ~0.02 on a real 50 ms TDMA",
    )
    parser.add_argument(
        "--exit-at-end",
        action="store_true",
        help="exit after the first run's end (default: wait for the next run)",
    )
    parser.add_argument(
        "--claim-wait-s",
        type=non_negative_float,
        default=CLAIM_WAIT_S,
        help="how long to wait for another live agent of this robot to go before refusing to "
        "start with status 2 [s] (a computer that lost power leaves its token at the router "
        "until the transport lease ends)",
    )
    add_log_level(parser)
    parser.add_argument(
        "--stats-json", type=output_file(), help="write slot, ranging and drop counts here at exit"
    )
    add_team_arguments(parser)
    add_zenoh_arguments(parser, default_mode="client")
    return parser


def main(argv: list[str] | None = None, prog: str = "rfloc-agent") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    configure_logging(args.log_level)
    if args.robot_id < 0 or args.seed < 0:
        parser.error("--robot-id and --seed must be >= 0")

    def make_config():
        config = zenoh_config(
            args, default_mode="client", default_listen=[], default_connect=[DEFAULT_ENDPOINT]
        )
        if args.tls_dir is not None:
            from rfloc_agent.net.security import apply_client_tls, robot_name

            apply_client_tls(config, args.tls_dir, robot_name(args.robot_id))
        return config

    try:
        config = estimator_config(args, config_file=args.config)
        keys = protocol.Keys.for_team(args.team, args.prefix)
        # validates the Zenoh options now, so that mistakes exit with status 2
        make_config()
        if args.tls_dir is not None:
            from rfloc_agent.net.security import check_identity, robot_name

            problems = check_identity(args.tls_dir, robot_name(args.robot_id))
            if problems:
                raise ValueError("; ".join(problems))
    except ValueError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2

    from rfloc_agent.estimator.jit import compile_notice

    notice = compile_notice()
    if notice:
        print(f"{prog}: robot {args.robot_id}: {notice}", file=sys.stderr, flush=True)

    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    runtime: AgentRuntime | None = None

    def on_signal(*_) -> None:
        stop.set()
        if runtime is not None:
            runtime.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    use_lean_runtime()

    def why_refused(endpoints: list[str]) -> str | None:
        if args.tls_dir is None:
            return None
        from rfloc_agent.net.security import robot_name, why_refused

        tls = [e for e in endpoints if e.startswith("tls/")]
        if not tls:
            return f"--tls-dir is given but no endpoint is tls/: {endpoints}"
        return why_refused(args.tls_dir, robot_name(args.robot_id), tls[0])

    try:
        session = open_session(make_config, stop, log, f"robot {args.robot_id}", why_refused)
        if session is None:
            return 0
        with session:
            runtime = AgentRuntime(
                session,
                args.robot_id,
                keys,
                config,
                args.seed,
                args.range_timeout_s,
                exit_at_end=args.exit_at_end,
                claim_wait_s=args.claim_wait_s,
            )
            if stop.is_set():
                runtime.stop()
            stats = runtime.run()
    except Exception:
        log.exception("robot %d failed", args.robot_id)
        return 1
    log.info(
        "robot %d done: %d run(s), %d slots, %d estimates, ranging %d ok / %d lost, %d dropped",
        args.robot_id,
        stats.runs,
        stats.slots,
        stats.estimates,
        stats.ranging_ok,
        stats.ranging_lost,
        sum(stats.drops.values()),
    )
    if args.stats_json:
        import dataclasses
        import json

        args.stats_json.parent.mkdir(parents=True, exist_ok=True)
        args.stats_json.write_text(json.dumps(dataclasses.asdict(stats), indent=2) + "\n")
    if stats.status:
        print(f"{prog}: error: {stats.message}", file=sys.stderr)
    return stats.status


if __name__ == "__main__":
    sys.exit(main())
