"""An in-memory link between the emulated medium and a team's agent sessions (in the way of
python-can's ``VirtualBus``): the lockstep emulator and its agents in one process, without Zenoh
(``docs/design.md`` §5, §7).

:class:`LockstepLink` wires a :class:`~radio_emulator.world.medium.Medium` to one
:class:`~rfloc_agent.session.agent.AgentSession` per robot exactly as the emulator wires them over
Zenoh in lockstep: ``clock(k)`` to every agent, the ranging queries it held for slot ``k``
answered after it, the owner's row relayed to whom the channel lets hear it, then ``clock(k +
1)``. The actions of the sessions are carried out in the order they are produced (one FIFO
link), so the agents run the same code path as in their processes, and the in-process
simulator (:mod:`radio_emulator.evaluation.simulation`) is this link.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

from radio_emulator.world.medium import Exchange, Medium, Ranging
from rfloc_agent.session.actions import Log, PublishEstimate, PublishRow, SendRangeQuery, Stop
from rfloc_agent.session.agent import AgentSession
from rfloc_agent.wire.messages import Clock, Estimate, Row, RxFrame


class LockstepLink:
    """A medium and its team's sessions, run slot by slot in lockstep.

    Parameters
    ----------
    medium : Medium
        The emulated world of the run; its live robots are the sessions' robots.
    sessions : mapping of int to AgentSession
        One session per robot of the team; each is told that the run's emulator is live.

    Attributes
    ----------
    row : Row or None
        The row broadcast in the latest slot.
    targets : dict of int to int
        Whom each slot's owner queried, by slot (the latest slots only).
    stopped : dict of int to Stop
        The sessions that stopped, and how.
    logs : list of (int, Log)
        What the sessions asked to log, by robot (cleared by the caller when it wants).
    """

    def __init__(self, medium: Medium, sessions: Mapping[int, AgentSession]) -> None:
        self.medium = medium
        self.sessions = dict(sessions)
        self.row: Row | None = None
        self.targets: dict[int, int] = {}
        self.stopped: dict[int, Stop] = {}
        self.logs: list[tuple[int, Log]] = []
        self._run = medium.run
        self._pending: deque = deque()
        self._estimates: list[Estimate] = []
        for session in self.sessions.values():
            session.on_emulator_seen(self._run)

    def slot(self, slot: int) -> list[Estimate]:
        """Run slot ``slot`` (the next one); returns the estimates published meanwhile: every
        agent's estimate of the slot before (``estimate(k - 1)`` follows ``clock(k)``)."""
        clock, released = self.medium.start_slot(slot)
        self.targets.pop(slot - 2, None)
        return self._deliver(clock, released)

    def finish(self) -> list[Estimate]:
        """End the run with its final clock; returns the estimates of its last slot."""
        clock, released = self.medium.finish()
        return self._deliver(clock, released)

    def _deliver(self, clock: Clock, released: list[Ranging]) -> list[Estimate]:
        pending = self._pending
        for rid, session in self.sessions.items():
            pending.extend((rid, a) for a in session.on_clock(clock))
        self._flush()
        for outcome in released:
            self._answer(outcome)
        self._flush()
        estimates, self._estimates = self._estimates, []
        return estimates

    def _answer(self, outcome: Ranging) -> None:
        rid, query = outcome.handle
        session = self.sessions[rid]
        if outcome.exchange is Exchange.ANSWERED:
            session.on_range_reply(query, outcome.reply)
        if outcome.exchange is not Exchange.HELD:
            self._pending.extend((rid, a) for a in session.on_range_end(query))

    def _flush(self) -> None:
        pending = self._pending
        while pending:
            rid, action = pending.popleft()
            kind = type(action)
            if kind is PublishEstimate:
                self._estimates.append(action.estimate)
            elif kind is SendRangeQuery:
                self.targets[action.slot] = action.target
                self._answer(
                    self.medium.range_query(rid, action.target, action.slot, (rid, action.query))
                )
            elif kind is PublishRow:
                row = self.row = action.row
                run = self._run
                for dst, rssi in self.medium.deliveries(row):
                    heard = RxFrame(row, rssi, run=run)
                    pending.extend((dst, a) for a in self.sessions[dst].on_frame(heard))
            elif kind is Stop:
                self.stopped[rid] = action
            else:
                self.logs.append((rid, action))
