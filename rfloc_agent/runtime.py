"""The ``rfloc-agent`` process: one robot's :class:`AgentCore` driven over Zenoh.

Zenoh callbacks only put ``(kind, key, payload)`` on a queue; one loop takes events in arrival
order, decodes and validates them (bad ones are counted and dropped), and drives the core:

* ``clock(k)``: finish slot ``k - 1`` (publish its estimate), then start slot ``k``; in its own
  slot the robot ranges its round-robin target (a Zenoh query, answered with ToF and RSSI or
  not at all when the exchange is lost), applies the result and broadcasts its row. The query
  goes out one slot early, right after ``estimate(k - 2)`` when ``clock(k - 1)`` shows that the
  robot owns slot ``k``; the emulator holds it and answers as slot ``k`` starts (or at once, if
  it arrives after ``clock(k)``). The exchange is still the one of slot ``k`` (its geometry and
  draws), applied after slot ``k``'s prediction: the estimates are the same, and the query's
  round trip is off the slot's critical path.
* ``air/rx/<id>``: a relayed broadcast of another robot, with the RSSI measured here.
* the final clock (``end``) finishes the last slot; the loop then stops.

An estimate is published every slot; before the robot can estimate, it publishes itself alone
(``ids = [id]``), so that the emulator always knows the slot is done.
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass, field

import numpy as np

from rfloc_agent import protocol
from rfloc_agent.config import AgentConfig
from rfloc_agent.core import AgentCore, warm_up
from rfloc_agent.messages import Clock, Estimate, RangeQuery
from rfloc_agent.tdma import Schedule
from rfloc_agent.transport import DropCounter, freeze_startup_heap

log = logging.getLogger("rfloc.agent")

CLOCK, RX, STOP = "clock", "rx", "stop"

EARLY_QUERY_WAIT_S = 10.0
"""How much longer than ``range_timeout_s`` a ranging query sent one slot early may wait for
its slot [s]. In lockstep the emulator may spend two deadlines (1 s each by default) on the
slot before it; a held query is answered or ended as soon as its slot starts (or the run
ends), so the bound only matters when the emulator is gone."""


@dataclass
class AgentStats:
    slots: int = 0
    estimates: int = 0
    ranging_ok: int = 0
    ranging_lost: int = 0
    late_rows: int = 0
    drops: dict[str, int] = field(default_factory=dict)


class AgentRuntime:
    """Runs one robot on an open Zenoh session until the final clock or :meth:`stop`.

    Parameters
    ----------
    session : zenoh.Session
    robot_id : int
    keys : protocol.Keys
    config : AgentConfig
    seed : int
        Seed of the Monte-Carlo draws (the run's seed, to reproduce a simulation).
    range_timeout_s : float
        How long a ranging exchange may take once its slot has started [s] before it counts
        as lost (a query sent a slot early may wait :data:`EARLY_QUERY_WAIT_S` more for its
        slot to start).
    """

    def __init__(
        self,
        session,
        robot_id: int,
        keys: protocol.Keys,
        config: AgentConfig,
        seed: int,
        range_timeout_s: float = 2.0,
    ) -> None:
        self.session = session
        self.robot_id = robot_id
        self.keys = keys
        self.config = config
        self.seed = seed
        self.range_timeout_s = range_timeout_s
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.drops = DropCounter(log)
        self.stats = AgentStats()
        self.core: AgentCore | None = None
        self._stop = threading.Event()
        self.ended = False
        self._early_query: tuple[int, queue.SimpleQueue] | None = None

    # ------------------------------------------------------------------------- zenoh callbacks
    def _enqueue(self, kind: str):
        """A callback that queues the sample, run directly on Zenoh's receiving thread.

        ``indirect=False``: by default zenoh-python runs each subscriber's callback on a thread
        of its own, so a clock could overtake the frame relayed just before it on another key;
        on the receiving thread the queue keeps the link's FIFO order across keys.
        """
        from zenoh.handlers import Callback

        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), sample.payload.to_bytes()))

        return Callback(callback, indirect=False)

    def stop(self) -> None:
        """Ask the loop to stop (thread- and signal-safe)."""
        self._stop.set()
        self.events.put((STOP, "", b""))

    # ------------------------------------------------------------------------------ main loop
    def run(self) -> AgentStats:
        import zenoh

        # load this profile's compiled kernels before listening: no backlog of clocks, and no
        # compilation in the middle of a slot (which would miss the emulator's deadline)
        warm_up(self.config)
        freeze_startup_heap()
        s = self.session
        subs = [
            s.declare_subscriber(self.keys.clock, self._enqueue(CLOCK)),
            s.declare_subscriber(self.keys.rx(self.robot_id), self._enqueue(RX)),
        ]
        self._tx = s.declare_publisher(
            self.keys.tx(self.robot_id),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._est = s.declare_publisher(
            self.keys.estimate(self.robot_id),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        # Declared last: once the emulator sees the token, the subscribers above exist.
        token = s.liveliness().declare_token(self.keys.alive("agent", self.robot_id))
        log.info("robot %d up on %s", self.robot_id, self.keys.prefix)
        try:
            while not self._stop.is_set() and not self.ended:
                try:
                    kind, key, payload = self.events.get(timeout=0.5)
                except queue.Empty:
                    continue
                self._handle(kind, key, payload)
        finally:
            token.undeclare()
            for sub in subs:
                sub.undeclare()
            self._tx.undeclare()
            self._est.undeclare()
        self.stats.drops = dict(self.drops.by_key)
        return self.stats

    def _handle(self, kind: str, key: str, payload: bytes) -> None:
        try:
            if kind == CLOCK:
                self._on_clock(protocol.decode_clock(payload))
            elif kind == RX:
                frame = protocol.decode_rx_frame(payload)
                if self.core is not None and frame.row.src in self.core.index:
                    if self.core.slot is not None and frame.row.slot < self.core.slot:
                        self.stats.late_rows += 1
                    self.core.on_row(frame.row, frame.rssi_dbm)
        except protocol.ProtocolError as exc:
            self.drops.drop(key, str(exc))

    def _on_clock(self, clock: Clock) -> None:
        if self.robot_id not in clock.team:
            raise protocol.ProtocolError(f"robot {self.robot_id} is not in the clock's team")
        core = self.core
        if core is not None and core.team != tuple(sorted(clock.team)):
            log.warning("the team changed to %s: starting afresh", clock.team)
            core = self.core = None
        if core is not None and core.slot is not None and clock.slot <= core.slot:
            raise protocol.ProtocolError(f"clock {clock.slot} does not advance ({core.slot})")
        schedule = core.schedule if core is not None else Schedule(clock.team)
        owner = not clock.end and schedule.owner(clock.slot) == self.robot_id
        # The owner's ranging query went out one slot early (below) and the emulator answers
        # it as this slot starts; without one (a robot that just joined), it goes out now, so
        # its round trip overlaps the estimate of the previous slot. The result is applied
        # after start_slot, as in the simulator.
        early, self._early_query = self._early_query, None
        answers = None
        if owner:
            if early is not None and early[0] == clock.slot:
                answers = early[1]
            else:
                answers = self._send_range_query(
                    clock.slot, schedule.ranging_target(clock.slot), self.range_timeout_s
                )
        if core is not None and core.slot is not None:
            self._publish_estimate(core.finish_slot(), core)
        following = clock.slot + 1
        if not clock.end and schedule.owner(following) == self.robot_id:
            # after estimate(k - 1), which it must not delay; in lockstep the emulator still
            # waits for this slot's row, so it holds the query before clock(k + 1)
            self._early_query = (
                following,
                self._send_range_query(
                    following,
                    schedule.ranging_target(following),
                    self.range_timeout_s + EARLY_QUERY_WAIT_S,
                ),
            )
        if clock.end:
            self.ended = True
            return
        if core is None:
            core = self.core = AgentCore(self.robot_id, clock.team, self.config, seed=self.seed)
        core.start_slot(clock.slot, clock.t)
        self.stats.slots += 1
        if answers is not None:
            self._apply_range_and_send_row(clock.slot, schedule.ranging_target(clock.slot), answers)

    def _send_range_query(self, slot: int, target: int, timeout_s: float) -> queue.SimpleQueue:
        """Send the owner's ranging query of ``slot``, which may take ``timeout_s`` [s]; its
        replies, then None, arrive on the returned queue.

        The callback runs on Zenoh's receiving thread; ``None`` marks the end of the query (the
        emulator answered, or stayed silent because the exchange was lost, or it timed out).
        """
        import zenoh
        from zenoh.handlers import Callback

        answers: queue.SimpleQueue = queue.SimpleQueue()

        def on_reply(reply) -> None:
            if reply.ok is not None:
                answers.put(reply.ok.payload.to_bytes())

        self.session.get(
            self.keys.range(self.robot_id, target),
            Callback(on_reply, lambda: answers.put(None), indirect=False),
            payload=protocol.encode(RangeQuery(slot)),
            timeout=timeout_s,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        return answers

    def _apply_range_and_send_row(self, slot: int, target: int, answers) -> None:
        """Wait for the ranging query to end, apply its result (if any) and broadcast the row;
        events that arrive meanwhile wait in the main queue, in order."""
        core = self.core
        assert core is not None
        key = self.keys.range(self.robot_id, target)
        result = None
        try:
            wait_s = self.range_timeout_s + EARLY_QUERY_WAIT_S + 1.0
            while (payload := answers.get(timeout=wait_s)) is not None:
                try:
                    r = protocol.decode_range_reply(payload, self.robot_id, target)
                except protocol.ProtocolError as exc:
                    self.drops.drop(key, str(exc))
                    continue
                if r.slot == slot and result is None:
                    result = r
        except queue.Empty:
            log.warning("ranging query of slot %d did not finish", slot)
        if result is not None:
            core.on_range(result.dst, result.tof_m, result.rssi_dbm)
            self.stats.ranging_ok += 1
        else:
            self.stats.ranging_lost += 1
        self._tx.put(protocol.encode(core.own_row()))

    def _publish_estimate(self, estimate: Estimate | None, core: AgentCore) -> None:
        if estimate is None:
            estimate = Estimate(
                self.robot_id,
                core._current_slot(),
                core.t,
                (self.robot_id,),
                np.zeros((1, 2)),
                np.zeros((1, 2, 2)),
                self.config.profile,
            )
        else:
            self.stats.estimates += 1
        self._est.put(protocol.encode(estimate))
