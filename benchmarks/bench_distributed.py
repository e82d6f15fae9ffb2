"""The distributed system's speed: lockstep throughput and realtime latency.

* **Throughput**: the emulator and 5 agent processes in lockstep over loopback Zenoh for
  ``--duration`` virtual seconds; ``speed_x`` = virtual time / wall time from clock(0) to the
  final clock; median of ``--repeat`` runs (a shared 2-core VM varies by +-10 % from run to
  run), for agents of each profile. Target >= 20x with the paper profile. Beside it, the
  in-process simulator on the same run, alternating with the lockstep runs, and the ratio of
  the medians (target >= 0.35 for each profile: the multi-process run at least a third of the
  simulator's speed, issue 12). Then each run's CPU time per slot from clock(0) to the final
  clock (start-up left out; every thread of every process): the emulator's, each agent's, the
  team's against the simulator's, and how busy the team kept the cores (reported; where the
  multi-process cost goes is in ``docs/design.md`` §10).
* **Real time** (agents of the default profile): 5 robots for ``--realtime`` seconds of
  wall-clock time in realtime mode: slot pacing error, latency from clock(k+1) to each agent's
  estimate(k) (median, p99; target p99 <= 10 ms), late estimates (after the next clock) and
  missed ones, CPU time and peak RSS per process.
* **Plain TCP against mutual TLS with access control**, one after the other in the same run
  (``--secure`` seconds each, realtime): estimate latency (median, p99) and a client's connect
  time (``zenoh.open`` to the emulator's router, median and p90 of 10), and the emulator's CPU
  time (the difference: mTLS, access control and the reading of its denials,
  ``docs/design.md`` §8).
  Reported, no target.

Prints tables and exits non-zero when a target is missed.

Usage: ``python benchmarks/bench_distributed.py [--duration S] [--realtime S]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team  # noqa: E402
from rfloc_agent.estimator.profiles import DEFAULT_PROFILE  # noqa: E402
from rfloc_agent.wire.tdma import SLOT_S  # noqa: E402

THROUGHPUT_TARGET_X = {"paper": 20.0}
RATIO_TO_SIMULATOR_TARGET = 0.35
"""The throughput target holds for the paper profile's agents (issue 3); the improved profile's
estimate costs about 80 us more per agent and slot, and its throughput is reported beside it."""
PROFILES = ("paper", "improved")
LATENCY_P99_TARGET_MS = 10.0
ROBOTS = (1, 2, 3, 4, 5)
RANGE_TIMEOUT_S = {"lockstep": 2.0, "realtime": 0.04}


CORES = len(os.sched_getaffinity(0))
"""The cores this benchmark may use."""
CONNECTS = 10
"""Client connections timed per transport."""


def run_team(
    mode: str,
    duration_s: float,
    workdir: Path,
    profile: str = DEFAULT_PROFILE,
    tls_dir: Path | None = None,
    connect_times: list[float] | None = None,
    robots: int = len(ROBOTS),
) -> tuple[dict, dict]:
    """Run the emulator and ``robots`` agents (under mutual TLS with ``tls_dir``); returns
    the emulator's stats and per-process usage. With ``connect_times``, time
    :data:`CONNECTS` client connections to the router during the run into it [ms]."""
    emulator = EmulatorOptions(
        scenario="paper",
        duration_s=duration_s,
        robots=robots,
        mode=mode,
        log_level="error",
        tls_dir=tls_dir,
    )
    agents = [
        AgentOptions(
            rid,
            profile=profile,
            range_timeout_s=RANGE_TIMEOUT_S[mode],
            log_level="error",
            tls_dir=tls_dir,
        )
        for rid in range(1, robots + 1)
    ]
    name = (mode if tls_dir is None else f"{mode}-mtls") + f"-{robots}"
    with Team(workdir / name, emulator, agents, cwd=ROOT) as team:
        if connect_times is not None:
            connect_times += time_connects(team.endpoint, tls_dir)
        done = team.wait(120 + 30 * duration_s)
    if done.failed or done.emulator_stats is None:
        raise RuntimeError(f"the run failed: {done.exit_codes}; see {workdir / mode}")
    usage = {name: {"cpu_s": u.cpu_s, "max_rss_mb": u.max_rss_mb} for name, u in done.usage.items()}
    usage["emulator"]["run_cpu_s"] = done.emulator_stats["run_cpu_s"]
    for rid, stats in done.agent_stats.items():
        usage[f"agent {rid}"]["predicted_only"] = stats.get("predicted_only", 0)
        usage[f"agent {rid}"]["run_cpu_s"] = stats["run_cpu_s"]
    return done.emulator_stats, usage


LARGE_P99_TARGET_MS = 50.0
LARGE_LATE_TARGET = 0.001
"""Issue 12: with 20 agents on one 2-core machine, p99 under one slot, < 0.1 % late."""


def large_team(seconds: float, robots: int, work: Path) -> bool:
    """A realtime team of ``robots`` agents and the emulator on this machine: estimate latency
    and late estimates against the targets, and the emulator's CPU per slot."""
    s, usage = run_team("realtime", seconds, work, robots=robots)
    lat = s["latency"]["all"]
    expected = s["slots"] * robots
    late = s.get("late_estimates_realtime", 0)
    late_share = late / max(expected, 1)
    hit = lat["p99_ms"] < LARGE_P99_TARGET_MS and late_share < LARGE_LATE_TARGET
    print(f"Real time, {robots} robots on one machine, {seconds:.0f} s of 50 ms slots")
    agents = [u for n, u in usage.items() if n != "emulator"]
    predicted = sum(u.get("predicted_only", 0) for u in agents)
    print(
        f"{'estimates':>10} {'missed':>7} {'late':>6} {'late [%]':>9} {'predicted [%]':>14} "
        f"{'latency med [ms]':>17} {'p99':>7}  targets p99 < {LARGE_P99_TARGET_MS:.0f} ms, late < "
        f"{100 * LARGE_LATE_TARGET:.1f} %"
    )
    print(
        f"{lat['count']:>10} {expected - lat['count']:>7} {late:>6} {100 * late_share:>9.2f} "
        f"{100 * predicted / max(expected, 1):>14.2f} {lat['median_ms']:>17.2f} "
        f"{lat['p99_ms']:>7.2f}  {'ok' if hit else 'MISSED'}"
    )
    print(
        "(predicted: estimates an agent behind real time finished with its tracker's "
        "prediction only, on time but without that slot's MDS)"
    )
    emu = usage["emulator"]["cpu_s"]
    per_slot = [1e3 * u["cpu_s"] / s["slots"] for u in agents]
    print(
        f"emulator CPU {1e3 * emu / s['slots']:.2f} ms per slot; each agent's "
        f"{min(per_slot):.2f}-{max(per_slot):.2f} ms, all agents' {sum(per_slot):.1f} ms of the "
        f"{1e3 * SLOT_S * CORES:.0f} ms that {CORES} cores have per slot; agents' peak RSS "
        f"{min(u['max_rss_mb'] for u in agents):.0f}-{max(u['max_rss_mb'] for u in agents):.0f}"
        " MB (CPU includes start-up)"
    )
    return hit


