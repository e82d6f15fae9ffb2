"""The agent session: one robot's part of the team protocol as a sans-I/O state machine.

:class:`AgentSession` sits above :class:`~rfloc_agent.estimator.core.AgentCore`. It takes the
decoded events a robot meets -- a clock, a received frame, a ranging reply and the end of a
ranging query (answered, silent because the exchange was lost, or timed out), the emulator seen
or gone, another agent's token for its robot -- and returns the actions to carry out, in order:
send a ranging query, publish the row, publish the estimate, log, stop. It reads no clock and
touches no network; the Zenoh runtime (:mod:`rfloc_agent.runtime`) carries out its actions and
feeds it events, the in-memory link (:mod:`radio_emulator.evaluation.link`) does the same for
the in-process simulator, and its unit tests drive it event by event.

It is three rule sets, each a part of its own (``docs/design.md`` §2):

* :class:`~rfloc_agent.session.runs.RunFollowing`: which run the agent follows and which clocks
  it believes;
* :class:`~rfloc_agent.session.slots.SlotProtocol`: what the robot does in the slots of that
  run (a new one for each run followed);
* :class:`~rfloc_agent.session.claim.RobotClaim`: one agent per robot.

A run's first clock whose team does not hold the robot stops the session with status 2. After
the final clock of a run the session waits for the next run, or stops if it was made with
``exit_at_end``.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field

from rfloc_agent.estimator.core import AgentCore
from rfloc_agent.estimator.profiles import AgentConfig
from rfloc_agent.session.actions import Action, Log, SessionStats, Stop
from rfloc_agent.session.claim import RobotClaim
from rfloc_agent.session.runs import RunFollowing, Verdict
from rfloc_agent.session.slots import SlotProtocol
from rfloc_agent.wire.messages import (
    Clock,
    OutOfPlaceError,
    RangeReply,
    RxFrame,
    format_run,
)
from rfloc_agent.wire.tdma import SLOT_S, Schedule

BEHIND_SLOTS = 0.5
"""In realtime, a clock that waited longer than this many slots in the agent before it was
handled finds the agent behind real time: the estimate it finishes is only the tracker's
prediction (no MDS), so that the agent catches up instead of carrying a backlog of late
estimates (``docs/design.md`` §2)."""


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
        slot early may take :data:`~rfloc_agent.session.slots.EARLY_QUERY_WAIT_S` more.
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
    stopped: bool = field(default=False, init=False)
    stats: SessionStats = field(default_factory=SessionStats, init=False)

    def __post_init__(self) -> None:
        self.runs = RunFollowing(self.slot_s, self.stats)
        self.claim = RobotClaim(self.robot_id, self.session_id)
        self.slots: SlotProtocol | None = None
        """The slot protocol of the run followed (None before the first)."""
        self._query_ids = itertools.count()

    @property
    def core(self) -> AgentCore | None:
        """The estimator of the current run, made at its first slot."""
        return None if self.slots is None else self.slots.core

    @property
    def run(self) -> int | None:
        """The run followed (None before the first clock)."""
        return self.runs.run

    @property
    def lockstep(self) -> bool:
        """The pacing of the run followed (lockstep before any run)."""
        return self.runs.lockstep

    @property
    def emulator_present(self) -> bool:
        """Whether the emulator of the run followed (or, before any run, any emulator) is
        live."""
        return self.runs.emulator_present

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
            live emulator), or fails the clock sanity rules of its run
            (:mod:`rfloc_agent.session.runs`); the clock changes nothing.
        """
        if self.stopped:
            return []
        verdict, actions = self.runs.check(clock, received_s)
        if verdict is Verdict.DROPPED:
            return actions
        if verdict is Verdict.NEW:
            me = self.robot_id
            if me not in clock.team:
                self.stopped = True
                team = sorted(clock.team)
                return [
                    Stop(2, f"robot {me} is not in the team {team} of run {format_run(clock.run)}")
                ]
            actions += self.runs.follow(clock, received_s)
            self.slots = SlotProtocol(
                me,
                clock.run,
                Schedule(clock.team, self.slot_s),
                self.config,
                self.seed,
                self.range_timeout_s,
                self._query_ids,
                self.stats,
                self._end_run,
            )
        else:
            assert self.slots is not None
            waited = 0.0 if handled_s is None else handled_s - received_s
            self.slots.behind = not self.runs.lockstep and waited > BEHIND_SLOTS * self.slot_s
        return actions + self.slots.clock(clock)

    def on_frame(self, frame: RxFrame) -> list[Action]:
        """A broadcast of a team mate, as received here (with the RSSI measured here).

        Raises
        ------
        OutOfPlaceError
            If the frame is of another run than the one followed.
        """
        if self.stopped or self.slots is None:
            return []  # nothing followed yet (a late joiner before its first clock)
        if frame.run != self.runs.run:
            raise OutOfPlaceError(f"frame of run {format_run(frame.run)}, not of the run followed")
        self.slots.frame(frame)
        return []

    def on_range_reply(self, query: int, reply: RangeReply) -> list[Action]:
        """A reply to ranging query ``query``; the first reply of the query's slot counts.

        Raises
        ------
        OutOfPlaceError
            If the reply is of another run than the one followed.
        """
        if reply.run != self.runs.run:
            raise OutOfPlaceError(f"ranging reply of run {format_run(reply.run)}")
        if self.slots is not None:
            self.slots.range_reply(query, reply)
        return []

    def on_range_end(self, query: int) -> list[Action]:
        """Ranging query ``query`` ended: answered, left without a reply (the exchange was
        lost), or timed out. Its reply, if any, is applied now if its slot is running."""
        return [] if self.slots is None else self.slots.range_end(query)

    def on_emulator_seen(self, run: int) -> list[Action]:
        """The liveliness token of run ``run``'s emulator appeared."""
        self.runs.emulator_seen(run)
        return []

    def on_emulator_gone(self, run: int) -> list[Action]:
        """The liveliness token of run ``run``'s emulator went away. When the followed run
        has no emulator left, no query will be answered any more, so the outstanding ones end
        now (as lost, unless a reply arrived); a new run may then be followed."""
        if not self.runs.emulator_gone(run) or self.stopped:
            return []
        actions: list[Action] = [
            Log(
                logging.WARNING,
                f"the emulator of run {format_run(run)} left; waiting for its clock or a new run",
            )
        ]
        assert self.slots is not None
        return actions + self.slots.end_queries()

    def on_token_declared(self, now_s: float) -> list[Action]:
        """This agent's own liveliness token was declared at ``now_s`` (monotonic [s])."""
        self.claim.declared(now_s)
        return []

    def on_agent_seen(self, session_id: str, received_s: float = 0.0) -> list[Action]:
        """A liveliness token of an agent of this robot, of Zenoh session ``session_id``,
        received at ``received_s`` (monotonic [s]) (:mod:`rfloc_agent.session.claim`)."""
        if self.stopped:
            return []
        actions = self.claim.seen(session_id, received_s)
        self.stopped = self.claim.yielded
        return actions

    def on_agent_gone(self, session_id: str) -> list[Action]:
        """A liveliness token of an agent of this robot went away."""
        self.claim.gone(session_id)
        return []

    # ------------------------------------------------------------------------------ internals
    def _end_run(self, clock: Clock) -> list[Action]:
        """The run's final clock has been handled: stop, or wait for the next run."""
        run = clock.run
        self.runs.ended(run)
        if self.exit_at_end:
            self.stopped = True
            return [Stop()]
        return [
            Log(
                logging.INFO,
                f"run {format_run(run)} ended after {clock.slot} slots; waiting for the next run",
            )
        ]
