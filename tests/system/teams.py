"""Helpers of the multi-process tests: a team of processes through the harness on a private
loopback port and key prefix, and a listener of what it publishes.

Every wait has a timeout and every process started is stopped by its PID, in every path
(:class:`radio_emulator.tools.harness.Team`).
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team, prepare_kernels
from rfloc_agent.estimator.profiles import PROFILES
from rfloc_agent.net.transport import client_config
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Clock, Estimate, Truth

ROOT = Path(__file__).resolve().parents[2]
PROCESS_TIMEOUT_S = 240.0
"""Longest a test waits for a run of its team to finish [s]."""
CONNECT_TIMEOUT_S = 30.0
WAIT_S = 60.0
"""Longest wait for something a test expects of a running team [s]."""


def prepare() -> None:
    """Compile (in a fresh checkout) or load the kernels of every profile, once per session,
    so that agents started side by side only load them and join before the emulator gives up."""
    prepare_kernels(PROFILES)


def unique_prefix() -> str:
    """A key prefix no other test run uses."""
    return f"rfloc/test-{uuid.uuid4().hex[:12]}"


def client(
    endpoint: str,
    team: Team | None = None,
    tls_dir: Path | None = None,
    name: str | None = None,
    timeout_s: float = CONNECT_TIMEOUT_S,
):
    """A Zenoh client session of the team's router, retried while the router starts (until
    ``timeout_s``, or until the emulator has exited); with ``tls_dir``, authenticated as
    ``name`` (default: the team's certificates' viewer) when the team is under mutual TLS."""
    import zenoh

    if tls_dir is None and team is not None:
        tls_dir = team.emulator_options.tls_dir
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(client_config([endpoint], tls_dir, name))
        except zenoh.ZError:
            gone = team is not None and team.emulator.poll() is not None
            if gone or time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def wait_for(condition, what: str, timeout_s: float = WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def last_clock(fuzzer, keys: protocol.Keys) -> Clock:
    """The first clock heard by ``fuzzer`` from now on (the forger learns the run's id)."""
    sub = fuzzer.declare_subscriber(keys.clock)
    try:
        deadline = time.monotonic() + WAIT_S
        while (sample := sub.try_recv()) is None:
            assert time.monotonic() < deadline, "no clock heard"
            time.sleep(0.005)
        return protocol.decode_clock(sample.payload.to_bytes())
    finally:
        sub.undeclare()


class Listener:
    """Every estimate and truth a team publishes, decoded, by ``(robot, slot)`` and slot;
    and, for teams that take part in several runs, every estimate and the first clock of each
    run.

    Attributes
    ----------
    estimates : dict of (int, int) to Estimate
    truth : dict of int to Truth
    duplicates : int
        Estimates heard twice for one robot and slot.
    by_run : dict of int to dict of (int, int) to Estimate
        The estimates of each run (by run id).
    first_clock : dict of int to int
        The first slot of each run whose clock was heard (by run id), in order of arrival.
    """

    def __init__(self, session, prefix: str) -> None:
        self.estimates: dict[tuple[int, int], Estimate] = {}
        self.truth: dict[int, Truth] = {}
        self.duplicates = 0
        self.by_run: dict[int, dict[tuple[int, int], Estimate]] = {}
        self.first_clock: dict[int, int] = {}
        self._lock = threading.Lock()
        keys = protocol.Keys(prefix)
        self._subscribers = [
            session.declare_subscriber(keys.estimate("*"), self._on_estimate),
            session.declare_subscriber(keys.truth, self._on_truth),
            session.declare_subscriber(keys.clock, self._on_clock),
        ]

    def _on_clock(self, sample) -> None:
        try:
            clock = protocol.decode_clock(sample.payload.to_bytes())
        except protocol.ProtocolError:
            return
        with self._lock:
            self.first_clock.setdefault(clock.run, clock.slot)

    def _on_estimate(self, sample) -> None:
        try:
            est = protocol.decode_estimate(sample.payload.to_bytes())
        except protocol.ProtocolError:
            return  # a test's own malformed traffic
        with self._lock:
            if (est.src, est.slot) in self.estimates:
                self.duplicates += 1
            self.estimates[(est.src, est.slot)] = est
            self.by_run.setdefault(est.run, {})[(est.src, est.slot)] = est

    def _on_truth(self, sample) -> None:
        try:
            truth = protocol.decode_truth(sample.payload.to_bytes())
        except protocol.ProtocolError:
            return  # a test's own malformed traffic
        with self._lock:
            self.truth[truth.slot] = truth

    def latest_slot(self) -> int:
        """The highest slot of any estimate heard (-1 before the first)."""
        with self._lock:
            return max((k for _, k in self.estimates), default=-1)

    def close(self) -> None:
        for s in self._subscribers:
            s.undeclare()


@contextlib.contextmanager
def running_team(
    workdir: Path,
    emulator: EmulatorOptions,
    robots: Sequence[int],
    listen: bool = True,
    prefix: str | None = None,
    start_agents: bool = True,
    **agent_options,
) -> Iterator[tuple[Team, Listener | None]]:
    """The emulator and one agent per robot (every agent with the emulator's seed and
    ``agent_options``, and its certificates if the emulator has a ``tls_dir``) on a private
    port and prefix (default: a new one), with a listener of estimates and truth (the viewer,
    under TLS); with ``start_agents=False`` the caller starts them (``team.start_agents()``);
    everything is stopped afterwards."""
    prepare()
    agent_options.setdefault("tls_dir", emulator.tls_dir)
    agents = [AgentOptions(rid, seed=emulator.seed, **agent_options) for rid in robots]
    session = listener = None
    with Team(
        workdir, emulator, agents, prefix=prefix or unique_prefix(), cwd=ROOT, start_agents=False
    ) as team:
        try:
            if listen:  # before the agents: it hears every slot
                session = client(team.endpoint, team)
                listener = Listener(session, team.prefix)
            if start_agents:
                team.start_agents()
            yield team, listener
        finally:
            if listener is not None:
                listener.close()
            if session is not None:
                session.close()
