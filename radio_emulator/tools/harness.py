"""The team harness: one emulator and its agents as processes, started, waited for and stopped
in every path.

:class:`Team` is the one place that writes the command lines of ``radio-emulator`` and
``rfloc-agent``; ``rfloc-launch``, the multi-process tests and the benchmarks all run teams
through it::

    with Team(workdir, EmulatorOptions(scenario="paper", duration_s=60.0),
              [AgentOptions(rid) for rid in (1, 2, 3, 4, 5)]) as team:
        result = team.wait(timeout_s=600)
    result.emulator_stats["speed_x"], result.usage["agent 1"].max_rss_mb

By default the emulator listens on a free loopback port; give ``endpoint`` (and ``namespaces``,
to run each process inside a network namespace with ``ip netns exec``) for anything else. Each
process writes its log into ``workdir``; the emulator's statistics and scores, and each agent's
statistics, are written there too and read back into the :class:`TeamResult`. Leaving the
``with`` block stops every process still running: SIGTERM, then SIGKILL after a grace period.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import importlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rfloc_agent.options import to_argv

EMULATOR = "emulator"
"""The emulator's name in a team's process table; agents are named ``agent <id>``."""
RECORDER = "recorder"
VIEWER = "viewer"
READY_TIMEOUT_S = 30.0
"""Longest wait for a started recorder to hear the team [s]."""
STOP_GRACE_S = 10.0
"""How long stopped processes get to exit after SIGTERM before SIGKILL [s]."""
POLL_S = 0.02
RSS_SAMPLE_S = 0.5
"""How often :meth:`Team.wait` reads every process's memory high-water mark [s]."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_prepared: set[tuple[str, int]] = set()


def prepare_kernels(
    profiles: Iterable[str], mc_draws: int = 10, say: Callable[[str], None] | None = None
) -> float:
    """Make sure the processes about to start only load their kernels; returns the time it
    took [s].

    The native module (``rfloc kernels build``) is built for this checkout if it is missing,
    with each stage passed to ``say`` as it starts: every process started afterwards loads it
    (no numba, 70 MB instead of 180 per agent). If it cannot be built (no C compiler) or is
    not wanted (``RFLOC_NATIVE=0``), the kernels of ``profiles`` are compiled just in time
    in this process instead, into numba's on-disk cache, so that processes started
    afterwards load them from there (about a second) rather than compile the same kernels
    side by side (about 30 s each on 2 cores). Each is done once per process.
    """
    from radio_emulator.tools import kernels_cli
    from rfloc_agent.estimator import jit

    start = time.perf_counter()
    if jit.NATIVE_WANTED and not jit.native_module_path().is_file():
        if say is not None:
            say("building the native kernels for this checkout, once (about a minute on 2 cores)")
        try:
            kernels_cli.build(progress=None if say is None else (lambda s: say(f"  {s}")))
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as error:
            first = str(error).splitlines()[0]
            (say or print)(
                f"the native kernels could not be built ({first}); compiling them "
                "just in time instead"
            )
    if jit.NATIVE_WANTED and jit.native_module_path().is_file():
        return time.perf_counter() - start
    from radio_emulator.world.channel import warm_up_draws
    from rfloc_agent.estimator.core import warm_up
    from rfloc_agent.estimator.profiles import AgentConfig

    for profile in profiles:
        if (profile, mc_draws) not in _prepared:
            notice = jit.compile_notice() if say is not None else None
            if notice:
                say(notice)
            warm_up(AgentConfig(profile=profile, mc_draws=mc_draws))
            warm_up_draws()
            _prepared.add((profile, mc_draws))
    return time.perf_counter() - start


# ----------------------------------------------------------------------------------- options
@functools.cache
def _parser(module: str) -> argparse.ArgumentParser:
    """The command-line parser of the tool in ``module`` (its ``build_parser``)."""
    return importlib.import_module(module).build_parser()  # type: ignore[no-any-return]


