"""What watching and keeping a run costs: the recorder's and the live viewer's CPU share, and the
recording's size per robot-hour (``docs/design.md`` §6.1, §6.2).

A realtime team of 5 robots runs for ``--seconds`` with ``rfloc-record`` (as by default:
raw messages and the live view's scenes) and ``rfloc-view`` (a WebSocket client subscribed to
every channel) attached, and once more with ``rfloc-record --no-scenes``; the table gives each
process's CPU time over the run's wall time (share of one core), and the recording's size
scaled to one robot for one hour. Two lockstep runs of the same length, without and with the
recorder, side by side, show how much the recorder slows a lockstep team, and that it keeps
every message even so.

Targets (realtime, share of one core): recorder <= 10 %, viewer <= 30 %; lockstep: the
recording holds every estimate. Exits 1 when one is missed.

Usage: ``python benchmarks/bench_recording.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import to_markdown  # noqa: E402

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team  # noqa: E402
from rfloc_agent.wire.tdma import SLOT_S  # noqa: E402

ROBOTS = (1, 2, 3, 4, 5)
TARGET_SHARE = {"recorder": 0.10, "viewer": 0.30}


def subscribe_everything(port: int, stop: threading.Event) -> threading.Thread:
    """A Foxglove WebSocket client that subscribes to every channel and reads until stopped."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    def run() -> None:
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
            while not stop.is_set():
                try:
                    frame = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        subs = [{"id": c["id"], "channelId": c["id"]} for c in msg["channels"]]
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def run(mode: str, seconds: float, work: Path, scenes: bool, view: bool, record=True) -> dict:
    emulator = EmulatorOptions(scenario="paper", duration_s=seconds, mode=mode, log_level="error")
    timeout = 0.03 if mode == "realtime" else None
    agents = [AgentOptions(r, range_timeout_s=timeout, log_level="error") for r in ROBOTS]
    kind = ("scenes" if scenes else "raw") if record else "none"
    name = f"{mode}-{kind}-{'view' if view else 'noview'}"
    path = work / f"{name}.mcap"
    stop = threading.Event()
    client = None
    with Team(work / name, emulator, agents, cwd=ROOT, start_agents=False) as team:
        if record:
            team.start_recorder(path, scenes=scenes)
        if view:
            _, port = team.start_viewer()
            client = subscribe_everything(port, stop)
        team.start_agents()
        done = team.wait(120 + 30 * seconds, agent_timeout_s=60)
        stop.set()
    if client is not None:
        client.join(5)
    if done.failed or done.emulator_stats is None:
        raise RuntimeError(f"the run failed: {done.exit_codes}; see {work / name}")
    wall = done.emulator_stats["wall_s"]
    return {
        "wall_s": wall,
        "speed_x": done.emulator_stats["speed_x"],
        "share": {n: u.cpu_s / wall for n, u in done.usage.items()},
        "bytes_per_robot_hour": path.stat().st_size / (len(ROBOTS) * seconds / 3600)
        if record
        else 0.0,
        "estimates": _estimates(path) if record else 0,
        "slots": round(seconds / SLOT_S),
    }


def _estimates(path: Path) -> int:
    from radio_emulator.tools.recording import read_recording

    return len(read_recording(path).estimates)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of each run [s]")
    args = parser.parse_args(argv)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        full = run("realtime", args.seconds, work, scenes=True, view=True)
        raw = run("realtime", args.seconds, work, scenes=False, view=False)
        print(f"Realtime, 5 robots, {args.seconds:.0f} s, recorder and viewer attached")
        print(f"{'process':>22} {'CPU share of a core':>20} {'target':>7}  verdict")
        rows = [
            ("recorder", full["share"]["recorder"], "recorder"),
            ("recorder --no-scenes", raw["share"]["recorder"], None),
            ("viewer (all channels)", full["share"]["viewer"], "viewer"),
            ("emulator", full["share"]["emulator"], None),
            ("agent 1", full["share"]["agent 1"], None),
        ]
        for label, share, target_of in rows:
            target = TARGET_SHARE.get(target_of) if target_of else None
            hit = target is None or share <= target
            ok &= hit
            verdict = "-" if target is None else ("ok" if hit else "MISSED")
            shown = "-" if target is None else f"{100 * target:.0f} %"
            print(f"{label:>22} {100 * share:>18.1f} % {shown:>7}  {verdict}")
        print("(CPU includes each process's start-up: imports, the kernels' loading)")
        print()
        print(f"{'recording':>22} {'MB per robot-hour':>20}")
        print(f"{'with scenes (default)':>22} {full['bytes_per_robot_hour'] / 1e6:>20.1f}")
        print(f"{'--no-scenes':>22} {raw['bytes_per_robot_hour'] / 1e6:>20.1f}")
        print()
        bare = run("lockstep", args.seconds, work, scenes=False, view=False, record=False)
        kept = run("lockstep", args.seconds, work, scenes=True, view=False)
        want = kept["slots"] * len(ROBOTS)
        whole = kept["estimates"] == want
        ok &= whole
        print(f"Lockstep, {args.seconds:.0f} s of virtual time, without and with the recorder")
        head = f"{'recorder':>10} {'speed_x':>8} {'recorder CPU':>13} {'estimates kept':>15}"
        print(f"{head}  verdict")
        print(f"{'none':>10} {bare['speed_x']:>8.1f} {'-':>13} {'-':>15}")
        print(
            f"{'scenes':>10} {kept['speed_x']:>8.1f} {100 * kept['share']['recorder']:>11.1f} % "
            f"{kept['estimates']:>7} / {want:<6}  {'ok' if whole else 'MISSED'}"
        )
        print(f"speed with / without the recorder: {kept['speed_x'] / bare['speed_x']:.2f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(to_markdown.main(main))
