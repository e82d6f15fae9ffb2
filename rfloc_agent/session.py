"""The agent session: one robot's part of the team protocol as a sans-I/O state machine.

:class:`AgentSession` sits above :class:`~rfloc_agent.estimator.core.AgentCore`. It takes the
decoded
events a robot meets -- a clock, a received frame, a ranging reply and the end of a ranging
query (answered, silent because the exchange was lost, or timed out), the emulator seen or
gone -- and returns the actions to carry out, in order: send a ranging query, publish the
row, publish the estimate, warn, stop. It reads no clock and touches no network; the Zenoh
runtime (:mod:`rfloc_agent.runtime`) carries out its actions and feeds it events, and its unit
tests drive it event by event.

The rules (``docs/design.md`` §2):

* **Runs.** Every message carries its run's id. The session follows the run of an emulator
  whose liveliness token is live: the first clock of such a run starts the estimator afresh.
  A clock of another run is dropped while the followed run's emulator lives (and an error
  says once that two emulators publish on the team); once that emulator is gone, or its run
  has ended, the next run with a live emulator is followed. Frames and ranging replies of
  another run are dropped. A run's first clock whose team does not hold the robot stops the
  session with status 2.
* **Clock sanity within a run.** A clock must advance: in lockstep by exactly one slot; in
  realtime by at most what the wall time elapsed since the last accepted clock allows (one
  slot, plus one per ``slot_s`` elapsed; such a gap, after a stall, is logged). Its team,
  length and pacing must be the run's, and its emulator must be live. A clock further ahead
  is dropped, not adopted -- except the first after the run's emulator has come back (this
  agent's link to it broke, and the clocks meanwhile went to nobody).
* ``clock(k)`` finishes slot ``k - 1`` (publish its estimate; before the robot can estimate,
  itself alone, so that the emulator knows the slot is done) and starts slot ``k`` (predict
  every ranging filter to ``t``). In realtime, a clock that waited more than
  :data:`BEHIND_SLOTS` in the agent (the agent is behind real time) finishes its slot with the
  tracker's prediction only, without the MDS, so that the agent catches up.
* In its own slot the robot ranges its target, applies the result (or counts the exchange lost)
  and then broadcasts its row. The target is the core's choice when the query is sent
  (:meth:`AgentCore.ranging_target`); without a core yet, the round-robin target. The query
  goes out one slot early, right after ``estimate(k - 2)`` when ``clock(k - 1)`` shows the
  robot owns slot ``k``; the emulator holds it and answers as slot ``k`` starts. A robot that
  has no early query for its slot (it just joined) sends it at ``clock(k)``, before the
  estimate of ``k - 1``. Either way the exchange is slot ``k``'s and is applied after slot
  ``k``'s prediction, as in the simulator.
* While the robot waits for its own slot's exchange, clocks and frames that arrive wait in
  the session, in order, and are handled once the row is out.
* The final clock (``end``) finishes the run's last slot. Then the session waits for the next
  run, or stops if it was made with ``exit_at_end``.
* **One agent per robot.** An agent that finds another session's token for its robot at start
  does not start (the runtime's check). A token that appears later is logged as an error;
  only when it appears within :data:`CLAIM_WINDOW_S` of this agent's own (two agents started
  at once) does the one with the larger session id yield (status 2).
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import NamedTuple

from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.wire.messages import (
    Clock,
    Estimate,
    OutOfPlaceError,
    RangeReply,
    Row,
    RxFrame,
    format_run,
)
from rfloc_agent.wire.tdma import SLOT_S, Schedule

EARLY_QUERY_WAIT_S = 10.0
"""How much longer than the ranging timeout a query sent one slot early may wait for its slot
[s]. In lockstep the emulator may spend two deadlines (1 s each by default) on the slot before
it; a held query is answered or ended as soon as its slot starts (or the run ends), so the
bound only matters when the emulator is gone."""

BEHIND_SLOTS = 0.5
"""In realtime, a clock that waited longer than this many slots in the agent before it was
handled finds the agent behind real time: the estimate it finishes is only the tracker's
prediction (no MDS), so that the agent catches up instead of carrying a backlog of late
estimates (``docs/design.md`` §2)."""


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
    """Broadcast this robot's row (in its own slot), as a message of run ``run``."""

    row: Row
    run: int


