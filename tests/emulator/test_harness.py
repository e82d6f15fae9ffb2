"""The team harness without Zenoh: the command lines it writes are the commands' own, and
the processes it starts are reaped with their usage and stopped in every path."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from radio_emulator.emulator import cli as emulator_cli
from radio_emulator.tools.harness import (
    AgentOptions,
    EmulatorOptions,
    ManagedProcess,
    free_port,
    stop_processes,
)
from rfloc_agent import cli as agent_cli

STOP_GRACE_S = 1.0
EXIT_TIMEOUT_S = 10.0


def test_the_emulator_command_line_parses_to_the_options_given(tmp_path):
    options = EmulatorOptions(
        scenario="paper",
        duration_s=12.5,
        robots=4,
        delivery=0.8,
        warmup_s=3.0,
        run_index=2,
        seed=7,
        mode="realtime",
        deadline_s=0.5,
        join_timeout_s=9.0,
        extra=("--team", "blue"),
    )
    stats, samples = tmp_path / "e.json", tmp_path / "r.npz"
    argv = options.argv("tcp/127.0.0.1:7000", "rfloc/t1", stats, samples)
    assert argv[0] == "radio_emulator.emulator.cli"
    args = emulator_cli.build_parser().parse_args(argv[1:])
    assert (args.scenario, args.duration, args.robots, args.delivery, args.warmup) == (
        "paper",
        12.5,
        4,
        0.8,
        3.0,
    )
    assert (args.run_index, args.seed, args.clock_mode, args.deadline_s) == (2, 7, "realtime", 0.5)
    assert args.join_timeout_s == 9.0 and args.listen == ["tcp/127.0.0.1:7000"]
    assert (args.prefix, args.team, args.stats_json, args.samples_out) == (
        "rfloc/t1",
        "blue",
        stats,
        samples,
    )
    assert args.no_progress and args.log_level == "warning"
    shown = dataclasses.replace(options, progress=True, progress_label="run 2/9")
    args = emulator_cli.build_parser().parse_args(
        shown.argv("tcp/127.0.0.1:7000", None, stats, samples)[1:]
    )
    assert not args.no_progress and args.progress_label == "run 2/9"
    defaults = emulator_cli.build_parser().parse_args(
        EmulatorOptions().argv("tcp/127.0.0.1:7000", None, stats, samples)[1:]
    )
    assert defaults.scenario is None and defaults.duration is None and defaults.prefix is None
    assert defaults.progress_label == "emulating"


def test_the_agent_command_line_parses_to_the_options_given(tmp_path):
    options = AgentOptions(3, seed=9, profile="paper", mc_draws=20, range_timeout_s=0.04)
    argv = options.argv("tcp/10.0.0.1:7447", "rfloc/t2", tmp_path / "a.json")
    assert argv[0] == "rfloc_agent.cli"
    args = agent_cli.build_parser().parse_args(argv[1:])
    assert (args.robot_id, args.seed, args.profile, args.mc_draws) == (3, 9, "paper", 20)
    assert args.range_timeout_s == 0.04 and args.connect == ["tcp/10.0.0.1:7447"]
    assert args.prefix == "rfloc/t2" and args.stats_json == tmp_path / "a.json"


def _child(code: str, tmp_path: Path, name: str) -> ManagedProcess:
    log = tmp_path / f"{name}.log"
    with log.open("w") as handle:
        popen = subprocess.Popen([sys.executable, "-c", code], stdout=handle, stderr=handle)
    return ManagedProcess(name, popen, log)


BALLAST_MB = 300


def test_peak_memory_is_the_process_own_not_its_parents(tmp_path):
    """ru_maxrss of a child includes its parent's memory at the exec; the harness reports the
    child's own high-water mark."""
    ballast = bytearray(BALLAST_MB << 20)  # touched: resident in this process
    small = _child("import time; time.sleep(1.0)", tmp_path, "small")
    big = _child(
        f"b = bytearray({BALLAST_MB} << 20); import time; time.sleep(1.0)", tmp_path, "big"
    )
    assert small.wait(EXIT_TIMEOUT_S) == 0 and big.wait(EXIT_TIMEOUT_S) == 0
    assert small.usage is not None and big.usage is not None
    assert small.usage.max_rss_mb < BALLAST_MB / 3
    assert big.usage.max_rss_mb > BALLAST_MB
    del ballast


def test_a_process_that_exits_is_reaped_with_its_usage(tmp_path):
    p = _child("sum(range(3_000_000))", tmp_path, "busy")
    assert p.wait(EXIT_TIMEOUT_S) == 0
    assert p.usage is not None and p.usage.cpu_s > 0 and p.usage.max_rss_mb > 1
    sleeper = _child("import time; time.sleep(30)", tmp_path, "sleeper")
    try:
        with pytest.raises(TimeoutError, match=r"sleeper did not exit within 0\.1 s"):
            sleeper.wait(0.1)
    finally:
        stop_processes([sleeper], grace_s=STOP_GRACE_S)
    assert sleeper.returncode == -signal.SIGTERM


def test_stopping_terms_then_kills_what_ignores_sigterm(tmp_path):
    polite = _child("import time; time.sleep(60)", tmp_path, "polite")
    stubborn = _child(
        "import signal, time\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "print('ready', flush=True)\n"
        "time.sleep(60)",
        tmp_path,
        "stubborn",
    )
    try:
        deadline = time.monotonic() + EXIT_TIMEOUT_S
        while "ready" not in stubborn.log.read_text():  # SIGTERM is ignored from here on
            assert time.monotonic() < deadline
            time.sleep(0.02)
    finally:
        start = time.monotonic()
        stop_processes([polite, stubborn], grace_s=STOP_GRACE_S)
    assert polite.returncode == -signal.SIGTERM
    assert stubborn.returncode == -signal.SIGKILL
    assert time.monotonic() - start < STOP_GRACE_S + EXIT_TIMEOUT_S


def test_free_ports_are_free():
    import socket

    port = free_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # nothing holds it
