"""The ``radio-emulator`` process's Zenoh shell: pacing, deadlines and transport around the
sans-I/O :class:`~radio_emulator.world.medium.Medium` and
:class:`~radio_emulator.evaluation.runs.RunRecorder`.

It opens a Zenoh ``router`` session that the agents connect to, so every frame passes through
it (docs/design.md §1). Each slot it publishes the medium's ``clock(k)``, then the slot's truth
(only while someone subscribes to it); it answers ranging queries as the medium decides (a
query sent one slot early is held and answered as its slot starts, docs/design.md §2); it
relays the owner's row to the receivers the medium names, each with its RSSI; it tracks agents
by liveliness; and it records every estimate.

Lockstep (default): slot ``k + 1`` starts only when the owner's row of slot ``k`` has been relayed
and every live agent has published ``estimate(k - 1)``, each wait bounded by a wall-clock
deadline after which the late agent is logged. The run is then deterministic and reproduces the
in-process simulator exactly (docs/design.md §7). Realtime: slots are paced at ``slot_s`` of
wall-clock time and late rows are relayed late.

Zenoh callbacks only queue events; one loop handles them in order.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import secrets
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from radio_emulator.emulator import pacing
from radio_emulator.emulator.membership import Membership
from radio_emulator.emulator.timing import EstimateTiming
from radio_emulator.evaluation.histogram import LogHistogram
from radio_emulator.evaluation.runs import RunRecorder, RunResult
from radio_emulator.evaluation.scoring import warm_up_scoring
from radio_emulator.world.channel import ChannelConfig, warm_up_draws
from radio_emulator.world.medium import Exchange, Medium, Ranging
from radio_emulator.world.spec import RunSpec
from rfloc_agent.net import transport
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Clock, MessageError, Row, RunInfo, format_run

log = logging.getLogger("rfloc.emulator")

ROW, ESTIMATE, QUERY, ALIVE, EMULATOR, STOP = (
    "row",
    "estimate",
    "query",
    "alive",
    "emulator",
    "stop",
)


@dataclass
class EmulatorStats:
    run: str = ""
    """The run's id (16 hex digits)."""
    slots: int = 0
    relayed: int = 0
    ranging_replies: int = 0
    ranging_lost: int = 0
    late_rows: int = 0
    late_estimates: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    missing_rows: int = 0
    pacing_error_s: LogHistogram = field(default_factory=LogHistogram)
    """|clock sent - slot due| in realtime [s]."""
    latency_s: dict[int, LogHistogram] = field(default_factory=lambda: defaultdict(LogHistogram))
    """Per robot: clock(k + 1) sent -> estimate(k) heard [s]."""
    drops: dict[str, int] = field(default_factory=dict)
    late_after_next_clock: int = 0
    """Estimates of slot k that arrived after clock(k + 2) had been sent."""
    forgotten_estimates: int = 0
    """Estimates that came more than :data:`CLOCKS_KEPT` slots late (not scored)."""
    first_clock: float = 0.0
    first_clock_unix: float = 0.0
    """When clock(0) was sent, as a Unix time [s] (to place outside events in slots)."""
    run_wall_s: float = 0.0
    """Wall time from clock(0) to the final clock [s]."""
    first_clock_cpu_s: float = 0.0
    run_cpu_s: float = 0.0
    """The process's CPU time (every thread) from clock(0) to the final clock [s]: the run's
    cost without start-up."""


