"""Helpers for multi-process tests: start an emulator and its agents on a private loopback port
and key prefix, listen to their estimates, and always stop every process by its PID."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from radio_emulator.launch import free_port, prepare_kernels
from rfloc_agent import protocol
from rfloc_agent.messages import Estimate, Truth
from rfloc_agent.profiles import PROFILES

ROOT = Path(__file__).resolve().parents[1]
PROCESS_TIMEOUT_S = 240.0


@dataclass
class Team:
    endpoint: str
    prefix: str
    workdir: Path
    emulator: subprocess.Popen | None = None
    agents: dict[int, subprocess.Popen] = field(default_factory=dict)
    estimates: dict[tuple[int, int], Estimate] = field(default_factory=dict)
    truth: dict[int, Truth] = field(default_factory=dict)
    duplicates: int = 0

    @property
    def processes(self) -> list[subprocess.Popen]:
        return [p for p in [self.emulator, *self.agents.values()] if p is not None]


@functools.cache
def prepare() -> None:
    """Compile (in a fresh checkout) or load the kernels of every profile once per session, so
    that agents started side by side only load them and join before the emulator gives up."""
    for profile in PROFILES:
        prepare_kernels(profile)


def _popen(args: list[str], log: Path, env: dict | None = None) -> subprocess.Popen:
    handle = log.open("w")
    try:
        return subprocess.Popen(
            [sys.executable, "-m", *args],
            stdout=handle,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
            env=env,
            start_new_session=True,
        )
    finally:
        handle.close()


def zenoh_client(endpoint: str):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("connect/timeout_ms", "10000")
    return zenoh.open(c)


def start_agent(team: Team, rid: int, seed: int, extra: list[str] | None = None) -> None:
    team.agents[rid] = _popen(
        [
            "rfloc_agent.cli",
            "--robot-id",
            str(rid),
            "--seed",
            str(seed),
            "--connect",
            team.endpoint,
            "--prefix",
            team.prefix,
            "--log-level",
            "warning",
            *(extra or []),
        ],
        team.workdir / f"agent{rid}-{len(team.agents)}-{time.monotonic_ns()}.log",
    )


@contextlib.contextmanager
def running_team(
    workdir: Path,
    emulator_args: list[str],
    robots: list[int],
    seed: int,
    listen: bool = True,
    endpoint: str | None = None,
    agent_stats: bool = False,
    agent_args: tuple[str, ...] = (),
):
    """Start the emulator, a listener of estimates and truth, and one agent per robot; stop all
    after."""
    prepare()
    endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
    team = Team(endpoint, f"rfloc/test-{uuid.uuid4().hex[:12]}", workdir)
    session = None
    try:
        team.emulator = _popen(
            [
                "radio_emulator.emulator_cli",
                *emulator_args,
                "--seed",
                str(seed),
                "--listen",
                endpoint,
                "--prefix",
                team.prefix,
                "--no-progress",
                "--log-level",
                "warning",
            ],
            workdir / "emulator.log",
        )
        if listen:
            session = _connect(endpoint, team)
            keys = protocol.Keys(team.prefix)
            lock = threading.Lock()

            def on_estimate(sample) -> None:
                try:
                    est = protocol.decode_estimate(sample.payload.to_bytes())
                except protocol.ProtocolError:
                    return  # a test's own malformed traffic
                with lock:
                    if (est.src, est.slot) in team.estimates:
                        team.duplicates += 1
                    team.estimates[(est.src, est.slot)] = est

            def on_truth(sample) -> None:
                truth = protocol.decode_truth(sample.payload.to_bytes())
                with lock:
                    team.truth[truth.slot] = truth

            session.declare_subscriber(keys.estimate("*"), on_estimate)
            session.declare_subscriber(keys.truth, on_truth)
        for rid in robots:
            extra = ["--stats-json", str(workdir / f"agent{rid}.json")] if agent_stats else []
            start_agent(team, rid, seed, [*extra, *agent_args])
        yield team
    finally:
        stop_all(team.processes)
        if session is not None:
            session.close()


def _connect(endpoint: str, team: Team):
    deadline = time.monotonic() + 30
    while True:
        try:
            return zenoh_client(endpoint)
        except Exception:
            if time.monotonic() > deadline or team.emulator.poll() is not None:
                raise
            time.sleep(0.2)


def wait_exit(proc: subprocess.Popen, timeout_s: float = PROCESS_TIMEOUT_S) -> int:
    return proc.wait(timeout=timeout_s)


def stop_all(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 10
    for p in procs:
        try:
            p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
