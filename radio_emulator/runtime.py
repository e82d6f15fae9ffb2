"""The ``radio-emulator`` process: the radio medium, the TDMA clock and the scorer, over Zenoh.

It opens a Zenoh ``router`` session that the agents connect to, so every frame passes through it:

* publishes ``clock(k)`` at the start of each slot, then the ground truth of the slot (only
  while someone subscribes to it);
* answers each ranging query of the slot's owner with ToF and RSSI, or stays silent when the
  emulated exchange is lost; a query for the next slot (agents send theirs one slot early) is
  held and answered as that slot starts, so its round trip is off the slot's critical path;
* relays the owner's row to every other live agent with probability ``delivery`` and the RSSI
  that the receiver measures;
* tracks agents by liveliness and scores every estimate against the truth of its slot.

Lockstep (default): slot ``k + 1`` starts only when the owner's row of slot ``k`` has been relayed
and every live agent has published ``estimate(k - 1)``, each wait bounded by a wall-clock
deadline after which the late agent is logged. The run is then deterministic and reproduces the
in-process simulator exactly. Realtime: slots are paced at ``slot_s`` of wall-clock time and late
frames are relayed late.

All the randomness comes from the same keyed draws as the simulator (:class:`Channel`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from radio_emulator.channel import Channel, ChannelConfig, warm_up_draws
from radio_emulator.runs import RunRecorder, RunResult, RunSpec
from radio_emulator.trajectory import separation_m
from rfloc_agent import protocol
from rfloc_agent.messages import Clock, MessageError, RangeReply, Row, Truth
from rfloc_agent.tdma import Schedule
from rfloc_agent.transport import DropCounter, freeze_startup_heap

log = logging.getLogger("rfloc.emulator")

ROW, ESTIMATE, QUERY, ALIVE, STOP = "row", "estimate", "query", "alive", "stop"


@dataclass
class EmulatorStats:
    slots: int = 0
    relayed: int = 0
    ranging_replies: int = 0
    ranging_lost: int = 0
    late_rows: int = 0
    late_estimates: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    missing_rows: int = 0
    pacing_error_s: list[float] = field(default_factory=list)
    latency_s: dict[int, list[float]] = field(default_factory=lambda: defaultdict(list))
    drops: dict[str, int] = field(default_factory=dict)
    late_after_next_clock: int = 0
    """Estimates of slot k that arrived after clock(k + 2) had been sent."""
    first_clock: float = 0.0
    run_wall_s: float = 0.0
    """Wall time from clock(0) to the final clock [s]."""


def direct(callback):
    """Run ``callback`` on Zenoh's receiving thread (it only queues): no extra thread hop, and
    the link's order is kept across keys."""
    from zenoh.handlers import Callback

    return Callback(callback, indirect=False)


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
    ) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
        self.session = session
        self.spec = spec
        self.keys = keys
        self.mode = mode
        self.slot_s = slot_s = spec.slot_s
        self.deadline_s = deadline_s
        self.join_timeout_s = join_timeout_s
        self.progress = progress
        self.schedule = Schedule(spec.trajectory.ids, slot_s)
        self.team = self.schedule.team
        self.channel = Channel(channel_config, seed=spec.seed)
        self.slots = spec.slots
        self.truth = spec.trajectory.at_slots(self.slots, slot_s)
        self._index = {rid: k for k, rid in enumerate(spec.trajectory.ids)}
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.drops = DropCounter(log)
        self.stats = EmulatorStats()
        self.recorder = RunRecorder(spec, self.truth)
        self.live: set[int] = set()
        self.slot = -1
        self._rows: dict[int, Row] = {}
        self._clock_wall: dict[int, float] = {}
        self._stop = threading.Event()
        self._ended = False
        self._tokens: Counter[int] = Counter()
        self._deferred: deque = deque()
        self._held_queries: list = []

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

    def _on_alive(self, sample) -> None:
        self.events.put((ALIVE, str(sample.key_expr), None, sample.kind))

    def stop(self) -> None:
        self._stop.set()
        self.events.put((STOP, "", None, None))

    # ------------------------------------------------------------------------------ the run
    def run(self) -> RunResult:
        import zenoh

        s = self.session
        block = zenoh.CongestionControl.BLOCK
        self._clock_pub = s.declare_publisher(self.keys.clock, congestion_control=block)
        self._truth_pub = s.declare_publisher(self.keys.truth, congestion_control=block)
        self._rx_pub = {
            rid: s.declare_publisher(self.keys.rx(rid), congestion_control=block)
            for rid in self.team
        }
        declared = [
            s.declare_subscriber(self.keys.tx("*"), direct(self._enqueue(ROW))),
            s.declare_subscriber(self.keys.estimate("*"), direct(self._on_estimate_sample)),
            s.declare_queryable(self.keys.range("*", "*"), direct(self._on_query)),
            s.liveliness().declare_subscriber(
                self.keys.alive("agent", "*"), direct(self._on_alive), history=True
            ),
        ]
        token = s.liveliness().declare_token(self.keys.alive("emulator", "0"))
        warm_up_draws()
        freeze_startup_heap()
        start = time.perf_counter()
        try:
            self._wait_for_agents()
            if self.mode == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
            self._drain_estimates()
        finally:
            self._answer_held_queries(None)  # ends any still held, without a reply
            token.undeclare()
            for d in declared:
                d.undeclare()
            for p in (self._clock_pub, self._truth_pub, *self._rx_pub.values()):
                p.undeclare()
        wall = time.perf_counter() - start
        self.stats.drops = dict(self.drops.by_key)
        return self.recorder.result(min(self.slot + 1, self.slots), wall)

    def _wait_for_agents(self) -> None:
        deadline = time.monotonic() + self.join_timeout_s
        while not self._stop.is_set() and set(self.team) - self.live:
            if time.monotonic() > deadline:
                log.warning(
                    "no agent for robot(s) %s after %.0f s; starting without them",
                    sorted(set(self.team) - self.live),
                    self.join_timeout_s,
                )
                return
            self._process(timeout=0.1)
        log.info(
            "agents %s live; %d slots of %.0f ms, %s",
            sorted(self.live),
            self.slots,
            1e3 * self.slot_s,
            self.mode,
        )

    def _run_lockstep(self) -> None:
        for k in range(self.slots):
            if self._stop.is_set():
                return
            self._start_slot(k)
            owner = self.schedule.owner(k)
            self._wait(
                lambda k=k, owner=owner: k in self._rows or owner not in self.live,
                what=lambda k=k, owner=owner: f"the row of robot {owner} in slot {k}",
            )
            if k in self._rows:
                self._relay(self._rows.pop(k), k)
            elif owner in self.live:
                self.stats.missing_rows += 1
            if k > 0:
                self._wait_estimates(k - 1)
            self._tick()
        self._finish()

    def _run_realtime(self) -> None:
        t0 = time.monotonic() + 0.2
        for k in range(self.slots):
            if self._stop.is_set():
                return
            due = t0 + k * self.slot_s
            while (now := time.monotonic()) < due:
                self._process(timeout=due - now)
            self.stats.pacing_error_s.append(time.monotonic() - due)
            self._start_slot(k)
            self._tick()
        due = t0 + self.slots * self.slot_s
        while (now := time.monotonic()) < due:
            self._process(timeout=due - now)
        self._finish()

    def _start_slot(self, k: int) -> None:
        if k == 0:
            self.stats.first_clock = time.perf_counter()
        self.slot = k
        self._live_at_clock = set(self.live)
        self._clock_wall[k] = time.perf_counter()
        self._clock_pub.put(
            protocol.encode(Clock(k, k * self.slot_s, self.schedule.owner(k), self.team, False))
        )
        self.stats.slots += 1
        if self._held_queries:
            self._answer_held_queries(k)
        # after the clock, which is on the slot's critical path; and only if anyone listens
        if self._truth_pub.matching_status.matching:
            self._truth_pub.put(
                protocol.encode(Truth(k, k * self.slot_s, self.spec.trajectory.ids, self.truth[k]))
            )

    def _finish(self) -> None:
        self._ended = True
        self.stats.run_wall_s = time.perf_counter() - self.stats.first_clock
        end = self.slots
        self._clock_wall[end] = time.perf_counter()
        self._live_at_clock = set(self.live)
        self._clock_pub.put(
            protocol.encode(
                Clock(end, end * self.slot_s, self.schedule.owner(end), self.team, True)
            )
        )
        self._wait_estimates(end - 1, final=True)

    def _tick(self) -> None:
        if self.progress is not None:
            self.progress(1)

    def _wait(self, done: Callable[[], bool], what: Callable[[], str]) -> None:
        deadline = time.monotonic() + self.deadline_s
        while not done() and not self._stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                log.warning("late: %s (deadline %.1f s)", what(), self.deadline_s)
                return
            self._process(timeout=left)

    def _wait_estimates(self, slot: int, final: bool = False) -> None:
        """Wait (bounded by the deadline) for ``estimate(slot)`` of every agent live at the last
        clock. At the final clock an agent's last estimate can arrive after its liveliness
        token is gone (agents exit right after it, and declarations may overtake data), so
        there every agent live at the clock is waited for."""

        def missing() -> set[int]:
            alive = self._live_at_clock if final else self._live_at_clock & self.live
            return alive - self.recorder.estimated(slot)

        self._wait(
            lambda: not missing(), what=lambda: f"estimate {slot} of robot(s) {sorted(missing())}"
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
        except MessageError as exc:
            self.drops.drop(key, str(exc))

    def _on_liveliness(self, key: str, kind) -> None:
        import zenoh

        (rid,) = self.keys.robot_in(key, self.keys.alive("agent", "*"))
        if rid not in self._index:
            raise protocol.ProtocolError(f"robot {rid} is not in the team {self.team}")
        # Tokens are counted, not flagged: a restarted agent's new token can appear before the
        # old session's token is reported gone (when the router notices the loss only at the
        # lease's end).
        if kind == zenoh.SampleKind.PUT:
            self._tokens[rid] += 1
            if rid not in self.live:
                log.info("robot %d joined", rid)
            self.live.add(rid)
        else:
            self._tokens[rid] = max(self._tokens[rid] - 1, 0)
            if self._tokens[rid] == 0:
                # after the final clock, agents leaving is the normal end of the run
                (log.info if self._ended else log.warning)("robot %d left", rid)
                self.live.discard(rid)

    def _on_row(self, key: str, payload: bytes) -> None:
        (src,) = self.keys.robot_in(key, self.keys.tx("*"))
        row = protocol.decode_row(payload, src)
        if src not in self._index or row.slot > self.slot or row.slot < 0:
            raise protocol.ProtocolError(f"row of robot {src} for slot {row.slot} out of place")
        if self.schedule.owner(row.slot) != src:
            raise protocol.ProtocolError(f"robot {src} does not own slot {row.slot}")
        if self.mode == "lockstep":
            if row.slot == self.slot:
                self._rows.setdefault(row.slot, row)
            else:
                self.stats.late_rows += 1
        else:
            if row.slot != self.slot:
                self.stats.late_rows += 1
            self._relay(row, row.slot)

    def _relay(self, row: Row, slot: int) -> None:
        p = self.truth[slot]
        src = self._index[row.src]
        frame = protocol.RxFrameEncoder(row)
        for rid in self.team:
            if rid == row.src or rid not in self.live:
                continue
            d = separation_m(p, src, self._index[rid])
            rssi = self.channel.broadcast(slot, row.src, rid, d)
            if rssi is not None:
                self._rx_pub[rid].put(frame.encode(rssi))
                self.stats.relayed += 1

    def _on_range(self, key: str, query) -> None:
        """A ranging query: answered now if it is for the current slot; held until its slot
        starts if the slot's owner sent it one slot early (the agents do, so that the query's
        round trip is not on the slot's critical path); refused otherwise."""
        try:
            src, dst = self.keys.robot_in(key, self.keys.range("*", "*"))
            if query.payload is None:
                raise protocol.ProtocolError("ranging query without payload")
            slot = protocol.decode_range_query(query.payload.to_bytes()).slot
            early = slot == self.slot + 1
            if (slot != self.slot and not early) or self.schedule.owner(slot) != src:
                raise protocol.ProtocolError(f"robot {src} may not range in slot {slot}")
            if dst != self.schedule.ranging_target(slot):
                raise protocol.ProtocolError(f"robot {src} ranges {dst} out of turn")
        except protocol.ProtocolError:
            with query:  # ends the query without a reply
                raise
        if not early:
            with query:
                self._answer_range(slot, src, dst, key, query)
        elif slot < self.slots and not self._ended:
            self._held_queries.append((slot, src, dst, key, query))
        else:
            with query:  # a well-formed query for the slot after the last: no such slot
                pass

    def _answer_held_queries(self, slot: int | None) -> None:
        """Answer the queries held for ``slot`` now that it starts; end the others (stale, or
        all of them for None) without a reply."""
        held, self._held_queries = self._held_queries, []
        for s, src, dst, key, query in held:
            with query:
                if s == slot:
                    self._answer_range(s, src, dst, key, query)

    def _answer_range(self, slot: int, src: int, dst: int, key: str, query) -> None:
        """Reply with ToF and RSSI, or not at all when the emulated exchange is lost."""
        p = self.truth[slot]
        d = separation_m(p, self._index[src], self._index[dst])
        # a robot without a live agent has no radio to answer
        result = self.channel.ranging(slot, src, dst, d) if dst in self.live else None
        if result is None:
            self.stats.ranging_lost += 1
            return
        query.reply(key, protocol.encode(RangeReply(slot, src, dst, *result)))
        self.stats.ranging_replies += 1

    def _on_estimate(self, key: str, payload: bytes, arrived: float) -> None:
        (src,) = self.keys.robot_in(key, self.keys.estimate("*"))
        est = protocol.decode_estimate(payload, src)
        self.recorder.add(est)
        sent = self._clock_wall.get(est.slot + 1)
        if sent is not None:
            self.stats.latency_s[src].append(arrived - sent)
        next_clock = self._clock_wall.get(est.slot + 2)
        if next_clock is not None and arrived > next_clock:
            self.stats.late_after_next_clock += 1  # realtime: it missed its slot