def _command(
    module: str, extra: Sequence[str] = (), positional: Sequence[str] = (), **values: object
) -> list[str]:
    """``module``'s command line after ``python -m``: ``positional``, then the options of
    ``values`` (by destination) as its own parser writes them
    (:func:`rfloc_agent.options.to_argv`: the harness spells no flag), then ``extra``."""
    return [module, *positional, *to_argv(_parser(module), **values), *extra]


def _values(options: object, **renamed: str) -> dict[str, object]:
    """The fields of an options object (but ``extra``) by the tool's option destinations: a
    field's own name, or ``renamed[name]``."""
    return {
        renamed.get(f.name, f.name): getattr(options, f.name)
        for f in dataclasses.fields(options)  # type: ignore[arg-type]
        if f.name != "extra"
    }


EMULATOR_MODULE = "radio_emulator.emulator.cli"
AGENT_MODULE = "rfloc_agent.cli"


@dataclass(frozen=True)
class EmulatorOptions:
    """Options of one ``radio-emulator`` run (None: the command's own default).

    See ``radio-emulator --help`` for their meaning; ``extra`` is appended as it is. With
    ``progress``, the emulator's error stream (its progress bar) goes to this process's own
    instead of the log.
    """

    scenario: str | None = None
    trajectory: Path | None = None
    ranges: Path | None = None
    range_tolerance: float | None = None
    duration_s: float | None = None
    robots: int | None = None
    delivery: float | None = None
    warmup_s: float | None = None
    run_index: int | None = None
    seed: int = 0
    mode: str = "lockstep"
    deadline_s: float | None = None
    join_timeout_s: float | None = None
    log_level: str = "warning"
    progress: bool = False
    progress_label: str | None = None
    tls_dir: Path | None = None
    """The team's certificates (``rfloc-certs``): mutual TLS and access control."""
    extra: tuple[str, ...] = ()

    def argv(self, listen: str, prefix: str | None, stats: Path, samples: Path) -> list[str]:
        """The command line after ``python -m``."""
        values = _values(self, duration_s="duration", warmup_s="warmup", mode="clock_mode")
        values["no_progress"] = not values.pop("progress")
        return _command(
            EMULATOR_MODULE,
            self.extra,
            listen=[listen],
            prefix=prefix,
            stats_json=stats,
            samples_out=samples,
            **values,
        )


@dataclass(frozen=True)
class AgentOptions:
    """Options of one ``rfloc-agent`` (None: the command's own default).

    See ``rfloc-agent --help`` for their meaning; ``extra`` is appended as it is.
    """

    robot_id: int
    seed: int = 0
    profile: str | None = None
    mc_draws: int | None = None
    ranging_schedule: str | None = None
    tof_bias: float | None = None
    range_offsets: Path | None = None
    range_timeout_s: float | None = None
    exit_at_end: bool = True
    """Exit after the run's end (False: wait for the next run, as on a robot computer)."""
    claim_wait_s: float | None = None
    log_level: str = "warning"
    tls_dir: Path | None = None
    """The team's certificates: the agent authenticates as ``robot-<id>``."""
    extra: tuple[str, ...] = ()

    def argv(self, connect: str, prefix: str | None, stats: Path) -> list[str]:
        """The command line after ``python -m``."""
        return _command(
            AGENT_MODULE,
            self.extra,
            connect=[connect],
            prefix=prefix,
            stats_json=stats,
            **_values(self),
        )


# --------------------------------------------------------------------------------- processes
@dataclass(frozen=True)
class Usage:
    """What a finished process used."""

    cpu_s: float
    """User and system CPU time [s] (``wait4``)."""
    max_rss_mb: float
    """Peak resident set size [MiB]: the process's own high-water mark (``VmHWM``), read each
    time the harness polled it while it ran. Not ``wait4``'s ``ru_maxrss``: on Linux that
    includes the memory of the process that spawned it, as it was at the ``exec``; that is
    used only for a process that exited before it was ever polled."""


