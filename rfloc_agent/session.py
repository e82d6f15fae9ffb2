"""The agent session: one robot's part of the team protocol as a sans-I/O state machine.

:class:`AgentSession` sits above :class:`~rfloc_agent.core.AgentCore`. It takes the decoded
events a robot meets -- a clock, a received frame, a ranging reply and the end of a ranging
query (answered, silent because the exchange was lost, or timed out), the emulator seen or
gone -- and returns the actions to carry out, in order: send a ranging query, publish the
row, publish the estimate, warn, stop. It reads no clock and touches no network; the Zenoh
runtime (:mod:`rfloc_agent.runtime`) carries out its actions and feeds it events, and its unit
tests drive it event by event.

The rules (``docs/design.md`` §2):

* ``clock(k)`` finishes slot ``k - 1`` (publish its estimate; before the robot can estimate,
  itself alone, so that the emulator knows the slot is done) and starts slot ``k`` (predict
  every ranging filter to ``t``). A clock that does not advance, or whose team does not hold
  this robot, is refused; a clock with another team starts the estimator afresh.
* In its own slot the robot ranges its round-robin target, applies the result (or counts the
  exchange lost) and then broadcasts its row. The query goes out one slot early, right after
  ``estimate(k - 2)`` when ``clock(k - 1)`` shows the robot owns slot ``k``; the emulator holds
  it and answers as slot ``k`` starts. A robot that has no early query for its slot (it just
  joined) sends it at ``clock(k)``, before the estimate of ``k - 1``. Either way the exchange is
  slot ``k``'s and is applied after slot ``k``'s prediction, as in the simulator.
* While the robot waits for its own slot's exchange, clocks and frames that arrive wait in
  the session, in order, and are handled once the row is out.
* The final clock (``end``) finishes the last slot; then the session stops.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from rfloc_agent.config import AgentConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.messages import Clock, Estimate, OutOfPlaceError, RangeReply, Row, RxFrame
from rfloc_agent.tdma import SLOT_S, Schedule

EARLY_QUERY_WAIT_S = 10.0
"""How much longer than the ranging timeout a query sent one slot early may wait for its slot
[s]. In lockstep the emulator may spend two deadlines (1 s each by default) on the slot before
it; a held query is answered or ended as soon as its slot starts (or the run ends), so the
bound only matters when the emulator is gone."""


# ------------------------------------------------------------------------------------ actions
# Actions are named tuples: immutable, and cheap to make several times a slot.
class SendRangeQuery(NamedTuple):
    """Send ranging query ``query`` of ``slot`` to ``target``; it may take ``timeout_s`` [s].
    Its replies go to :meth:`AgentSession.on_range_reply` and its end (or the runtime's own
    timeout, should the end never come) to :meth:`AgentSession.on_range_end`."""

    query: int
    slot: int
    target: int
    timeout_s: float


class PublishRow(NamedTuple):
    """Broadcast this robot's row (in its own slot)."""

    row: Row


class PublishEstimate(NamedTuple):
    """Publish the estimate of a slot."""

    estimate: Estimate


class Warn(NamedTuple):
    """Something the operator should read."""

    message: str


class Stop(NamedTuple):
    """The run is over: carry out the actions before this one, then stop."""


Action = SendRangeQuery | PublishRow | PublishEstimate | Warn | Stop


@dataclass
class SessionStats:
    """Counts of what the session did."""

    slots: int = 0
    estimates: int = 0
    """Estimates with team mates (not the robot alone)."""
    ranging_ok: int = 0
    ranging_lost: int = 0
    late_rows: int = 0
    """Frames received of a slot before the current one."""


@dataclass
class _Query:
    slot: int
    target: int
    reply: RangeReply | None = None
    ended: bool = False


