"""``rfloc-replay``: a recording published back onto Zenoh reaches a subscriber whole -- every
message on its key, under another prefix if asked, in the recorded order -- and is paced by
the run's virtual time (docs/design.md §6.1)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections import Counter

from recordings import record_simulation
from teams import ROOT, WAIT_S, client, unique_prefix

from radio_emulator.tools.harness import free_port
from radio_emulator.tools.recording import read_recording
from rfloc_agent.wire import protocol

RECORDED = protocol.Keys("rfloc/recorded")
DURATION_S = 20.0
RUN = 0xFEED_0000_0000_0001
SPEED = 10.0
PACING_SLACK = 0.9
"""A paced replay may not finish sooner than this share of the run's time over the speed."""


def simulated_recording(path):
    """A 20-s simulated run of the paper scenario, recorded as rfloc-record would."""
    record_simulation(path, RECORDED, RUN, 7, DURATION_S)
    return read_recording(path)


class Heard:
    def __init__(self, session, prefix: str) -> None:
        self.counts: Counter[str] = Counter()
        self.robot_1_slots: list[int] = []
        self._estimate_1 = protocol.Keys(prefix).estimate(1)
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(f"{prefix}/**", self._on)

    def _on(self, sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            self.counts[key] += 1
            if key == self._estimate_1:
                self.robot_1_slots.append(protocol.decode_estimate(sample.payload.to_bytes()).slot)

    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())


def replay(path, endpoint: str, prefix: str, speed: float):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "radio_emulator.tools.replay_cli",
            str(path),
            "--listen",
            endpoint,
            "--prefix",
            prefix,
            "--speed",
            str(speed),
            "--wait-s",
            str(WAIT_S),
            "--no-progress",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_a_replay_reaches_a_subscriber_whole_and_paced(tmp_path):
    rec = simulated_recording(tmp_path / "run.mcap")
    expected = {
        k.replace(RECORDED.prefix, "P", 1): n
        for k, n in rec.counts.items()
        if not k.endswith("@liveliness")
    }
    for speed in (0.0, SPEED):
        prefix, endpoint = unique_prefix(), f"tcp/127.0.0.1:{free_port()}"
        proc = replay(tmp_path / "run.mcap", endpoint, prefix, speed)
        session = None
        try:
            session = client(endpoint)
            heard = Heard(session, prefix)
            start = time.monotonic()
            out, _ = proc.communicate(timeout=WAIT_S * 2)
            took = time.monotonic() - start
            deadline = time.monotonic() + WAIT_S  # the last messages may still be on the way
            while heard.total() < sum(expected.values()) and time.monotonic() < deadline:
                time.sleep(0.05)
            got = {k.replace(prefix, "P", 1): n for k, n in heard.counts.items()}
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(WAIT_S)
            if session is not None:
                session.close()
        assert proc.returncode == 0, out
        assert got == expected, (speed, got, expected)
        assert heard.robot_1_slots == [e.slot for e in rec.estimates if e.src == 1]  # in order
        if speed:
            assert took >= PACING_SLACK * (DURATION_S - rec.info.slot_s) / speed, took