def peak_rss_mb(pid: int) -> float | None:
    """The high-water mark of process ``pid``'s resident memory (``VmHWM``) [MiB], or None if
    it cannot be read (gone, or not Linux)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return None


class ManagedProcess:
    """A child process that the harness reaps itself, to read its resource usage.

    Attributes
    ----------
    name : str
    popen : subprocess.Popen
    log : Path
    usage : Usage or None
        Set once the process has exited.
    """

    def __init__(self, name: str, popen: subprocess.Popen, log: Path) -> None:
        self.name = name
        self.popen = popen
        self.log = log
        self.usage: Usage | None = None
        self._peak_rss_mb: float | None = None

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def poll(self) -> int | None:
        """The exit status if the process has exited (negative: killed by that signal)."""
        if self.popen.returncode is None:
            self._peak_rss_mb = peak_rss_mb(self.pid) or self._peak_rss_mb
            try:
                pid, status, ru = os.wait4(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere
                pid, status, ru = 0, 0, None
                self.popen.poll()
            if pid:
                self.popen.returncode = os.waitstatus_to_exitcode(status)
                peak = self._peak_rss_mb if self._peak_rss_mb is not None else ru.ru_maxrss / 1024
                self.usage = Usage(ru.ru_utime + ru.ru_stime, peak)
        return self.popen.returncode

    def wait(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` [s] for the exit status; raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        while (code := self.poll()) is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.name} did not exit within {timeout_s:g} s")
            time.sleep(POLL_S)
        return code

    def wait_for_log(self, pattern: str, timeout_s: float = READY_TIMEOUT_S) -> re.Match:
        """Wait up to ``timeout_s`` [s] until the process's log matches ``pattern`` (a regular
        expression); raises RuntimeError if it exits or the time runs out first."""
        deadline = time.monotonic() + timeout_s
        while (m := re.search(pattern, self.log.read_text())) is None:
            if self.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{self.name} did not start; see {self.log}")
            time.sleep(POLL_S)
        return m

    def signal(self, sig: int) -> None:
        """Send ``sig`` if the process still runs."""
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)


def stop_processes(procs: Iterable[ManagedProcess], grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM every process still running, wait up to ``grace_s`` [s], then SIGKILL the rest
    and reap them."""
    procs = list(procs)
    for p in procs:
        p.signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(max(deadline - time.monotonic(), 0.1))
        except TimeoutError:
            p.signal(signal.SIGKILL)
            with contextlib.suppress(TimeoutError):
                p.wait(10.0)


# ------------------------------------------------------------------------------------ a team
@dataclass
class TeamResult:
    """How a team's run ended.

    Attributes
    ----------
    exit_codes : dict
        Exit status per process name (None: still running when the wait ended).
    usage : dict
        CPU time and peak RSS per process that exited.
    emulator_stats : dict or None
        The emulator's ``--stats-json`` (timing, relays, drops, latency), if written.
    agent_stats : dict
        Each agent's ``--stats-json`` by robot id (its last process's), if written.
    samples : Path or None
        The emulator's scores (``--samples-out``), if written; read with
        :func:`radio_emulator.evaluation.results_io.load_run`.
    failed : list of str
        Processes that exited with an error (not 0, not stopped by the harness).
    """

    exit_codes: dict[str, int | None] = field(default_factory=dict)
    usage: dict[str, Usage] = field(default_factory=dict)
    emulator_stats: dict | None = None
    agent_stats: dict[int, dict] = field(default_factory=dict)
    samples: Path | None = None
    failed: list[str] = field(default_factory=list)