@dataclass
class AgentSession:
    """One robot's protocol state machine.

    Parameters
    ----------
    robot_id : int
    config : AgentConfig
    seed : int
        Seed of the robot's keyed draws (the run's seed, to reproduce a simulation).
    range_timeout_s : float
        How long a ranging exchange may take once its slot has started [s]; a query sent one
        slot early may take :data:`EARLY_QUERY_WAIT_S` more.
    slot_s : float
        TDMA slot [s].

    Attributes
    ----------
    core : AgentCore or None
        The estimator of the current team, made at the first clock.
    ended : bool
        The final clock has been handled; every later event is ignored.
    emulator_present : bool
        An emulator's liveliness token is live.
    stats : SessionStats
    """

    robot_id: int
    config: AgentConfig = field(default_factory=AgentConfig)
    seed: int = 0
    range_timeout_s: float = 2.0
    slot_s: float = SLOT_S
    core: AgentCore | None = field(default=None, init=False)
    ended: bool = field(default=False, init=False)
    emulator_present: bool = field(default=False, init=False)
    stats: SessionStats = field(default_factory=SessionStats, init=False)

    def __post_init__(self) -> None:
        self._queries: dict[int, _Query] = {}
        self._next_query = 0
        self._early: int | None = None
        """The query sent one slot early, until that slot's clock."""
        self._awaiting: int | None = None
        """The own slot's query that must end before the row goes out."""
        self._backlog: deque[tuple[Clock, tuple[int, ...]] | RxFrame] = deque()
        """Clocks (with their sorted team) and frames that arrived while the row waited."""
        self._last_clock: tuple[tuple[int, ...], int] | None = None
        """Team and slot of the last clock accepted."""
        self._closing = False
        """The final clock was accepted (it may still wait in the backlog)."""
        self._emulators = 0
        """Live emulator tokens: counted, so that a stray token that comes and goes does not
        make the emulator look gone."""

    # ------------------------------------------------------------------------------- events
    def on_clock(self, clock: Clock) -> list[Action]:
        """The emulator's clock of a slot.

        Raises
        ------
        OutOfPlaceError
            If the clock's team does not hold this robot, or the clock does not advance past
            the last one of the same team; the clock changes nothing.
        """
        if self._closing:
            return []
        me = self.robot_id
        if me not in clock.team:
            raise OutOfPlaceError(f"robot {me} is not in the clock's team {list(clock.team)}")
        last = self._last_clock
        # the team, sorted (sorted only when it is not the last clock's)
        team = last[0] if last is not None and clock.team == last[0] else tuple(sorted(clock.team))
        if last is not None and team == last[0] and clock.slot <= last[1]:
            raise OutOfPlaceError(f"clock {clock.slot} does not advance ({last[1]})")
        self._last_clock = (team, clock.slot)
        self._closing = clock.end
        if self._awaiting is not None:
            self._backlog.append((clock, team))
            return []
        return self._clock(clock, team)

    def on_frame(self, frame: RxFrame) -> list[Action]:
        """A broadcast of a team mate, as received here (with the RSSI measured here)."""
        if self._awaiting is not None:
            if not self.ended:
                self._backlog.append(frame)
            return []
        core = self.core
        if core is not None and not self.ended and frame.row.src in core.index:
            if core.slot is not None and frame.row.slot < core.slot:
                self.stats.late_rows += 1
            core.on_row(frame.row, frame.rssi_dbm)
        return []

    def on_range_reply(self, query: int, reply: RangeReply) -> list[Action]:
        """A reply to ranging query ``query``; the first reply of the query's slot counts."""
        q = self._queries.get(query)
        if q is not None and not q.ended and q.reply is None and reply.slot == q.slot:
            q.reply = reply
        return []

    def on_range_end(self, query: int) -> list[Action]:
        """Ranging query ``query`` ended: answered, left without a reply (the exchange was
        lost), or timed out. Its reply, if any, is applied now if its slot is running."""
        q = self._queries.get(query)
        if q is None or q.ended:
            return []
        q.ended = True
        if self._awaiting == query:
            return self._send_row()
        if query != self._early:
            del self._queries[query]  # abandoned: its slot went by without it
        return []

    def on_emulator_seen(self) -> list[Action]:
        """An emulator's liveliness token appeared."""
        self._emulators += 1
        self.emulator_present = True
        return []

    def on_emulator_gone(self) -> list[Action]:
        """An emulator's liveliness token went away. When none is left, no query will be
        answered any more, so the outstanding ones end now (as lost, unless a reply arrived)."""
        if self._emulators == 0:
            return []
        self._emulators -= 1
        if self._emulators > 0:
            return []
        self.emulator_present = False
        actions: list[Action] = []
        if self.core is not None and not self.ended:
            actions.append(Warn("the emulator left during the run; waiting for its clock"))
        for query in sorted(self._queries):
            actions += self.on_range_end(query)
        return actions

    # ------------------------------------------------------------------------------ internals
    def _clock(self, clock: Clock, team: tuple[int, ...]) -> list[Action]:
        """Handle an accepted clock, whose team sorted is ``team`` (see the module
        docstring)."""
        me = self.robot_id
        core = self.core
        actions: list[Action] = []
        if core is not None and team != core.team:
            actions.append(Warn(f"the team changed to {list(clock.team)}: starting afresh"))
            core = self.core = None
        schedule = core.schedule if core is not None else Schedule(clock.team, self.slot_s)
        owner = not clock.end and schedule.owner(clock.slot) == me
        early, self._early = self._early, None
        mine = None
        if owner:
            target = schedule.ranging_target(clock.slot)
            q = self._queries.get(early) if early is not None else None
            if q is not None and (q.slot, q.target) == (clock.slot, target):
                mine = early
            else:
                # no query went out early (the robot just joined): send it now, so that its
                # round trip overlaps the estimate of the previous slot
                action = self._query(clock.slot, target, self.range_timeout_s)
                mine = action.query
                actions.append(action)
        if len(self._queries) > (mine is not None):
            for stale in [k for k, q in self._queries.items() if k != mine and q.ended]:
                del self._queries[stale]
        if core is not None and core.slot is not None:
            actions.append(PublishEstimate(self._estimate(core)))
        following = clock.slot + 1
        if not clock.end and schedule.owner(following) == me:
            # after estimate(k - 1), which it must not delay; in lockstep the emulator still
            # waits for this slot's row, so it holds the query until clock(k + 1)
            wait = self.range_timeout_s + EARLY_QUERY_WAIT_S
            action = self._query(following, schedule.ranging_target(following), wait)
            self._early = action.query
            actions.append(action)
        if clock.end:
            self.ended = True
            actions.append(Stop())
            return actions
        if core is None:
            core = self.core = AgentCore(me, clock.team, self.config, self.seed, self.slot_s)
        core.start_slot(clock.slot, clock.t)
        self.stats.slots += 1
        if mine is not None:
            self._awaiting = mine
            if self._queries[mine].ended:
                actions += self._send_row()
        return actions

    def _query(self, slot: int, target: int, timeout_s: float) -> SendRangeQuery:
        query = self._next_query
        self._next_query += 1
        self._queries[query] = _Query(slot, target)
        return SendRangeQuery(query, slot, target, timeout_s)

    def _estimate(self, core: AgentCore) -> Estimate:
        estimate = core.finish_slot()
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
        actions: list[Action] = [PublishRow(core.own_row())]
        while self._backlog and self._awaiting is None and not self.ended:
            event = self._backlog.popleft()
            if isinstance(event, tuple):
                actions += self._clock(*event)
            else:
                self.on_frame(event)
        return actions
