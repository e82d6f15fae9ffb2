"""What a robot computer needs to run one agent: memory, start-up time and CPU per slot.

* **Memory by dependency**: a child process imports what an agent imports, one step at a
  time, and prints its resident memory after each (Python, numpy, msgpack, Zenoh, the agent's
  modules, then the kernels loaded by a warm-up), once with the native kernel module
  (``rfloc-kernels build``) and once compiling just in time with numba (``RFLOC_NATIVE=0``).
* **A realtime team of 5** for ``--seconds`` with each backend: per agent its start-up (from
  the process's start to its liveliness token, the agents started one after the other so each
  starts alone as on its own computer, the kernels cached), peak RSS, and CPU per slot after
  start-up. Targets (issue 12): peak RSS at most 120 MB and start-up under 2 s with the native
  kernels.
* **Larger teams** (``--teams``, native kernels): agents' CPU per slot and peak RSS and the
  emulator's CPU per slot at n = 10, 20, all on this machine (their CPU per slot is what each
  would need on its own computer; sharing 2 cores adds contention).

The native module is built first if it is missing (about a minute). Prints tables and exits
non-zero when a target is missed.

Usage: ``python benchmarks/bench_agent.py [--seconds S] [--teams 10,20]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.tools import kernels_cli  # noqa: E402
from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team, agent_name  # noqa: E402
from rfloc_agent.wire.tdma import SLOT_S  # noqa: E402

RSS_TARGET_MB = 120.0
STARTUP_TARGET_S = 2.0
BACKENDS = {"native": "1", "numba": "0"}
"""Backend name -> RFLOC_NATIVE."""
UP_PATTERN = r"robot {id} up on"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")

IMPORT_STEPS = """
import sys
def rss():
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmRSS'):
                return int(line.split()[1]) / 1024