class PublishEstimate(NamedTuple):
    """Publish the estimate of a slot, as a message of run ``run``."""

    estimate: Estimate
    run: int


class Log(NamedTuple):
    """Something the operator should read, at ``level`` (a :mod:`logging` level)."""

    level: int
    message: str


class Stop(NamedTuple):
    """Carry out the actions before this one, then stop with exit status ``status`` (0: the
    run is over; 2: this agent must not run, ``message`` says why)."""

    status: int = 0
    message: str = ""


Action = SendRangeQuery | PublishRow | PublishEstimate | Log | Stop


@dataclass
class SessionStats:
    """Counts of what the session did (over every run it took part in)."""

    runs: int = 0
    """Runs followed."""
    slots: int = 0
    estimates: int = 0
    """Estimates with team mates (not the robot alone)."""
    ranging_ok: int = 0
    ranging_lost: int = 0
    late_rows: int = 0
    """Frames received of a slot before the current one."""
    clock_gaps: int = 0
    """Clocks accepted more than one slot after the last one (realtime, after a stall)."""
    foreign_clocks: int = 0
    """Clocks of a second live emulator's run, dropped."""
    predicted_only: int = 0
    """Estimates only predicted because the agent was behind real time (:data:`BEHIND_SLOTS`)."""


@dataclass
class _Query:
    slot: int
    target: int
    reply: RangeReply | None = None
    ended: bool = False


CLAIM_WINDOW_S = 2.0
"""Two agents of one robot whose tokens appear within this time of each other started at
once, neither seeing the other [s]; the one with the larger session id yields."""

