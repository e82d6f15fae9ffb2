"""The team harness with real processes: every process it started is stopped when the
``with`` block is left by an error, and a failing agent is reported."""

from __future__ import annotations

import os
import signal

import pytest
from reference import ROBOTS
from teams import ROOT, prepare, unique_prefix

from radio_emulator.tools.harness import AgentOptions, EmulatorOptions, Team, agent_name

STARTUP_TIMEOUT_S = 60.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_leaving_by_an_error_stops_every_process(tmp_path):
    prepare()
    emulator = EmulatorOptions(scenario="paper", duration_s=600.0)
    agents = [AgentOptions(rid) for rid in ROBOTS]

    class BoomError(Exception):
        pass

    with pytest.raises(BoomError):
        with Team(tmp_path, emulator, agents, prefix=unique_prefix(), cwd=ROOT) as team:
            pids = [p.pid for p in team.processes.values()]
            assert len(pids) == 1 + len(ROBOTS)
            raise BoomError
    for p in team.processes.values():
        assert p.returncode == -signal.SIGTERM, (p.name, p.returncode)
        assert not _alive(p.pid)
    assert team.result().failed == []  # stopped by the harness: not a failure


def test_an_agent_that_fails_is_reported_at_once(tmp_path):
    prepare()
    emulator = EmulatorOptions(scenario="paper", duration_s=600.0, join_timeout_s=120.0)
    agents = [AgentOptions(1), AgentOptions(2, extra=("--config", str(tmp_path / "none.toml")))]
    with Team(tmp_path, emulator, agents, prefix=unique_prefix(), cwd=ROOT) as team:
        done = team.wait(STARTUP_TIMEOUT_S, fail_fast=True)
        assert team.emulator.poll() is None  # still waiting for its agents
    assert done.failed == [agent_name(2)] and done.exit_codes[agent_name(2)] == 2
    assert "none.toml" in team.agent(2).log.read_text()


def test_an_emulator_no_agent_joined_exits_with_an_error_and_what_to_do(tmp_path):
    report = tmp_path / "report.json"
    emulator = EmulatorOptions(
        scenario="paper", duration_s=5.0, join_timeout_s=1.0, extra=("--report-json", str(report))
    )
    with Team(tmp_path, emulator, [], prefix=unique_prefix(), cwd=ROOT) as team:
        done = team.wait(STARTUP_TIMEOUT_S)
    log = team.emulator.log.read_text()
    assert done.exit_codes["emulator"] == 1, log
    assert "no agent joined in 1 s" in log and "rfloc kernels build" in log
    assert "no estimate scored (0 of 100 slots run); no report written" in log
    assert not report.exists()
