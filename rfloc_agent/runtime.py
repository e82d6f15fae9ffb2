"""The ``rfloc-agent`` process's Zenoh shell around
:class:`~rfloc_agent.session.agent.AgentSession`.

Zenoh callbacks only put events on one queue, on Zenoh's receiving thread, so the link's order
holds across keys (docs/design.md §2). One loop takes the events in arrival order, decodes them
(a bad payload is counted and dropped, and changes nothing), hands them to the session and
carries out the actions it returns: ranging queries (Zenoh ``get``), the row, the estimate.
Besides Zenoh, the loop owns one timer per ranging query, in case Zenoh never reports its
end.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field

from rfloc_agent.estimator.core import warm_up
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.net.transport import (
    DropCounter,
    congestion_control,
    direct,
    freeze_startup_heap,
    undeclared_at_exit,
)
from rfloc_agent.session.actions import (
    Action,
    Log,
    PublishEstimate,
    PublishRow,
    SendRangeQuery,
    SessionStats,
    Stop,
)
from rfloc_agent.session.agent import AgentSession
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import MessageError, RangeQuery

log = logging.getLogger("rfloc.agent")

CLOCK, RX, RANGE_END, EMULATOR, AGENT, STOP = range(6)
"""Kinds of the events that the Zenoh callbacks queue for the main loop."""

QUERY_END_MARGIN_S = 1.0
"""How long after a ranging query's own timeout the loop ends it itself [s], should Zenoh not
report its end."""
CLAIM_CHECK_TIMEOUT_S = 2.0
CLAIM_WAIT_S = 12.0
"""How long a starting agent waits for a live token of its robot to go before it refuses to
start [s]: a computer that lost power leaves its agent's token at the router until the
transport lease ends (10 s by Zenoh's default, 3 s in ``deploy/zenoh/``), and its replacement,
restarted by systemd, must not be refused for it."""
CLAIM_RECHECK_S = 0.5
"""How long the agent asks the router for another agent's token of its robot at start [s]."""


@dataclass
class AgentStats(SessionStats):
    """What the agent did (the session's counts), what it dropped, per key, and how it
    ended."""

    drops: dict[str, int] = field(default_factory=dict)
    run_cpu_s: float = 0.0
    """The process's CPU time (every thread) from the first clock it handled to the end of its
    loop [s]: with ``exit_at_end``, its runs' cost without start-up."""
    status: int = 0
    """Exit status: 0, or 2 when the agent must not run (``message`` says why)."""
    message: str = ""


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
    exit_at_end : bool
        Stop after the first run's end instead of waiting for the next run.
    claim_wait_s : float
        How long to wait for another live agent token of this robot to go before refusing to
        start [s] (:data:`CLAIM_WAIT_S`).
    """

    def __init__(
        self,
        session,
        robot_id: int,
        keys: protocol.Keys,
        config: AgentConfig,
        seed: int,
        range_timeout_s: float = 2.0,
        exit_at_end: bool = False,
        claim_wait_s: float = CLAIM_WAIT_S,
    ) -> None:
        self.session = session
        self.robot_id = robot_id
        self.keys = keys
        self.config = config
        self.session_id = str(session.info.zid())
        self.agent = AgentSession(
            robot_id,
            config,
            seed,
            range_timeout_s,
            exit_at_end=exit_at_end,
            session_id=self.session_id,
        )
        self.claim_wait_s = claim_wait_s
        self._status = (0, "")
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.drops = DropCounter(log)
        self._stop = threading.Event()
        self._running = True
        self._deadlines: dict[int, tuple[float, int]] = {}
        """Ranging query -> (monotonic deadline, slot)."""
        self._soonest = float("inf")
        """The earliest of the deadlines."""
        self._first_clock_cpu_s: float | None = None
        self._do = {
            SendRangeQuery: self._send_range_query,
            PublishRow: lambda a: self._tx[self.agent.lockstep].put(protocol.encode(a.row, a.run)),
            PublishEstimate: lambda a: self._est[self.agent.lockstep].put(
                protocol.encode(a.estimate, a.run)
            ),
            Log: lambda a: log.log(a.level, "robot %d: %s", self.robot_id, a.message),
            Stop: self._on_stop,
        }

    # ------------------------------------------------------------------------- zenoh callbacks
    def _enqueue(self, kind: int):
        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), sample.payload.to_bytes(), None))

        return direct(callback)

    def _on_clock(self, sample) -> None:
        # stamped on arrival: the clock sanity rules compare slots with the time between them
        self.events.put((CLOCK, str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    def _on_token(self, kind: int):
        def callback(sample) -> None:
            self.events.put((kind, str(sample.key_expr), b"", (sample.kind, time.monotonic())))

        return direct(callback)

    def stop(self) -> None:
        """Ask the loop to stop (thread- and signal-safe)."""
        self._stop.set()
        self.events.put((STOP, "", b"", None))

    # ------------------------------------------------------------------------------ main loop
    def run(self) -> AgentStats:
        # load this profile's compiled kernels before listening: no backlog of clocks, and no
        # compilation in the middle of a slot (which would miss the emulator's deadline)
        warm_up(self.config)
        freeze_startup_heap()
        s = self.session
        me, keys = self.robot_id, self.keys
        rival = self._wait_for_claim()
        if rival is not None:
            message = (
                f"robot {me} already has an agent (liveliness token {keys.agent_token(me, rival)}"
                f", still live after {self.claim_wait_s:g} s); refusing to start a second one"
            )
            return AgentStats(**vars(self.agent.stats), status=2, message=message)
        with contextlib.ExitStack() as declared:  # every declaration undone, last first
            keep = undeclared_at_exit(declared)
            # the emulators' tokens first: the router then sends a run's token before its
            # clocks, and the session follows only runs whose emulator it knows live
            keep(
                s.liveliness().declare_subscriber(
                    keys.emulator_token(), self._on_token(EMULATOR), history=True
                )
            )
            keep(s.declare_subscriber(keys.clock, direct(self._on_clock)))
            keep(s.declare_subscriber(keys.rx(me), self._enqueue(RX)))
            keep(
                s.liveliness().declare_subscriber(
                    keys.agent_token(me), self._on_token(AGENT), history=True
                )
            )
            # a publisher of each kind per key: the run's pacing chooses (congestion_control)
            self._tx = {
                lockstep: keep(
                    s.declare_publisher(
                        keys.tx(me), congestion_control=congestion_control(lockstep)
                    )
                )
                for lockstep in (True, False)
            }
            self._est = {
                lockstep: keep(
                    s.declare_publisher(
                        keys.estimate(me), congestion_control=congestion_control(lockstep)
                    )
                )
                for lockstep in (True, False)
            }
            # Declared last: once the emulator sees the token, the subscribers above exist.
            keep(s.liveliness().declare_token(keys.agent_token(me, self.session_id)))
            self.agent.on_token_declared(time.monotonic())
            log.info("robot %d up on %s (session %s)", me, keys.prefix, self.session_id)
            while self._running and not self._stop.is_set():
                try:
                    event = self.events.get(timeout=self._wait_s())
                except queue.Empty:
                    event = None
                if event is not None:
                    self._handle(*event)
                if self._soonest <= time.monotonic():
                    self._expire_queries()
        stats = self.agent.stats
        status, message = self._status
        first = self._first_clock_cpu_s
        return AgentStats(
            **vars(stats),
            drops=dict(self.drops.by_key),
            run_cpu_s=0.0 if first is None else time.process_time() - first,
            status=status,
            message=message,
        )

    def _wait_for_claim(self) -> str | None:
        """The session of another live agent of this robot still live after
        ``claim_wait_s``, or None."""
        deadline = time.monotonic() + self.claim_wait_s
        rival = self._claimed_by()
        if rival is not None and self.claim_wait_s > 0:
            log.warning(
                "robot %d has a live agent token (session %s): waiting up to %g s for it to go "
                "(a computer that lost power leaves its token until the router's lease ends)",
                self.robot_id,
                rival,
                self.claim_wait_s,
            )
        while rival is not None and time.monotonic() < deadline and not self._stop.is_set():
            self._stop.wait(CLAIM_RECHECK_S)
            rival = self._claimed_by()
        return rival

    def _claimed_by(self) -> str | None:
        """The session of another live agent of this robot, if the router knows one."""
        replies = self.session.liveliness().get(
            self.keys.agent_token(self.robot_id), timeout=CLAIM_CHECK_TIMEOUT_S
        )
        rival = None
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                _, session = self.keys.agent_of_token(str(reply.ok.key_expr))
            except MessageError:
                continue
            if session != self.session_id:
                rival = session
        return rival

    def _handle(self, kind: int, key: str, payload: bytes, extra) -> None:
        agent = self.agent
        try:
            if kind == CLOCK:
                if self._first_clock_cpu_s is None:
                    self._first_clock_cpu_s = time.process_time()
                actions = agent.on_clock(protocol.decode_clock(payload), extra, time.monotonic())
            elif kind == RX:
                actions = agent.on_frame(protocol.decode_rx_frame(payload))
            elif kind == RANGE_END:
                self._range_end(key, *extra)
                return
            elif kind == EMULATOR:
                import zenoh

                run = self.keys.run_of_token(key)
                if extra[0] == zenoh.SampleKind.PUT:
                    actions = agent.on_emulator_seen(run)
                else:
                    actions = agent.on_emulator_gone(run)
            elif kind == AGENT:
                import zenoh

                _, session = self.keys.agent_of_token(key)
                if extra[0] == zenoh.SampleKind.PUT:
                    actions = agent.on_agent_seen(session, extra[1])
                else:
                    actions = agent.on_agent_gone(session)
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

    def _on_stop(self, action: Stop) -> None:
        self._running = False
        self._status = (action.status, action.message)
        if action.status:
            log.error("robot %d: %s", self.robot_id, action.message)

    def _send_range_query(self, action: SendRangeQuery) -> None:
        """A Zenoh query whose end comes back through the event queue, with its replies."""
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
            payload=protocol.encode(RangeQuery(action.slot), self.agent.run),
            timeout=action.timeout_s,
            congestion_control=congestion_control(self.agent.lockstep),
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