out = [('python', rss())]
import numpy; out.append(('numpy', rss()))
import msgpack; out.append(('msgpack', rss()))
import zenoh; out.append(('zenoh', rss()))
import rfloc_agent.runtime, rfloc_agent.cli; out.append(('rfloc agent modules', rss()))
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.estimator.core import warm_up
from rfloc_agent.estimator.jit import kernel_backend
warm_up(AgentConfig())
out.append(('kernels loaded (warm-up)', rss()))
out.append(('numba imported', 'numba' in sys.modules))
out.append(('backend', kernel_backend()))
import json; print(json.dumps(out))
"""


def import_steps(native: str) -> list:
    done = subprocess.run(
        [sys.executable, "-c", IMPORT_STEPS],
        env=dict(os.environ, RFLOC_NATIVE=native),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
        cwd=ROOT,
    )
    return json.loads(done.stdout)


def cpu_s(pid: int) -> float:
    """CPU time (user + system) of a running process [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def realtime_team(robots: int, seconds: float, native: str, work: Path) -> dict:
    """A realtime team whose agents start one after the other; per agent start-up, CPU at
    start-up, and after the run its usage; the emulator's usage and slots."""
    env = dict(os.environ, RFLOC_NATIVE=native)
    emulator = EmulatorOptions(
        scenario="paper", duration_s=seconds, robots=robots, mode="realtime", log_level="error"
    )
    agents = [
        AgentOptions(rid, range_timeout_s=0.04, log_level="info") for rid in range(1, robots + 1)
    ]
    startup: dict[int, float] = {}
    startup_cpu: dict[int, float] = {}
    with Team(work, emulator, agents, cwd=ROOT, env=env, start_agents=False) as team:
        for options in agents:
            start = time.monotonic()
            process = team.start_agent(options)
            process.wait_for_log(UP_PATTERN.format(id=options.robot_id), timeout_s=120)
            startup[options.robot_id] = time.monotonic() - start
            startup_cpu[options.robot_id] = cpu_s(process.pid)
        done = team.wait(120 + 3 * seconds)
    if done.failed or done.emulator_stats is None:
        raise RuntimeError(f"the run failed: {done.exit_codes}; see {work}")
    slots = done.emulator_stats["slots"]
    per_agent = {
        rid: {
            "startup_s": startup[rid],
            "rss_mb": done.usage[agent_name(rid)].max_rss_mb,
            "cpu_ms_per_slot": 1e3 * (done.usage[agent_name(rid)].cpu_s - startup_cpu[rid]) / slots,
        }
        for rid in startup
    }
    return {
        "agents": per_agent,
        "emulator_cpu_ms_per_slot": 1e3 * done.usage["emulator"].cpu_s / slots,
        "emulator_rss_mb": done.usage["emulator"].max_rss_mb,
        "late": done.emulator_stats.get("late_estimates_realtime", 0),
        "slots": slots,
    }


def _range(values: list[float], fmt: str) -> str:
    low, high = min(values), max(values)
    return (
        format(low, fmt)
        if format(low, fmt) == format(high, fmt)
        else (f"{format(low, fmt)}-{format(high, fmt)}")
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="realtime seconds per team")
    parser.add_argument(
        "--teams", default="10,20", help="larger team sizes, native kernels ('' to skip)"
    )
    args = parser.parse_args(argv)
    if kernels_cli.main(["build"]) != 0:
        return 1
    ok = True

    steps = {name: import_steps(native) for name, native in BACKENDS.items()}
    print("\nResident memory of an agent's process as it imports what it uses [MB]")
    print(f"{'step':>26} " + " ".join(f"{name:>8}" for name in BACKENDS))
    for k, (label, _) in enumerate(steps["native"]):
        values = [steps[name][k][1] for name in BACKENDS]
        cells = [f"{v:>8.1f}" if isinstance(v, float) else f"{v!s:>8}" for v in values]
        print(f"{label:>26} " + " ".join(cells))

    with tempfile.TemporaryDirectory(prefix="bench-agent-") as tmp:
        work = Path(tmp)
        print(f"\nRealtime, 5 robots, {args.seconds:.0f} s; agents started one after another")
        print(
            f"{'backend':>8} {'start-up [s]':>13} {'peak RSS [MB]':>14} {'CPU/slot [ms]':>14}"
            f" {'late':>5}  targets RSS <= {RSS_TARGET_MB:.0f} MB, start-up < "
            f"{STARTUP_TARGET_S:.0f} s"
        )
        for name, native in BACKENDS.items():
            r = realtime_team(5, args.seconds, native, work / f"five-{name}")
            a = list(r["agents"].values())
            rss = [x["rss_mb"] for x in a]
            up = [x["startup_s"] for x in a]
            verdict = "-"
            if name == "native":
                hit = max(rss) <= RSS_TARGET_MB and max(up) < STARTUP_TARGET_S
                ok &= hit
                verdict = "ok" if hit else "MISSED"
            print(
                f"{name:>8} {_range(up, '.2f'):>13} {_range(rss, '.0f'):>14} "
                f"{_range([x['cpu_ms_per_slot'] for x in a], '.2f'):>14} {r['late']:>5}  "
                f"{verdict}"
            )

        teams = [int(t) for t in args.teams.split(",") if t.strip()]
        if teams:
            print(
                f"\nRealtime teams on this machine, native kernels, {args.seconds:.0f} s: what "
                "each computer needs"
            )
            print(
                f"{'robots':>7} {'agent CPU/slot [ms]':>20} {'agent RSS [MB]':>15} "
                f"{'agent CPU [% core]':>19} {'emulator CPU/slot [ms]':>23} {'late':>6}"
            )
        for n in teams:
            r = realtime_team(n, args.seconds, "1", work / f"team-{n}")
            a = list(r["agents"].values())
            cpu = [x["cpu_ms_per_slot"] for x in a]
            print(
                f"{n:>7} {_range(cpu, '.2f'):>20} {_range([x['rss_mb'] for x in a], '.0f'):>15}"
                f" {_range([100 * c / (1e3 * SLOT_S) for c in cpu], '.1f'):>19}"
                f" {r['emulator_cpu_ms_per_slot']:>23.2f} {r['late']:>6}"
            )
    print("\n(CPU per slot of an agent: after its start-up; the emulator's includes its own)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
