"""What the ROS 2 face costs: ``rfloc ros2``'s CPU share during a realtime run of 5 robots
(``docs/design.md`` §6.3).

A realtime team of 5 robots runs for ``--seconds`` with ``rfloc ros2`` attached, publishing on a
ROS 2 side router of its own (a Zenoh router in this process) to which a subscriber of every
ROS 2 key of the domain is connected, so that every sample is carried. The table gives the
face's CPU time over the run's wall time (share of one core), its samples per second, and the
team's speed beside a run without the face (the face never holds up the team).

"Running" is the face's CPU time from the moment it announces its node to its exit, over that
wall time, as the face logs it: what it costs for as long as it runs. Its start-up (imports and
the type store, once, about half a second of CPU) is printed beside it, with the whole process's
share over the run, start-up in.

Target: the face's running cost at most 10 % of one core in the worst of ``--repeats`` runs
(the VM's load drifts from run to run), with every sample received; exit status 1 when missed.

Usage: ``python benchmarks/bench_ros2.py [--seconds S] [--repeats N]``
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team, free_port  # noqa: E402
from radio_emulator.tools.ros2_cli import CPU  # noqa: E402

ROBOTS = (1, 2, 3, 4, 5)
TARGET_SHARE = 0.10
DOMAIN = 11


def ros2_side(endpoint: str):
    """A Zenoh router on ``endpoint`` and a subscriber of every ROS 2 key of the domain (the
    ROS 2 side of the face), with a count of the samples it got."""
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", f'["{endpoint}"]')
    config.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(config)
    count = [0]
    lock = threading.Lock()

    def on_sample(_sample) -> None:
        with lock:
            count[0] += 1

    sub = router.declare_subscriber(f"{DOMAIN}/**", on_sample)
    return router, sub, count


def run(seconds: float, work: Path, face: bool) -> dict:
    emulator = EmulatorOptions(
        scenario="paper", duration_s=seconds, mode="realtime", log_level="error"
    )
    agents = [AgentOptions(r, range_timeout_s=0.03, log_level="error") for r in ROBOTS]
    name = "face" if face else "noface"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router, sub, count = ros2_side(endpoint)
    try:
        with Team(work / name, emulator, agents, cwd=ROOT, start_agents=False) as team:
            if face:
                team.start_ros2(endpoint, DOMAIN)
            team.start_agents()
            done = team.wait(120 + 30 * seconds, agent_timeout_s=60)
    finally:
        sub.undeclare()
        router.close()
    if done.failed or done.emulator_stats is None:
        raise RuntimeError(f"the run failed: {done.exit_codes}; see {work / name}")
    wall = done.emulator_stats["wall_s"]
    usage = done.usage.get("ros2")
    log = work / name / "ros2.log"
    text = log.read_text() if log.exists() else ""
    published = re.search(r"published (\d+) samples", text)
    running = re.search(
        CPU + r" ([\d.]+) s over ([\d.]+) s since ready .*start-up took ([\d.]+) s", text
    )
    if face and (usage is None or running is None):
        raise RuntimeError(f"the face left no CPU figures; see {log}")
    return {
        "wall_s": wall,
        "speed_x": done.emulator_stats["speed_x"],
        "share": None if usage is None else usage.cpu_s / wall,
        "running_share": float(running[1]) / float(running[2]) if running else None,
        "startup_cpu_s": float(running[3]) if running else None,
        "published": int(published[1]) if published else 0,
        "received": count[0],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="run length [s]")
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs with the face; the worst is held (default 3)"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        without = run(args.seconds, work, face=False)
        faces = [run(args.seconds, work / f"r{k}", face=True) for k in range(args.repeats)]
    shares = [f["running_share"] for f in faces]
    worst = max(range(len(faces)), key=lambda k: shares[k])
    with_face = faces[worst]
    print(f"realtime, {len(ROBOTS)} robots, {args.seconds:g} s, paper scenario")
    print(f"{args.repeats} runs with the face; the worst shown, the target held on it")
    print()
    print(f"{'':<34}{'value':>12}{'target':>10}")
    print(f"{'rfloc ros2 CPU, running':<34}{100 * shares[worst]:11.1f}%{'<= 10%':>10}")
    print(f"{'  in each run':<34}{'  '.join(f'{100 * v:.1f}%' for v in shares):>12}")
    whole = "  ".join(f"{100 * f['share']:.1f}%" for f in faces)
    print(f"{'  whole process, start-up in':<34}{whole:>12}")
    startup = "  ".join(f"{f['startup_cpu_s']:.2f}s" for f in faces)
    print(f"{'  start-up (CPU time)':<34}{startup:>12}")
    rate = with_face["published"] / with_face["wall_s"]
    print(f"{'samples published per second':<34}{rate:12.0f}")
    print(f"{'samples the ROS 2 side received':<34}{with_face['received']:12d}")
    print(f"{'samples published':<34}{with_face['published']:12d}")
    print(f"{'team speed, with / without face':<34}{with_face['speed_x']:11.2f}x{'':>10}")
    print(f"{'':<34}{without['speed_x']:11.2f}x")
    complete = all(f["received"] == f["published"] > 0 for f in faces)
    ok = max(shares) <= TARGET_SHARE and complete
    print()
    print("all met" if ok else "MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