class EmulatorRuntime:
    """One emulated run on an open Zenoh (router) session.

    Parameters
    ----------
    session : zenoh.Session
    spec : RunSpec
        Trajectory, seed, duration and slot length.
    keys : protocol.Keys
    channel_config : ChannelConfig
    mode : {"lockstep", "realtime"}
    deadline_s : float
        Lockstep wall-clock deadline for each wait (row, estimates) [s].
    join_timeout_s : float
        How long to wait for every robot's agent before slot 0 [s].
    progress : callable, optional
        Called with the number of slots done since the last call.
    run_id : int, optional
        The run's id (default: 64 random bits).
    run_info : RunInfo, optional
        What the run is (its ``run`` is set to the run's id): put on ``keys.run_info`` before
        the first clock and answered to queries on it, for recorders and viewers.

    Attributes
    ----------
    medium : Medium
    recorder : RunRecorder
    stats : EmulatorStats
    """

    def __init__(
        self,
        session,
        spec: RunSpec,
        keys: protocol.Keys,
        channel_config: ChannelConfig | None = None,
        mode: str = "lockstep",
        deadline_s: float = 1.0,
        join_timeout_s: float = 30.0,
        progress: Callable[[int], None] | None = None,
        run_id: int | None = None,
        run_info: RunInfo | None = None,
    ) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        self.session = session
        self.spec = spec
        self.keys = keys
        self.mode = mode
        self.deadline_s = deadline_s
        self.join_timeout_s = join_timeout_s
        self.progress = progress
        self.run_id = secrets.randbits(64) if run_id is None else run_id
        self._run_info = (
            None if run_info is None else protocol.encode(replace(run_info, run=self.run_id))
        )
        self.medium = Medium(spec, channel_config, run=self.run_id, lockstep=mode == "lockstep")
        self.recorder = RunRecorder(spec, self.medium.truth_m, spool=True)  # flat memory
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.drops = transport.DropCounter(log)
        self.stats = EmulatorStats(run=format_run(self.run_id))
        self.membership = Membership(self.medium, self.run_id)
        self._score_through = self._scored_through = -1
        """Realtime: the slots whose estimates may be scored, and those that are."""
        self._rows: dict[int, Row] = {}
        self.timing = EstimateTiming(self.stats.latency_s)
        self._live_at_clock: set[int] = set()
        self._stop = threading.Event()
        self._deferred: deque = deque()

    # ------------------------------------------------------------------------- zenoh callbacks
    def _enqueue(self, kind: str):
        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), sample.payload.to_bytes(), None))

        return callback

    def _on_estimate_sample(self, sample) -> None:
        # stamped on arrival: the latency does not include the time the estimate waits behind
        # the slot's critical events (see _process)
        self.events.put(
            (ESTIMATE, str(sample.key_expr), sample.payload.to_bytes(), time.perf_counter())
        )

    def _on_query(self, query) -> None:
        self.events.put((QUERY, str(query.key_expr), None, query))

    def _on_run_query(self, query) -> None:
        query.reply(self.keys.run_info, self._run_info)

    def _on_token(self, kind: str):
        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), None, sample.kind))

        return callback

    def stop(self) -> None:
        self._stop.set()
        self.events.put((STOP, "", None, None))

    # ------------------------------------------------------------------------------ the run
    def run(self) -> RunResult:
        s = self.session
        cc = self._cc = transport.congestion_control(self.mode == "lockstep")
        with contextlib.ExitStack() as declared:  # every declaration undone, last first
            keep = transport.undeclared_at_exit(declared)
            direct = transport.direct
            self._clock_pub = keep(s.declare_publisher(self.keys.clock, congestion_control=cc))
            self._truth_pub = keep(s.declare_publisher(self.keys.truth, congestion_control=cc))
            self._rx_pub = {
                rid: keep(s.declare_publisher(self.keys.rx(rid), congestion_control=cc))
                for rid in self.medium.team
            }
            keep(s.declare_subscriber(self.keys.tx("*"), direct(self._enqueue(ROW))))
            keep(s.declare_subscriber(self.keys.estimate("*"), direct(self._on_estimate_sample)))
            keep(s.declare_queryable(self.keys.range("*", "*"), direct(self._on_query)))
            keep(
                s.liveliness().declare_subscriber(
                    self.keys.agent_token("*"),
                    direct(self._on_token(ALIVE)),
                    history=True,
                )
            )
            keep(
                s.liveliness().declare_subscriber(
                    self.keys.emulator_token(),
                    direct(self._on_token(EMULATOR)),
                    history=True,
                )
            )
            if self._run_info is not None:
                keep(s.declare_queryable(self.keys.run_info, direct(self._on_run_query)))
            keep(s.liveliness().declare_token(self.keys.emulator_token(self.run_id)))
            # first of all at exit: end any query still held, while the queryable lives
            declared.callback(lambda: self._send_ranging(self.medium.release_all()))
            log.info("run %s", format_run(self.run_id))
            warm_up_draws()
            warm_up_scoring()
            transport.freeze_startup_heap()
            start = time.perf_counter()
            self._wait_for_agents()
            if self._run_info is not None:
                s.put(self.keys.run_info, self._run_info, congestion_control=cc)
            if self.mode == "lockstep":
                plan = pacing.lockstep(self.medium.slots, self.deadline_s)
            else:
                plan = pacing.realtime(
                    self.medium.slots, self.spec.slot_s, self.deadline_s, time.monotonic()
                )
            self._carry_out(plan)
            self._drain_estimates()
        wall = time.perf_counter() - start
        self.stats.drops = dict(self.drops.by_key)
        self.stats.late_after_next_clock = self.timing.late_after_next_clock
        self.stats.forgotten_estimates = self.timing.forgotten
        return self.recorder.result(min(self.medium.slot + 1, self.medium.slots), wall)

    def _wait_for_agents(self) -> None:
        team = set(self.medium.team)
        deadline = time.monotonic() + self.join_timeout_s
        while not self._stop.is_set() and team - self.medium.live:
            if time.monotonic() > deadline:
                missing = sorted(team - self.medium.live)
                hint = (
                    "an agent on a fresh install first compiles its kernels (about 30 s; "
                    "`rfloc kernels build` once makes them ahead of time), so start the agents "
                    "again or give a longer --join-timeout-s"
                )
                if not self.medium.live:
                    log.error(
                        "no agent joined in %.0f s (robots %s); %s",
                        self.join_timeout_s,
                        missing,
                        hint,
                    )
                    self._stop.set()
                    return
                log.warning(
                    "no agent for robot(s) %s after %.0f s; starting without them (%s)",
                    missing,
                    self.join_timeout_s,
                    hint,
                )
                return
            self._process(timeout=0.1)
        log.info(
            "agents %s live; %d slots of %.0f ms, %s",
            sorted(self.medium.live),
            self.medium.slots,
            1e3 * self.spec.slot_s,
            self.mode,
        )

    def _carry_out(self, plan: pacing.Plan) -> None:
        """Carry out the run's pacing plan (:mod:`radio_emulator.emulator.pacing`) step by
        step, until its end or :meth:`stop`."""
        medium = self.medium
        owner = None
        step = next(plan)
        while not self._stop.is_set():
            if isinstance(step, pacing.StartSlot):
                owner = self._start_slot(step.slot).owner
                self._tick()
            elif isinstance(step, pacing.AwaitRow):
                k = step.slot
                self._wait(
                    lambda k=k, owner=owner: k in self._rows or owner not in medium.live,
                    step.deadline,
                    what=lambda k=k, owner=owner: f"the row of robot {owner} in slot {k}",
                )
                if k in self._rows:
                    self._relay(self._rows.pop(k))
                elif owner in medium.live:
                    self.stats.missing_rows += 1
            elif isinstance(step, pacing.AwaitEstimates):
                self._wait_estimates(step.slot, step.deadline, final=step.final)
            elif isinstance(step, pacing.Until):
                while (now := time.monotonic()) < step.due:
                    self._process(timeout=step.due - now)
                if step.slot is not None:
                    self.stats.pacing_error_s.add(time.monotonic() - step.due)
            else:
                self._finish()
            try:
                step = plan.send(time.monotonic())
            except StopIteration:
                return

    def _start_slot(self, k: int) -> Clock:
        if k == 0:
            self.stats.first_clock = time.perf_counter()
            self.stats.first_clock_unix = time.time()
            self.stats.first_clock_cpu_s = time.process_time()
        clock, released = self.medium.start_slot(k)
        self._live_at_clock = set(self.medium.live)
        forgotten = self.timing.clock_sent(k, time.perf_counter())
        if forgotten is not None:  # bounded: an estimate this late is late whatever its time
            self.recorder.forget(forgotten)  # realtime does not wait for them
        self._clock_pub.put(protocol.encode(clock))
        self.stats.slots += 1
        self._send_ranging(released)  # after the clock: the replies are of this slot
        # after the clock, which is on the slot's critical path; and only if anyone listens
        if self._truth_pub.matching_status.matching:
            self._truth_pub.put(protocol.encode(self.medium.truth(k)))
        if self.mode != "lockstep":  # lockstep scores as it forgets (_wait_estimates)
            self._score_through = k - 2  # scored when the loop is idle (_process)
        return clock

    def _finish(self) -> None:
        self.stats.run_wall_s = time.perf_counter() - self.stats.first_clock
        self.stats.run_cpu_s = time.process_time() - self.stats.first_clock_cpu_s
        clock, released = self.medium.finish()
        self.timing.clock_sent(clock.slot, time.perf_counter())
        self._live_at_clock = set(self.medium.live)
        self._clock_pub.put(protocol.encode(clock))
        self._send_ranging(released)

    def _tick(self) -> None:
        if self.progress is not None:
            self.progress(1)

    def _wait(self, done: Callable[[], bool], deadline: float, what: Callable[[], str]) -> None:
        """Handle events until ``done()`` or the ``deadline`` (monotonic [s]), which is logged."""
        while not done() and not self._stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                log.warning("late: %s (deadline %.1f s)", what(), self.deadline_s)
                return
            self._process(timeout=left)

    def _wait_estimates(self, slot: int, deadline: float, final: bool = False) -> None:
        """Wait (until ``deadline``, monotonic [s]) for ``estimate(slot)`` of every agent live
        at the last clock. At the final clock an agent's last estimate can arrive after its
        liveliness token is gone (agents exit right after it, and declarations may overtake
        data), so there every agent live at the clock is waited for."""

        def missing() -> set[int]:
            alive = self._live_at_clock if final else self._live_at_clock & self.medium.live
            return alive - self.recorder.estimated(slot)

        self._wait(
            lambda: not missing(),
            deadline,
            what=lambda: f"estimate {slot} of robot(s) {sorted(missing())}",
        )
        for rid in missing():
            self.stats.late_estimates[rid] += 1
        self.recorder.forget(slot - 2)

    # ------------------------------------------------------------------------------ events
    def _process(self, timeout: float) -> None:
        """Handle one event, waiting up to ``timeout`` [s] for it.

        Estimates give way: the slot's critical path (ranging query, row, liveliness) is
        served first, and an estimate is decoded and scored only when nothing else waits.
        Estimates are independent of each other and of the other events, so the order in
        which they are handled changes no result.
        """
        try:
            event = self.events.get_nowait()
        except queue.Empty:
            if self._deferred:
                self._handle(*self._deferred.popleft())
                return
            if self._score_through > self._scored_through:  # realtime, idle: score
                self.recorder.score(through=self._score_through)
                self._scored_through = self._score_through
                return
            try:
                event = self.events.get(timeout=max(timeout, 0.0))
            except queue.Empty:
                return
        if event[0] == ESTIMATE:
            self._deferred.append(event)
        else:
            self._handle(*event)

    def _drain_estimates(self) -> None:
        while self._deferred:
            self._handle(*self._deferred.popleft())

    def _handle(self, kind: str, key: str, payload: bytes | None, extra) -> None:
        try:
            if kind == ROW:
                self._on_row(key, payload)
            elif kind == ESTIMATE:
                self._on_estimate(key, payload, extra)
            elif kind == QUERY:
                self._on_range(key, extra)
            elif kind == ALIVE:
                self._on_liveliness(key, extra)
            elif kind == EMULATOR:
                self._on_emulator(key, extra)
        except MessageError as exc:
            self.drops.drop(key, str(exc))

    def _on_liveliness(self, key: str, kind) -> None:
        import zenoh

        rid, session = self.keys.agent_of_token(key)
        if kind == zenoh.SampleKind.PUT:
            notes = self.membership.agent_appeared(rid, session)
        else:
            notes = self.membership.agent_left(rid, session)
        for level, message in notes:
            log.log(level, message)

    def _on_emulator(self, key: str, kind) -> None:
        import zenoh

        if kind == zenoh.SampleKind.PUT:
            for level, message in self.membership.emulator_appeared(self.keys.run_of_token(key)):
                log.log(level, message)

    def _on_row(self, key: str, payload: bytes) -> None:
        (src,) = self.keys.robot_in(key, self.keys.tx("*"))
        row = protocol.decode_row(payload, src)
        on_time = self.medium.check_row(src, row)
        if self.mode == "lockstep":
            if on_time:
                self._rows.setdefault(row.slot, row)
            else:
                self.stats.late_rows += 1
        else:
            if not on_time:
                self.stats.late_rows += 1
            self._relay(row)

    def _relay(self, row: Row) -> None:
        frame = protocol.RxFrameEncoder(row)
        for rid, rssi in self.medium.deliveries(row):
            self._rx_pub[rid].put(frame.encode(rssi))
            self.stats.relayed += 1
        self.recorder.add_row(row)  # after the frames, which are on the slot's critical path

    def _on_range(self, key: str, query) -> None:
        """A ranging query, answered, held or refused as the medium decides."""
        try:
            src, dst = self.keys.robot_in(key, self.keys.range("*", "*"))
            if query.payload is None:
                raise protocol.ProtocolError("ranging query without payload")
            request = protocol.decode_range_query(query.payload.to_bytes())
            outcome = self.medium.range_query(src, dst, request.slot, query, request.run)
        except MessageError:
            with query:  # ends the query without a reply
                raise
        self._send_ranging([outcome])

    def _send_ranging(self, outcomes: list[Ranging]) -> None:
        """Reply to the queries of ``outcomes`` that have an answer and end every one that is
        not held."""
        for outcome in outcomes:
            if outcome.exchange is Exchange.HELD:
                continue
            query = outcome.handle
            with query:
                if outcome.exchange is Exchange.ANSWERED:
                    reply = outcome.reply
                    key = self.keys.range(reply.src, reply.dst)
                    query.reply(key, protocol.encode(reply), congestion_control=self._cc)
                    self.stats.ranging_replies += 1
                elif outcome.exchange is Exchange.LOST:
                    self.stats.ranging_lost += 1

    def _on_estimate(self, key: str, payload: bytes, arrived: float) -> None:
        (src,) = self.keys.robot_in(key, self.keys.estimate("*"))
        est = protocol.decode_estimate(payload, src)
        self.medium.check_estimate(est)
        if self.timing.estimate_arrived(src, est.slot, arrived):  # else a minute late: counted
            self.recorder.add(est)