ENDED_RUNS_KEPT = 64
"""How many ended runs the session remembers, to drop their stray clocks."""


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
    exit_at_end : bool
        Stop after the first run's final clock (the launcher, the tests) instead of waiting
        for the next run (a robot computer).
    session_id : str
        This agent's Zenoh session id (hex), to tell its own liveliness token from another
        agent's claiming the same robot.

    Attributes
    ----------
    core : AgentCore or None
        The estimator of the current run, made at the run's first clock.
    run : int or None
        The run followed (None before the first clock).
    stopped : bool
        The session has stopped; every later event is ignored.
    stats : SessionStats
    """

    robot_id: int
    config: AgentConfig = field(default_factory=AgentConfig)
    seed: int = 0
    range_timeout_s: float = 2.0
    slot_s: float = SLOT_S
    exit_at_end: bool = False
    session_id: str = ""
    core: AgentCore | None = field(default=None, init=False)
    run: int | None = field(default=None, init=False)
    stopped: bool = field(default=False, init=False)
    stats: SessionStats = field(default_factory=SessionStats, init=False)

    def __post_init__(self) -> None:
        self._next_query = 0
        self._emulators: Counter[int] = Counter()
        """Live emulator tokens per run: counted, so that a stray token that comes and goes
        does not make an emulator look gone."""
        self._ended_runs: deque[int] = deque(maxlen=ENDED_RUNS_KEPT)
        self._reported: deque[tuple[int, int]] = deque(maxlen=ENDED_RUNS_KEPT)
        """Pairs of runs already reported as two emulators on the team (the latest ones: a
        forger of many runs makes it report again, not grow)."""
        self._rivals: set[str] = set()
        self._declared_s: float | None = None
        """When this agent's own token was declared (monotonic [s])."""
        self._reset(None)

    @property
    def lockstep(self) -> bool:
        """The pacing of the run followed (lockstep before any run)."""
        return self._lockstep

    @property
    def emulator_present(self) -> bool:
        """Whether the emulator of the run followed (or, before any run, any emulator) is
        live."""
        if self.run is None:
            return any(self._emulators.values())
        return self._emulators[self.run] > 0

    # ------------------------------------------------------------------------------- events
    def on_clock(
        self, clock: Clock, received_s: float = 0.0, handled_s: float | None = None
    ) -> list[Action]:
        """The emulator's clock of a slot, received at ``received_s`` and handed to the session
        at ``handled_s`` (monotonic times [s]; None: at once). In realtime, a clock that waited
        more than :data:`BEHIND_SLOTS` finishes its slot with a predicted estimate only.

        Raises
        ------
        OutOfPlaceError
            If the clock is of a run that is not followed and cannot be (ended, or without a
            live emulator), or fails the clock sanity rules of its run (module docstring);
            the clock changes nothing.
        """
        if self.stopped:
            return []
        if clock.run != self.run:
            return self._other_run(clock, received_s)
        if self._closing:
            raise OutOfPlaceError(
                f"clock {clock.slot} of run {format_run(clock.run)} after its end"
            )
        last_slot, last_received = self._last
        assert self._schedule is not None
        team = self._schedule.team
        if clock.team != team and tuple(sorted(clock.team)) != team:
            raise OutOfPlaceError(
                f"clock {clock.slot}: the team of run {format_run(clock.run)} is {list(team)}, "
                f"not {list(clock.team)}"
            )
        if clock.slots != self._slots or clock.lockstep != self._lockstep:
            raise OutOfPlaceError(
                f"clock {clock.slot}: run {format_run(clock.run)} has {self._slots} slots "
                f"{'in lockstep' if self._lockstep else 'in realtime'}, not {clock.slots} "
                f"{'in lockstep' if clock.lockstep else 'in realtime'}"
            )
        if self._emulators[clock.run] == 0:
            raise OutOfPlaceError(
                f"clock {clock.slot} of run {format_run(clock.run)}, whose emulator is not live"
            )
        ahead = clock.slot - last_slot
        if ahead <= 0:
            raise OutOfPlaceError(f"clock {clock.slot} does not advance ({last_slot})")
        actions: list[Action] = []
        if ahead > 1:
            elapsed = received_s - last_received
            # after a reconnection (resync) any gap is fine: the clocks meanwhile went to nobody
            if not self._resync and (
                self._lockstep or ahead > 1 + int(elapsed / self.slot_s + 0.5)
            ):
                raise OutOfPlaceError(
                    f"clock {clock.slot} is {ahead} slots ahead of clock {last_slot}, "
                    f"received {elapsed:.3f} s after it"
                )
            self.stats.clock_gaps += 1
            actions.append(
                Log(logging.WARNING, f"clock gap: {ahead - 1} slot(s) after {last_slot} missed")
            )
        self._resync = False  # only now: a refused clock changes nothing
        waited = 0.0 if handled_s is None else handled_s - received_s
        self._behind = not self._lockstep and waited > BEHIND_SLOTS * self.slot_s
        return actions + self._accept(clock, received_s)

    def on_frame(self, frame: RxFrame) -> list[Action]:
        """A broadcast of a team mate, as received here (with the RSSI measured here).

        Raises
        ------
        OutOfPlaceError
            If the frame is of another run than the one followed.
        """
        if self.stopped or self.run is None:
            return []  # nothing followed yet (a late joiner before its first clock)
        if frame.run != self.run:
            raise OutOfPlaceError(f"frame of run {format_run(frame.run)}, not of the run followed")
        if self._awaiting is not None:
            self._backlog.append(frame)
            return []
        core = self.core
        if core is not None and frame.row.src in core.index:
            if core.slot is not None and frame.row.slot < core.slot:
                self.stats.late_rows += 1
            core.on_row(frame.row, frame.rssi_dbm)
        return []

    def on_range_reply(self, query: int, reply: RangeReply) -> list[Action]:
        """A reply to ranging query ``query``; the first reply of the query's slot counts.

        Raises
        ------
        OutOfPlaceError
            If the reply is of another run than the one followed.
        """
        if reply.run != self.run:
            raise OutOfPlaceError(f"ranging reply of run {format_run(reply.run)}")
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

    def on_emulator_seen(self, run: int) -> list[Action]:
        """The liveliness token of run ``run``'s emulator appeared."""
        self._emulators[run] += 1
        return []

    def on_emulator_gone(self, run: int) -> list[Action]:
        """The liveliness token of run ``run``'s emulator went away. When the followed run
        has no emulator left, no query will be answered any more, so the outstanding ones end
        now (as lost, unless a reply arrived); a new run may then be followed."""
        if self._emulators[run] == 0:
            return []
        self._emulators[run] -= 1
        if self._emulators[run] > 0:
            return []
        del self._emulators[run]
        if run != self.run or self.stopped or self._closing:
            return []
        actions: list[Action] = [
            Log(
                logging.WARNING,
                f"the emulator of run {format_run(run)} left; waiting for its clock or a new run",
            )
        ]
        self._resync = True
        for query in sorted(self._queries):
            actions += self.on_range_end(query)
        return actions

    def on_token_declared(self, now_s: float) -> list[Action]:
        """This agent's own liveliness token was declared at ``now_s`` (monotonic [s])."""
        self._declared_s = now_s
        return []

    def on_agent_seen(self, session_id: str, received_s: float = 0.0) -> list[Action]:
        """A liveliness token of an agent of this robot, of Zenoh session ``session_id``,
        received at ``received_s`` (monotonic [s]).

        The agent that was there first keeps running (a newcomer finds its token at start
        and refuses to start). Only two agents that started within :data:`CLAIM_WINDOW_S` of
        each other -- neither could see the other at start -- settle it by session id, the
        larger yielding: so a token forged later can make no running agent stop.
        """
        if session_id == self.session_id or session_id in self._rivals or self.stopped:
            return []
        self._rivals.add(session_id)
        me = self.robot_id
        declared = self._declared_s
        race = declared is not None and received_s - declared <= CLAIM_WINDOW_S
        if race and _session_order(self.session_id) > _session_order(session_id):
            self.stopped = True
            return [
                Stop(
                    2,
                    f"another agent claims robot {me} (session {session_id}); this one "
                    f"(session {self.session_id}) yields",
                )
            ]
        return [
            Log(
                logging.ERROR,
                f"another agent claims robot {me} (session {session_id}); it should yield to "
                f"this one (session {self.session_id})",
            )
        ]

    def on_agent_gone(self, session_id: str) -> list[Action]:
        """A liveliness token of an agent of this robot went away."""
        self._rivals.discard(session_id)
        return []

    # ------------------------------------------------------------------------------ internals
    def _reset(self, run: int | None) -> None:
        """Forget everything of the run followed so far; follow ``run``."""
        self.run = run
        self.core = None
        self._queries: dict[int, _Query] = {}
        self._early: int | None = None
        """The query sent one slot early, until that slot's clock."""
        self._awaiting: int | None = None
        """The own slot's query that must end before the row goes out."""
        self._backlog: deque[Clock | RxFrame] = deque()
        """Clocks and frames that arrived while the row waited."""
        self._last: tuple[int, float] = (-1, 0.0)
        """Slot and reception time of the last clock accepted."""
        self._schedule: Schedule | None = None
        """The run's TDMA schedule (its team, sorted)."""
        self._slots = 0
        self._lockstep = True
        self._closing = False
        """The run's final clock was accepted (it may still wait in the backlog)."""
        self._resync = False
        """The run's emulator was gone (this agent's link to it broke): its next clock may
        be any number of slots ahead."""
        self._behind = False
        """The last clock accepted found the agent behind real time (:data:`BEHIND_SLOTS`)."""

    def _other_run(self, clock: Clock, received_s: float) -> list[Action]:
        """A clock of a run that is not the one followed: follow it if it may be."""
        run, current = clock.run, self.run
        if run in self._ended_runs:
            raise OutOfPlaceError(f"clock {clock.slot} of run {format_run(run)}, which has ended")
        if self._emulators[run] == 0:
            raise OutOfPlaceError(
                f"clock {clock.slot} of run {format_run(run)}, whose emulator is not live"
            )
        actions: list[Action] = []
        if current is not None and not self._closing:
            if self._emulators[current] > 0:
                self.stats.foreign_clocks += 1
                if (current, run) in self._reported:
                    raise OutOfPlaceError(
                        f"clock of run {format_run(run)} while run {format_run(current)} goes on"
                    )
                self._reported.append((current, run))
                return [
                    Log(
                        logging.ERROR,
                        f"two emulators publish on the team: run {format_run(current)} "
                        f"(followed) and run {format_run(run)}, whose clocks are dropped",
                    )
                ]
            actions.append(
                Log(
                    logging.WARNING,
                    f"run {format_run(current)} is over (its emulator left); following run "
                    f"{format_run(run)}",
                )
            )
        if current is not None and current not in self._ended_runs:
            self._ended_runs.append(current)
        me = self.robot_id
        if me not in clock.team:
            self.stopped = True
            team = sorted(clock.team)
            return [Stop(2, f"robot {me} is not in the team {team} of run {format_run(run)}")]
        self._reset(run)
        self._schedule = Schedule(clock.team, self.slot_s)
        self._slots = clock.slots
        self._lockstep = clock.lockstep
        self.stats.runs += 1
        pacing = "lockstep" if clock.lockstep else "realtime"
        actions.append(
            Log(logging.INFO, f"following run {format_run(run)} ({pacing}) from slot {clock.slot}")
        )
        return actions + self._accept(clock, received_s)

    def _accept(self, clock: Clock, received_s: float) -> list[Action]:
        """A clock of the run followed that passed the checks."""
        self._last = (clock.slot, received_s)
        self._closing = clock.end
        if self._awaiting is not None:
            self._backlog.append(clock)
            return []
        return self._clock(clock)

    def _clock(self, clock: Clock) -> list[Action]:
        """Handle an accepted clock (see the module docstring)."""
        me = self.robot_id
        run = self.run
        assert run is not None and self._schedule is not None
        schedule = self._schedule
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
                target = self._target(clock.slot)
                action = self._query(clock.slot, target, self.range_timeout_s)
                mine = action.query
                actions.append(action)
        if len(self._queries) > (mine is not None):
            for stale in [k for k, q in self._queries.items() if k != mine and q.ended]:
                del self._queries[stale]
        core = self.core
        if core is not None and core.slot is not None:
            actions.append(PublishEstimate(self._estimate(core), run))
        following = clock.slot + 1
        if not clock.end and schedule.owner(following) == me:
            # after estimate(k - 1), which it must not delay; in lockstep the emulator still
            # waits for this slot's row, so it holds the query until clock(k + 1)
            wait = self.range_timeout_s + EARLY_QUERY_WAIT_S
            action = self._query(following, self._target(following), wait)
            self._early = action.query
            actions.append(action)
        if clock.end:
            return actions + self._end_run(clock)
        if core is None:
            core = self.core = AgentCore(me, schedule.team, self.config, self.seed, self.slot_s)
        core.start_slot(clock.slot, clock.t)
        self.stats.slots += 1
        if mine is not None:
            self._awaiting = mine
            if self._queries[mine].ended:
                actions += self._send_row()
        return actions

    def _end_run(self, clock: Clock) -> list[Action]:
        """The run's final clock has been handled: stop, or wait for the next run."""
        run = self.run
        assert run is not None
        self._ended_runs.append(run)
        self.core = None
        if self.exit_at_end:
            self.stopped = True
            return [Stop()]
        return [
            Log(
                logging.INFO,
                f"run {format_run(run)} ended after {clock.slot} slots; waiting for the next run",
            )
        ]

    def _target(self, slot: int) -> int:
        """Whom this robot ranges in its slot ``slot``: the core's choice from its state now
        (the last slot it finished), or round robin before the run's first slot here."""
        core = self.core
        target = None if core is None else core.ranging_target(slot)
        if target is None:
            assert self._schedule is not None
            target = self._schedule.ranging_target(slot)
        return target

    def _query(self, slot: int, target: int, timeout_s: float) -> SendRangeQuery:
        query = self._next_query
        self._next_query += 1
        self._queries[query] = _Query(slot, target)
        return SendRangeQuery(query, slot, target, timeout_s)

    def _estimate(self, core: AgentCore) -> Estimate:
        measure = not self._behind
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
        assert core is not None and query is not None and self.run is not None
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
                self.on_frame(event)
        return actions


def _session_order(session_id: str) -> int:
    """A Zenoh session id (hex) as a number, to order two agents of one robot."""
    try:
        return int(session_id, 16)
    except ValueError:
        return -1
