"""The ``rfloc-agent`` process's Zenoh shell around :class:`~rfloc_agent.session.AgentSession`.

Zenoh callbacks only put events on one queue, on Zenoh's receiving thread, so the link's order
holds across keys (docs/design.md §2). One loop takes the events in arrival order, decodes them
(a bad payload is counted and dropped, and changes nothing), hands them to the session and
carries out the actions it returns: ranging queries (Zenoh ``get``), the row, the estimate.
Besides Zenoh, the loop owns one timer per ranging query, in case Zenoh never reports its
end.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field

from rfloc_agent import protocol
from rfloc_agent.config import AgentConfig
from rfloc_agent.core import warm_up
from rfloc_agent.messages import MessageError, RangeQuery
from rfloc_agent.session import (
    Action,
    AgentSession,
    PublishEstimate,
    PublishRow,
    SendRangeQuery,
    SessionStats,
    Stop,
    Warn,
)
from rfloc_agent.transport import DropCounter, direct, freeze_startup_heap

log = logging.getLogger("rfloc.agent")

CLOCK, RX, RANGE_END, EMULATOR, STOP = "clock", "rx", "range_end", "emulator", "stop"

QUERY_END_MARGIN_S = 1.0
"""How long after a ranging query's own timeout the loop ends it itself [s], should Zenoh not
report its end."""


@dataclass
class AgentStats(SessionStats):
    """What the agent did (the session's counts) and what it dropped, per key."""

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
        Seed of the robot's keyed draws (the run's seed, to reproduce a simulation).
    range_timeout_s : float
        How long a ranging exchange may take once its slot has started [s]
        (:class:`AgentSession`).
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
        self.agent = AgentSession(robot_id, config, seed, range_timeout_s)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.drops = DropCounter(log)
        self._stop = threading.Event()
        self._running = True
        self._deadlines: dict[int, tuple[float, int]] = {}
        """Ranging query -> (monotonic deadline, slot)."""
        self._soonest = float("inf")
        """The earliest of the deadlines."""
        self._do = {
            SendRangeQuery: self._send_range_query,
            PublishRow: lambda a: self._tx.put(protocol.encode(a.row)),
            PublishEstimate: lambda a: self._est.put(protocol.encode(a.estimate)),
            Warn: lambda a: log.warning("robot %d: %s", self.robot_id, a.message),
            Stop: self._on_stop,
        }

    # ------------------------------------------------------------------------- zenoh callbacks
    def _enqueue(self, kind: str):
        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), sample.payload.to_bytes(), None))

        return direct(callback)

    def _on_emulator(self, sample) -> None:
        self.events.put((EMULATOR, str(sample.key_expr), b"", sample.kind))

    def stop(self) -> None:
        """Ask the loop to stop (thread- and signal-safe)."""
        self._stop.set()
        self.events.put((STOP, "", b"", None))

    # ------------------------------------------------------------------------------ main loop
    def run(self) -> AgentStats:
        import zenoh

        # load this profile's compiled kernels before listening: no backlog of clocks, and no
        # compilation in the middle of a slot (which would miss the emulator's deadline)
        warm_up(self.config)
        freeze_startup_heap()
        s = self.session
        block = zenoh.CongestionControl.BLOCK
        declared = [
            s.declare_subscriber(self.keys.clock, self._enqueue(CLOCK)),
            s.declare_subscriber(self.keys.rx(self.robot_id), self._enqueue(RX)),
            s.liveliness().declare_subscriber(
                self.keys.alive("emulator", "*"), direct(self._on_emulator), history=True
            ),
        ]
        self._tx = s.declare_publisher(self.keys.tx(self.robot_id), congestion_control=block)
        self._est = s.declare_publisher(self.keys.estimate(self.robot_id), congestion_control=block)
        # Declared last: once the emulator sees the token, the subscribers above exist.
        token = s.liveliness().declare_token(self.keys.alive("agent", self.robot_id))
        log.info("robot %d up on %s", self.robot_id, self.keys.prefix)
        try:
            while self._running and not self._stop.is_set():
                try:
                    event = self.events.get(timeout=self._wait_s())
                except queue.Empty:
                    event = None
                if event is not None:
                    self._handle(*event)
                if self._soonest <= time.monotonic():
                    self._expire_queries()
        finally:
            token.undeclare()
            for d in declared:
                d.undeclare()
            self._tx.undeclare()
            self._est.undeclare()
        stats = self.agent.stats
        return AgentStats(**vars(stats), drops=dict(self.drops.by_key))

    def _handle(self, kind: str, key: str, payload: bytes, extra) -> None:
        agent = self.agent
        try:
            if kind == CLOCK:
                actions = agent.on_clock(protocol.decode_clock(payload))
            elif kind == RX:
                actions = agent.on_frame(protocol.decode_rx_frame(payload))
            elif kind == RANGE_END:
                self._range_end(key, *extra)
                return
            elif kind == EMULATOR:
                import zenoh

                if extra == zenoh.SampleKind.PUT:
                    actions = agent.on_emulator_seen()
                else:
                    actions = agent.on_emulator_gone()
            else:
                return
        except MessageError as exc:
            self.drops.drop(key, str(exc))
            return
        if actions:
            self._carry_out(actions)

    def _range_end(self, key: str, query: int, target: int, replies: list[bytes]) -> None:
        """A ranging query ended, with the payloads of its replies (usually one, or none when
        the exchange was lost)."""
        if self._deadlines.pop(query, None) is not None:
            self._soonest = min((d for d, _ in self._deadlines.values()), default=math.inf)
        for payload in replies:
            try:
                reply = protocol.decode_range_reply(payload, self.robot_id, target)
            except MessageError as exc:
                self.drops.drop(key, str(exc))
                continue
            self.agent.on_range_reply(query, reply)
        self._carry_out(self.agent.on_range_end(query))

    def _carry_out(self, actions: list[Action]) -> None:
        for action in actions:
            self._do[type(action)](action)

    def _on_stop(self, _: Stop) -> None:
        self._running = False

    def _send_range_query(self, action: SendRangeQuery) -> None:
        """A Zenoh query whose end comes back through the event queue, with its replies."""
        import zenoh
        from zenoh.handlers import Callback

        key = self.keys.range(self.robot_id, action.target)
        replies: list[bytes] = []

        def on_reply(reply) -> None:  # on Zenoh's receiving thread, before on_end
            if reply.ok is not None:
                replies.append(reply.ok.payload.to_bytes())

        def on_end() -> None:
            self.events.put((RANGE_END, key, b"", (action.query, action.target, replies)))

        deadline = time.monotonic() + action.timeout_s + QUERY_END_MARGIN_S
        self._deadlines[action.query] = (deadline, action.slot)
        self._soonest = min(self._soonest, deadline)
        self.session.get(
            key,
            Callback(on_reply, on_end, indirect=False),
            payload=protocol.encode(RangeQuery(action.slot)),
            timeout=action.timeout_s,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def _wait_s(self) -> float:
        """How long the loop may wait for the next event [s]: until the next query deadline,
        and at most 0.5 s (to notice :meth:`stop`)."""
        return min(max(self._soonest - time.monotonic(), 0.0), 0.5)

    def _expire_queries(self) -> None:
        """End the ranging queries whose deadline has passed (Zenoh never reported their
        end)."""
        now = time.monotonic()
        for query, (deadline, slot) in list(self._deadlines.items()):
            if deadline <= now:
                del self._deadlines[query]
                log.warning("ranging query of slot %d did not finish", slot)
                self._carry_out(self.agent.on_range_end(query))
        self._soonest = min((d for d, _ in self._deadlines.values()), default=math.inf)