def simulator_speed(duration_s: float, profile: str) -> tuple[float, float]:
    """The in-process simulator's speed on the lockstep benchmark's run (the paper scenario's
    first run, seed 0): virtual over wall time, the kernels already loaded after the first;
    and its CPU time per slot [ms]."""
    from radio_emulator.evaluation.simulation import run
    from radio_emulator.world.scenarios import build_runs
    from rfloc_agent.estimator.profiles import AgentConfig

    spec = build_runs("paper", 1, duration_s, 0)[0]
    cpu = time.process_time()
    result = run(spec, AgentConfig(profile=profile))
    cpu = time.process_time() - cpu
    return result.simulated_s / result.wall_s, 1e3 * cpu / spec.slots


def lockstep_cpu(stats: dict, usage: dict) -> tuple[float, list[float], float]:
    """A lockstep run's CPU time per slot [ms] from clock(0) to the final clock, start-up left
    out: the emulator's, each agent's, and the share of the machine's cores it kept busy."""
    slots = stats["slots"]
    emulator = 1e3 * usage["emulator"]["run_cpu_s"] / slots
    agents = [1e3 * u["run_cpu_s"] / slots for name, u in usage.items() if name != "emulator"]
    wall_per_slot_ms = 1e3 * stats["run_wall_s"] / slots
    busy = (emulator + sum(agents)) / (wall_per_slot_ms * CORES)
    return emulator, agents, busy