class Team:
    """One emulator and its agents as processes (see the module docstring).

    Parameters
    ----------
    workdir : path
        Folder for the logs, statistics and scores; made if missing.
    emulator : EmulatorOptions
    agents : sequence of AgentOptions
    endpoint : str, optional
        The emulator's listen endpoint, which the agents connect to (default: a free loopback
        port, ``tcp/127.0.0.1:<port>``, or ``tls/`` when the emulator has a ``tls_dir``).
    prefix : str, optional
        Key prefix of the team (default: the commands' own, ``rfloc/default``).
    namespaces : mapping, optional
        Network namespace per process name (``"emulator"``, ``"agent <id>"``): the process
        runs under ``ip netns exec <namespace>``.
    env : mapping, optional
        Environment of the processes (default: this one's).
    cwd : path, optional
        Working directory of the processes.
    start_agents : bool
        Whether entering the ``with`` block starts the agents too (False: call
        :meth:`start_agents` when ready, e.g. after connecting a listener).
    recording : path, optional
        Record the run to this MCAP file (``rfloc-record``, started after the emulator and
        heard subscribed before the agents start; process name ``"recorder"``).

    Attributes
    ----------
    processes : dict of str to ManagedProcess
        Every process started, by name (a restarted agent replaces its predecessor, which is
        kept in :attr:`retired`).
    """

    def __init__(
        self,
        workdir: str | Path,
        emulator: EmulatorOptions,
        agents: Sequence[AgentOptions],
        *,
        endpoint: str | None = None,
        prefix: str | None = None,
        namespaces: Mapping[str, str] | None = None,
        env: Mapping[str, str] | None = None,
        cwd: str | Path | None = None,
        start_agents: bool = True,
        recording: str | Path | None = None,
    ) -> None:
        self.workdir = Path(workdir)
        self.recording = None if recording is None else Path(recording)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.emulator_options = emulator
        self.agent_options = list(agents)
        scheme = "tcp" if emulator.tls_dir is None else "tls"
        self.endpoint = endpoint or f"{scheme}/127.0.0.1:{free_port()}"
        self.prefix = prefix
        self.namespaces = dict(namespaces or {})
        self.env = dict(env) if env is not None else None
        self.cwd = cwd
        self._start_agents = start_agents
        self.processes: dict[str, ManagedProcess] = {}
        self.retired: list[ManagedProcess] = []
        self._signalled: dict[int, int] = {}
        """PID -> the signal the harness stopped it with (not a failure)."""
        self.stats_path = self.workdir / "emulator.json"
        self.samples_path = self.workdir / "run.npz"

    # ------------------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Team:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start the emulator, then (unless deferred) every agent, after loading the kernels
        they use in this process."""
        prepare_kernels({a.profile or _default_profile() for a in self.agent_options})
        self._start_emulator()
        if self.recording is not None:
            self.start_recorder(self.recording)
        if self._start_agents:
            self.start_agents()

    def _start_emulator(self) -> ManagedProcess:
        for path in (self.stats_path, self.samples_path):
            path.unlink(missing_ok=True)
        argv = self.emulator_options.argv(
            self.endpoint, self.prefix, self.stats_path, self.samples_path
        )
        return self._spawn(EMULATOR, argv)

    def start_recorder(
        self, path: Path, name: str = RECORDER, scenes: bool = True
    ) -> ManagedProcess:
        """Start ``rfloc-record`` of the team's next run into ``path`` (with the live view's
        scene channels if ``scenes``) and wait (up to :data:`READY_TIMEOUT_S`) until it hears
        the team."""
        from radio_emulator.tools.record_cli import READY

        argv = _command(
            "radio_emulator.tools.record_cli",
            positional=[str(Path(path).resolve())],
            connect=[self.endpoint],
            no_progress=True,
            scenes=scenes,
            prefix=self.prefix,
            tls_dir=self.emulator_options.tls_dir,
        )
        proc = self._spawn(name, argv)
        proc.wait_for_log(re.escape(READY))
        return proc

    def start_viewer(self, ws_port: int = 0, name: str = VIEWER) -> tuple[ManagedProcess, int]:
        """Start ``rfloc-view`` of the team's run (it exits after the run's last estimates) on
        WebSocket port ``ws_port`` (0: any) and wait (up to :data:`READY_TIMEOUT_S`) until it
        serves; returns it and its port."""
        argv = viewer_argv(
            self.endpoint, ws_port, self.prefix, self.emulator_options.tls_dir, exit_at_end=True
        )
        proc = self._spawn(name, argv)
        return proc, viewer_port(proc)

    def start_ros2(
        self, ros2_connect: str | None = None, domain: int = 0, name: str = "ros2"
    ) -> ManagedProcess:
        """Start ``rfloc ros2`` of the team's run (it exits after the run's last estimates),
        publishing on ``ros2_connect`` (default: the team's router) in ROS domain ``domain``,
        and wait (up to :data:`READY_TIMEOUT_S`) until it announces its node."""
        from radio_emulator.tools.ros2_cli import READY

        argv = _command(
            "radio_emulator.tools.ros2_cli",
            connect=[self.endpoint],
            prefix=self.prefix,
            domain_id=domain,
            ros2_connect=ros2_connect,
            exit_at_end=True,
            tls_dir=self.emulator_options.tls_dir,
        )
        proc = self._spawn(name, argv)
        proc.wait_for_log(re.escape(READY))
        return proc

    def start_agents(self) -> None:
        """Start every agent of the team's options."""
        for options in self.agent_options:
            self.start_agent(options)

    def start_agent(self, options: AgentOptions, name: str | None = None) -> ManagedProcess:
        """Start (or restart) the agent of ``options.robot_id``; with ``name``, start it as
        another process beside the team's (a second agent claiming a robot, in a test), whose
        statistics go to ``<name>.json``."""
        if name is None:
            name = agent_name(options.robot_id)
            stats = self.agent_stats_path(options.robot_id)
        else:
            stats = self.workdir / (name.replace(" ", "") + ".json")
        old = self.processes.get(name)
        if old is not None:
            self.retired.append(old)
        return self._spawn(name, options.argv(self.endpoint, self.prefix, stats))

    def restart_emulator(self, options: EmulatorOptions | None = None) -> ManagedProcess:
        """Start a new emulator run on the team's endpoint (with ``options``, or the same
        options as before) once the previous emulator has exited; its agents, if they wait
        for the next run (``AgentOptions.exit_at_end=False``), follow it."""
        old = self.processes[EMULATOR]
        if old.poll() is None:
            raise RuntimeError("the emulator still runs: stop or kill it first")
        self.retired.append(old)
        if options is not None:
            self.emulator_options = options
        return self._start_emulator()

    def kill_emulator(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the emulator and reap it (its end is then not a failure)."""
        self._kill(self.processes[EMULATOR], sig)

    def kill(self, robot_id: int, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the agent of ``robot_id`` and reap it (its end is then not a
        failure)."""
        self._kill(self.processes[agent_name(robot_id)], sig)

    def _kill(self, p: ManagedProcess, sig: int) -> None:
        if p.poll() is None:
            self._signalled[p.pid] = sig
        p.signal(sig)
        p.wait(10.0)

    def stop(self, grace_s: float = STOP_GRACE_S) -> None:
        """Stop every process still running (SIGTERM, then SIGKILL after ``grace_s``)."""
        procs = [*self.processes.values(), *self.retired]
        self._signalled.update({p.pid: signal.SIGTERM for p in procs if p.poll() is None})
        stop_processes(procs, grace_s)

    # ---------------------------------------------------------------------------------- wait
    def wait(
        self, timeout_s: float, agent_timeout_s: float = 30.0, fail_fast: bool = False
    ) -> TeamResult:
        """Wait for the emulator to finish its run, then for the agents to exit.

        Parameters
        ----------
        timeout_s : float
            Longest wait for the emulator [s]; then TimeoutError.
        agent_timeout_s : float
            Longest wait for the agents after the emulator exited [s]; those still running
            are reported with exit code None (leaving the ``with`` block stops them).
        fail_fast : bool
            Return as soon as an agent exits with an error, without waiting for the emulator.
        """
        emulator = self.processes[EMULATOR]
        deadline = time.monotonic() + timeout_s
        sample_at = 0.0
        while emulator.poll() is None:
            if fail_fast and self._failed():
                return self.result()
            now = time.monotonic()
            if now > deadline:
                raise TimeoutError(f"the emulator did not finish within {timeout_s:g} s")
            if now >= sample_at:  # every process's memory high-water mark (Usage.max_rss_mb)
                for p in self.processes.values():
                    p.poll()
                sample_at = now + RSS_SAMPLE_S
            time.sleep(POLL_S)
        deadline = time.monotonic() + agent_timeout_s
        for p in self.processes.values():
            with contextlib.suppress(TimeoutError):
                p.wait(max(deadline - time.monotonic(), 0.0))
        return self.result()

    def result(self) -> TeamResult:
        """The exit codes, usage and reports as they stand now."""
        out = TeamResult()
        for name, p in self.processes.items():
            out.exit_codes[name] = p.poll()
            if p.usage is not None:
                out.usage[name] = p.usage
        out.failed = self._failed()
        out.emulator_stats = _read_json(self.stats_path)
        for options in self.agent_options:
            stats = _read_json(self.agent_stats_path(options.robot_id))
            if stats is not None:
                out.agent_stats[options.robot_id] = stats
        out.samples = self.samples_path if self.samples_path.exists() else None
        return out

    def agent_stats_path(self, robot_id: int) -> Path:
        return self.workdir / f"agent{robot_id}.json"

    @property
    def emulator(self) -> ManagedProcess:
        return self.processes[EMULATOR]

    def agent(self, robot_id: int) -> ManagedProcess:
        return self.processes[agent_name(robot_id)]

    # ------------------------------------------------------------------------------ internals
    def _failed(self) -> list[str]:
        return [
            name
            for name, p in self.processes.items()
            if p.poll() not in (None, 0) and p.returncode != -self._signalled.get(p.pid, 0)
        ]

    def _spawn(self, name: str, argv: list[str]) -> ManagedProcess:
        command = [sys.executable, "-m", *argv]
        namespace = self.namespaces.get(name)
        if namespace is not None:
            command = ["ip", "netns", "exec", namespace, *command]
        count = sum(1 for p in [*self.processes.values(), *self.retired] if p.name == name)
        log = self.workdir / (name.replace(" ", "") + (f"-{count}" if count else "") + ".log")
        # the emulator's progress bar goes to this process's terminal, if it has one; every
        # process stays in this one's session, as rfloc-launch and the benchmarks always ran
        # them: a Ctrl-C reaches them all, and Linux's autogroup scheduler keeps them in one
        # group (in a session each, lockstep ran slower in A/B runs here)
        progress = name == EMULATOR and self.emulator_options.progress
        with log.open("w") as handle:
            popen = subprocess.Popen(
                command,
                stdout=handle,
                stderr=None if progress else subprocess.STDOUT,
                cwd=self.cwd,
                env=self.env,
            )
        proc = self.processes[name] = ManagedProcess(name, popen, log)
        return proc


def viewer_argv(
    endpoint: str,
    ws_port: int = 0,
    prefix: str | None = None,
    tls_dir: Path | None = None,
    exit_at_end: bool = False,
) -> list[str]:
    """The command line (after ``python -m``) of ``rfloc-view`` of the team at ``endpoint``,
    serving on WebSocket port ``ws_port`` (0: any)."""
    return _command(
        "radio_emulator.tools.view_cli",
        port=ws_port,
        connect=[endpoint],
        exit_at_end=exit_at_end,
        prefix=prefix,
        tls_dir=tls_dir,
    )


def viewer_port(proc: ManagedProcess, timeout_s: float = READY_TIMEOUT_S) -> int:
    """Wait until the viewer ``proc`` serves; its WebSocket port."""
    from radio_emulator.tools.view_cli import READY

    return int(proc.wait_for_log(re.escape(READY) + r" ws://[^:\s]+:(\d+)", timeout_s)[1])


def agent_name(robot_id: int) -> str:
    """The process name of robot ``robot_id``'s agent in a team."""
    return f"agent {robot_id}"


def _default_profile() -> str:
    from rfloc_agent.estimator.profiles import DEFAULT_PROFILE

    return DEFAULT_PROFILE


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None
