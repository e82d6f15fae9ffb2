"""The slot protocol of one run (``docs/design.md`` §2), sans I/O: what a robot does with the
accepted clocks, frames and ranging exchanges of the run it follows.

* ``clock(k)`` finishes slot ``k - 1`` (publish its estimate; before the robot can estimate,
  itself alone, so that the emulator knows the slot is done) and starts slot ``k`` (predict
  every ranging filter to ``t``). A clock handled while the agent is behind real time
  (:attr:`SlotProtocol.behind`) finishes its slot with the tracker's prediction only, without
  the MDS, so that the agent catches up.
* In its own slot the robot ranges its target, applies the result (or counts the exchange lost)
  and then broadcasts its row. The target is the core's choice when the query is sent
  (:meth:`AgentCore.ranging_target`); without a core yet, the round-robin target. The query
  goes out one slot early, right after ``estimate(k - 2)`` when ``clock(k - 1)`` shows the
  robot owns slot ``k``; the emulator holds it and answers as slot ``k`` starts. A robot that
  has no early query for its slot (it just joined) sends it at ``clock(k)``, before the
  estimate of ``k - 1``. Either way the exchange is slot ``k``'s and is applied after slot
  ``k``'s prediction, as in the simulator.
* While the robot waits for its own slot's exchange, clocks and frames that arrive wait here,
  in order, and are handled once the row is out.
* The final clock (``end``) finishes the run's last slot.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.session.actions import (
    Action,
    PublishEstimate,
    PublishRow,
    SendRangeQuery,
    SessionStats,
)
from rfloc_agent.wire.messages import Clock, Estimate, RangeReply, RxFrame
from rfloc_agent.wire.tdma import Schedule

EARLY_QUERY_WAIT_S = 10.0
"""How much longer than the ranging timeout a query sent one slot early may wait for its slot
[s]. In lockstep the emulator may spend two deadlines (1 s each by default) on the slot before
it; a held query is answered or ended as soon as its slot starts (or the run ends), so the
bound only matters when the emulator is gone."""


@dataclass
class _Query:
    slot: int
    target: int
    reply: RangeReply | None = None
    ended: bool = False


@dataclass
class SlotProtocol:
    """One robot's part of the slots of one run.

    Parameters
    ----------
    robot_id : int
    run : int
        The run (every action carries it).
    schedule : Schedule
        The run's TDMA schedule (its team, sorted).
    config : AgentConfig
    seed : int
        Seed of the robot's keyed draws.
    range_timeout_s : float
        How long a ranging exchange may take once its slot has started [s].
    query_ids : iterator of int
        Where query ids come from: unique over every run of the agent.
    stats : SessionStats
    on_end : callable
        Called with the run's final clock once it is handled; returns the actions that follow.

    Attributes
    ----------
    core : AgentCore or None
        The estimator of the run, made at its first slot; None once the run has ended.
    behind : bool
        The last clock accepted found the agent behind real time: the next estimate is only
        predicted.
    """

    robot_id: int
    run: int
    schedule: Schedule
    config: AgentConfig
    seed: int
    range_timeout_s: float
    query_ids: Iterator[int]
    stats: SessionStats
    on_end: Callable[[Clock], list[Action]]
    core: AgentCore | None = field(default=None, init=False)
    behind: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self._queries: dict[int, _Query] = {}
        self._early: int | None = None
        """The query sent one slot early, until that slot's clock."""
        self._awaiting: int | None = None
        """The own slot's query that must end before the row goes out."""
        self._backlog: deque[Clock | RxFrame] = deque()
        """Clocks and frames that arrived while the row waited."""

    # ------------------------------------------------------------------------------- events
    def clock(self, clock: Clock) -> list[Action]:
        """An accepted clock of the run: handled now, or after the row that waits."""
        if self._awaiting is not None:
            self._backlog.append(clock)
            return []
        return self._clock(clock)

    def frame(self, frame: RxFrame) -> None:
        """A team mate's broadcast of the run, as received here."""
        if self._awaiting is not None:
            self._backlog.append(frame)
            return
        core = self.core
        if core is not None and frame.row.src in core.index:
            if core.slot is not None and frame.row.slot < core.slot:
                self.stats.late_rows += 1
            core.on_row(frame.row, frame.rssi_dbm)

    def range_reply(self, query: int, reply: RangeReply) -> None:
        """A reply to query ``query``; the first reply of the query's slot counts."""
        q = self._queries.get(query)
        if q is not None and not q.ended and q.reply is None and reply.slot == q.slot:
            q.reply = reply

    def range_end(self, query: int) -> list[Action]:
        """Query ``query`` ended (answered, lost or timed out); its reply, if any, is applied
        now if its slot is running."""
        q = self._queries.get(query)
        if q is None or q.ended:
            return []
        q.ended = True
        if self._awaiting == query:
            return self._send_row()
        if query != self._early:
            del self._queries[query]  # abandoned: its slot went by without it
        return []

    def end_queries(self) -> list[Action]:
        """End every outstanding query now (the run's emulator is gone: none will be
        answered)."""
        actions: list[Action] = []
        for query in sorted(self._queries):
            actions += self.range_end(query)
        return actions

    # ------------------------------------------------------------------------------ internals
    def _clock(self, clock: Clock) -> list[Action]:
        me = self.robot_id
        schedule = self.schedule
        actions: list[Action] = []
        owner = not clock.end and schedule.owner(clock.slot) == me
        early, self._early = self._early, None
        mine = None
        if owner:
            q = self._queries.get(early) if early is not None else None
            if q is not None and q.slot == clock.slot:
                mine = early
            else:
                # no query went out early (the robot just joined): send it now, so that its
                # round trip overlaps the estimate of the previous slot
                action = self._query(clock.slot, self._target(clock.slot), self.range_timeout_s)
                mine = action.query
                actions.append(action)
        if len(self._queries) > (mine is not None):
            for stale in [k for k, q in self._queries.items() if k != mine and q.ended]:
                del self._queries[stale]
        core = self.core
        if core is not None and core.slot is not None:
            actions.append(PublishEstimate(self._estimate(core), self.run))
        following = clock.slot + 1
        if not clock.end and schedule.owner(following) == me:
            # after estimate(k - 1), which it must not delay; in lockstep the emulator still
            # waits for this slot's row, so it holds the query until clock(k + 1)
            wait = self.range_timeout_s + EARLY_QUERY_WAIT_S
            action = self._query(following, self._target(following), wait)
            self._early = action.query
            actions.append(action)
        if clock.end:
            self.core = None
            return actions + self.on_end(clock)
        if core is None:
            core = self.core = AgentCore(me, schedule.team, self.config, self.seed, schedule.slot_s)
        core.start_slot(clock.slot, clock.t)
        self.stats.slots += 1
        if mine is not None:
            self._awaiting = mine
            if self._queries[mine].ended:
                actions += self._send_row()
        return actions

    def _target(self, slot: int) -> int:
        """Whom this robot ranges in its slot ``slot``: the core's choice from its state now
        (the last slot it finished), or round robin before the run's first slot here."""
        core = self.core
        target = None if core is None else core.ranging_target(slot)
        if target is None:
            target = self.schedule.ranging_target(slot)
        return target

    def _query(self, slot: int, target: int, timeout_s: float) -> SendRangeQuery:
        query = next(self.query_ids)
        self._queries[query] = _Query(slot, target)
        return SendRangeQuery(query, slot, target, timeout_s)

    def _estimate(self, core: AgentCore) -> Estimate:
        measure = not self.behind
        if not measure:
            self.stats.predicted_only += 1
        estimate = core.finish_slot(measure)
        if estimate is None:
            assert core.slot is not None
            return Estimate.alone(self.robot_id, core.slot, core.t, self.config.profile)
        self.stats.estimates += 1
        return estimate

    def _send_row(self) -> list[Action]:
        """Apply the own slot's exchange (or count it lost), broadcast the row, then handle
        what waited meanwhile."""
        core = self.core
        query = self._awaiting
        assert core is not None and query is not None
        self._awaiting = None
        reply = self._queries.pop(query).reply
        if reply is not None:
            core.on_range(reply.dst, reply.tof_m, reply.rssi_dbm)
            self.stats.ranging_ok += 1
        else:
            self.stats.ranging_lost += 1
        actions: list[Action] = [PublishRow(core.own_row(), self.run)]
        while self._backlog and self._awaiting is None and self.core is not None:
            event = self._backlog.popleft()
            if isinstance(event, Clock):
                actions += self._clock(event)
            else:
                self.frame(event)
        return actions