def time_connects(endpoint: str, tls_dir: Path | None) -> list[float]:
    """Time :data:`CONNECTS` client sessions opened to the router at ``endpoint`` [ms] (the
    first, which waits for the router to start, is not counted)."""
    import zenoh

    from rfloc_agent.net.transport import client_config

    deadline = time.monotonic() + 60
    while True:  # the router is starting
        try:
            zenoh.open(client_config([endpoint], tls_dir)).close()
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
    times = []
    for _ in range(CONNECTS):
        config = client_config([endpoint], tls_dir)
        start = time.perf_counter()
        session = zenoh.open(config)
        times.append(1e3 * (time.perf_counter() - start))
        session.close()
    return times


def compare_transports(seconds: float, work: Path) -> None:
    """Realtime over plain TCP, then under mutual TLS with access control (the team's
    certificates made here), and a table of both."""
    from rfloc_agent.net.security import create_team_certificates
    from rfloc_agent.wire.protocol import Keys

    certs = work / "certs"
    create_team_certificates(certs, ROBOTS, ["127.0.0.1"], Keys())
    print(
        f"Plain TCP against mutual TLS + access control, realtime, 5 robots, {seconds:.0f} s each"
    )
    print(
        f"{'transport':>10} {'latency med [ms]':>17} {'p99':>7} {'late':>5} "
        f"{'connect med [ms]':>17} {'p90':>7} {'emulator CPU [s]':>17}"
    )
    for label, tls_dir in (("tcp", None), ("mtls+acl", certs)):
        connects: list[float] = []
        s, usage = run_team("realtime", seconds, work, tls_dir=tls_dir, connect_times=connects)
        lat = s["latency"]["all"]
        late = s.get("late_estimates_realtime", 0)
        p90 = statistics.quantiles(connects, n=10)[-1]
        cpu = usage["emulator"]["cpu_s"]
        print(
            f"{label:>10} {lat['median_ms']:>17.2f} {lat['p99_ms']:>7.2f} {late:>5} "
            f"{statistics.median(connects):>17.2f} {p90:>7.2f} {cpu:>17.2f}"
        )
    print(
        f"(emulator CPU includes its start-up; the difference between the rows is what mTLS, "
        f"access control and reading its denials cost over {seconds / SLOT_S:.0f} slots)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="lockstep virtual seconds")
    parser.add_argument(
        "--realtime", type=float, default=60.0, help="realtime wall seconds (0: skip)"
    )
    parser.add_argument(
        "--repeat", type=int, default=3, help="lockstep runs (median counts; 0: skip)"
    )
    parser.add_argument(
        "--secure",
        type=float,
        default=30.0,
        help="realtime wall seconds of each of the TCP and mTLS runs (0: skip them)",
    )
    parser.add_argument(
        "--large-robots", type=int, default=20, help="robots of the large realtime team"
    )
    parser.add_argument(
        "--large-realtime",
        type=float,
        default=60.0,
        help="realtime wall seconds of the large team, all on this machine (0: skip)",
    )
    args = parser.parse_args(argv)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.repeat > 0:
            print("Lockstep throughput, 5 agents + emulator, loopback Zenoh")
            print(
                f"{'profile':>9} {'runs':>5} {'virtual [s]':>12} {'speed_x min':>12} {'median':>7}"
                f" {'max':>6} {'target':>7}  verdict"
            )
            ratios, costs = [], []
            for profile in PROFILES:
                speeds, simulated, team_cpu, sim_cpu = [], [], [], []
                for _ in range(args.repeat):  # alternating: the machine's drift hits both
                    stats, usage = run_team("lockstep", args.duration, work, profile)
                    speeds.append(stats["speed_x"])
                    team_cpu.append(lockstep_cpu(stats, usage))
                    sim_speed, sim_ms = simulator_speed(args.duration, profile)
                    simulated.append(sim_speed)
                    sim_cpu.append(sim_ms)
                costs.append((profile, team_cpu, sim_cpu))
                speed = statistics.median(speeds)
                target = THROUGHPUT_TARGET_X.get(profile)
                hit = target is None or speed >= target
                ok &= hit
                verdict = "(no target)" if target is None else ("ok" if hit else "MISSED")
                print(
                    f"{profile:>9} {len(speeds):>5} {args.duration:>12.0f} {min(speeds):>12.1f}"
                    f" {speed:>7.1f} {max(speeds):>6.1f} {target or '-':>7}  {verdict}"
                )
                ratios.append((profile, speed, statistics.median(simulated)))
            print("\nLockstep against the in-process simulator, same run, same profile")
            head = f"{'profile':>9} {'lockstep':>9} {'simulator':>10} {'ratio':>6} {'target':>7}"
            print(f"{head}  verdict")
            for profile, speed, sim in ratios:
                hit = speed / sim >= RATIO_TO_SIMULATOR_TARGET
                ok &= hit
                print(
                    f"{profile:>9} {speed:>8.1f}x {sim:>9.1f}x {speed / sim:>6.2f} "
                    f"{RATIO_TO_SIMULATOR_TARGET:>7}  {'ok' if hit else 'MISSED'}"
                )
            print(
                "\nCPU per slot [ms], clock(0) to the final clock (start-up left out), medians of"
                " the runs"
            )
            print(
                f"{'profile':>9} {'emulator':>9} {'each agent':>11} {'team':>6} {'simulator':>10}"
                f" {'team/simulator':>15} {'cores busy':>11}"
            )
            for profile, team_cpu, sim_cpu in costs:
                emulator = statistics.median(c[0] for c in team_cpu)
                each = [a for c in team_cpu for a in c[1]]
                team = statistics.median(c[0] + sum(c[1]) for c in team_cpu)
                sim = statistics.median(sim_cpu)
                busy = statistics.median(c[2] for c in team_cpu)
                spread = f"{min(each):.2f}-{max(each):.2f}"
                print(
                    f"{profile:>9} {emulator:>9.2f} {spread:>11} {team:>6.2f} {sim:>10.2f}"
                    f" {team / sim:>15.1f} {100 * busy:>10.0f}%"
                )
            print(
                f"(cores busy: the team's CPU over the wall time of the {CORES} cores;"
                " reported, no target)"
            )
        if args.realtime > 0:
            print()
            s, usage = run_team("realtime", args.realtime, work)
            lat = s["latency"]["all"]
            slots = s["slots"]
            expected = slots * len(ROBOTS)
            late = s.get("late_estimates_realtime", 0)
            hit = lat["p99_ms"] <= LATENCY_P99_TARGET_MS
            ok &= hit
            pacing = s["pacing_error_ms"]
            print(f"Real time, 5 robots, {args.realtime:.0f} s of 50 ms slots")
            print(f"{'slots':>6} {'pacing med [ms]':>16} {'p99':>7} {'max':>7}")
            print(
                f"{slots:>6} {pacing['median']:>16.3f} {pacing['p99']:>7.3f} {pacing['max']:>7.3f}"
            )
            print(
                f"{'estimates':>10} {'missed':>7} {'late':>5} {'latency med [ms]':>17} {'p99':>7}"
                f" {'target':>7}  verdict"
            )
            print(
                f"{lat['count']:>10} {expected - lat['count']:>7} {late:>5} "
                f"{lat['median_ms']:>17.2f} {lat['p99_ms']:>7.2f} {LATENCY_P99_TARGET_MS:>7.0f}  "
                f"{'ok' if hit else 'MISSED'}"
            )
            print(f"\n{'process':>10} {'CPU [s]':>8} {'CPU [%]':>8} {'peak RSS [MB]':>14}")
            wall = s["wall_s"]
            for name, u in usage.items():
                print(
                    f"{name:>10} {u['cpu_s']:>8.2f} {100 * u['cpu_s'] / wall:>8.1f} "
                    f"{u['max_rss_mb']:>14.0f}"
                )
            print("\n(CPU includes start-up: imports and loading the compiled kernels)")
        if args.large_realtime > 0:
            print()
            ok &= large_team(args.large_realtime, args.large_robots, work)
        if args.secure > 0:
            print()
            compare_transports(args.secure, work)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
