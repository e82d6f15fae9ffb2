"""A viewer that stalls holds up no one (docs/design.md §1): a client subscribed to the team's
estimates and truth is frozen (SIGSTOP) during a lockstep run; the team goes on at its pace,
and its estimates equal the in-process simulator's (no loss for the team)."""

from __future__ import annotations

import itertools
import os
import select
import signal
import subprocess
import sys
import threading
import time

from reference import ROBOTS, assert_same_estimates, in_process
from teams import PROCESS_TIMEOUT_S, ROOT, WAIT_S, client, running_team, wait_for

from radio_emulator.tools.harness import EmulatorOptions
from rfloc_agent.wire import protocol
from rfloc_agent.wire.tdma import SLOT_S

LONGEST_CLOCK_GAP_S = 1.0
"""Longest the listener may wait for the next clock while the viewer is frozen [s]: a lockstep
slot takes a few milliseconds; a router held up by the frozen viewer would wait for Zenoh's
block timeout (5 s) before closing its link."""
FROZEN_S = 8.0
"""How long the viewer stays frozen [s]: long enough to fill its socket buffers."""

VIEWER = """
import sys, time, zenoh
from rfloc_agent.wire import protocol
from rfloc_agent.net.transport import client_config
keys = protocol.Keys(sys.argv[2])
session = zenoh.open(client_config([sys.argv[1]]))
subs = [session.declare_subscriber(keys.estimate("*"), lambda s: None),
        session.declare_subscriber(keys.truth, lambda s: None)]
print("subscribed", flush=True)
time.sleep(600)
"""


class ClockTimes:
    """Arrival times of the clocks a listener hears."""

    def __init__(self, session, keys_clock: str) -> None:
        self.times: list[float] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys_clock, self._on_clock)

    def _on_clock(self, sample) -> None:
        with self._lock:
            self.times.append(time.monotonic())

    def longest_gap_s(self, since: float) -> float:
        with self._lock:
            times = [t for t in self.times if t >= since]
        return max((b - a for a, b in itertools.pairwise(times)), default=0.0)

    def close(self) -> None:
        self._sub.undeclare()


def test_a_frozen_viewer_holds_up_no_lockstep_team(tmp_path):
    duration, seed = 600.0, 5
    emulator = EmulatorOptions(scenario="paper", duration_s=duration, seed=seed)
    with running_team(tmp_path / "run", emulator, ROBOTS) as (team, heard):
        session = client(team.endpoint, team)
        clocks = ClockTimes(session, protocol.Keys(team.prefix).clock)
        viewer = subprocess.Popen(
            [sys.executable, "-c", VIEWER, team.endpoint, team.prefix],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            ready, _, _ = select.select([viewer.stdout], [], [], WAIT_S)
            assert ready and viewer.stdout.readline().strip() == "subscribed"
            wait_for(lambda: heard.latest_slot() >= 200, "estimates")
            os.kill(viewer.pid, signal.SIGSTOP)
            frozen_at = time.monotonic()
            wait_for(lambda: time.monotonic() - frozen_at > FROZEN_S, "the frozen viewer")
            gap = clocks.longest_gap_s(since=frozen_at)
            os.kill(viewer.pid, signal.SIGCONT)
            done = team.wait(PROCESS_TIMEOUT_S)
        finally:
            clocks.close()
            session.close()
            viewer.kill()
            viewer.wait(WAIT_S)
    assert gap < LONGEST_CLOCK_GAP_S, f"the team waited {gap:.2f} s for a frozen viewer"
    assert set(done.exit_codes.values()) == {0}, done.exit_codes
    assert_same_estimates(heard.estimates, in_process(duration, seed), round(duration / SLOT_S))
