"""The emulated world of one run as a sans-I/O object: TDMA schedule, ground truth, radio
channel and the team's membership (``docs/design.md`` §5).

The medium answers the questions that the radio and the robots' motion decide, and nothing
about how messages travel:

* :meth:`Medium.start_slot` / :meth:`Medium.finish`: the clock of a slot (and the ranging
  queries held for it, now answered);
* :meth:`Medium.range_query`: what a ranging query gives -- answered (ToF and RSSI drawn by
  the channel model, or a real radio's recorded exchange: ``docs/design.md`` §5.1), lost,
  held (sent one slot early: answered as its slot starts), ended (for a slot that never
  comes), or refused (:class:`~rfloc_agent.wire.messages.OutOfPlaceError`);
* :meth:`Medium.deliveries`: who receives a broadcast row and with what RSSI;
* :meth:`Medium.truth`: the slot's ground truth;
* :meth:`Medium.agent_up` / :meth:`Medium.agent_down`: which robots have a live agent (a robot
  without one neither answers ranging nor receives frames).

The in-process simulator and the emulator process both drive it; every draw is keyed
(:class:`~radio_emulator.world.channel.Channel`), so the answers do not depend on the order of the
questions.
"""

from __future__ import annotations

import enum
from collections import Counter
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from radio_emulator.world.channel import Channel, ChannelConfig
from radio_emulator.world.ranges import RangePlayback
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import separation_m
from rfloc_agent.wire.messages import (
    Clock,
    Estimate,
    OutOfPlaceError,
    RangeReply,
    Row,
    Truth,
    format_run,
)
from rfloc_agent.wire.tdma import Schedule


class Exchange(enum.Enum):
    """What a ranging query gives."""

    ANSWERED = "answered"
    """The exchange got through: the reply holds ToF and RSSI (None: the radio has none)."""
    LOST = "lost"
    """The exchange was lost (the channel's draw, or no live agent at the target): no reply."""
    HELD = "held"
    """Sent one slot early: held, and answered (or lost) as its slot starts."""
    ENDED = "ended"
    """For a slot the run never reaches: ended without a reply, not counted as an error."""


class Ranging(NamedTuple):
    """The outcome of a ranging query (a named tuple: cheap, as several are made per slot).

    Attributes
    ----------
    exchange : Exchange
    reply : RangeReply or None
        Set when ``exchange`` is ``ANSWERED``.
    handle : object
        What the caller passed with the query (a held query's transport handle).
    """

    exchange: Exchange
    reply: RangeReply | None = None
    handle: Any = None


class Medium:
    """The emulated radio medium and motion of one run.

    Parameters
    ----------
    spec : RunSpec
        Trajectory (its ids are the team), seed, duration and slot length.
    channel_config : ChannelConfig, optional
        Channel parameters (default: the paper's).
    live : iterable of int, optional
        Robots with a live agent from the start (default: none; the simulator passes the
        whole team). :meth:`agent_up` and :meth:`agent_down` change it.
    run : int
        The run's id, carried by every message of the run (the simulator's runs are 0).
    lockstep : bool
        The run's pacing, told to the agents by the clock.

    Attributes
    ----------
    schedule : Schedule
    team : tuple of int
        Ascending robot ids.
    slots : int
        Slots of the run.
    truth_m : ndarray of shape (slots, n, 2)
        World-frame truth of every slot [m], robots in the trajectory's order.
    slot : int
        The slot started last: -1 before the first clock.
    ended : bool
        Whether the final clock has been given.
    live : set of int
        Robots with a live agent.
    playback : RangePlayback or None
        The recorded exchanges this run's ranging queries take (``spec.ranges``), or None for
        the channel model.
    """

    def __init__(
        self,
        spec: RunSpec,
        channel_config: ChannelConfig | None = None,
        live: Iterable[int] | None = None,
        run: int = 0,
        lockstep: bool = True,
    ) -> None:
        self.spec = spec
        self.run = run
        self.lockstep = lockstep
        self.ids = tuple(spec.trajectory.ids)
        self.schedule = Schedule(self.ids, spec.slot_s)
        self.team = self.schedule.team
        self.slots = spec.slots
        self.channel = Channel(channel_config, seed=spec.seed)
        self.truth_m: NDArray[np.float64] = spec.trajectory.at_slots(self.slots, spec.slot_s)
        self.playback = (
            None if spec.ranges is None else RangePlayback(spec.ranges, spec.range_tolerance_s)
        )
        self._t0_s = float(spec.trajectory.t_s[0])
        """The time of slot 0 on the trajectory's (and the recorded ranges') time base [s]."""
        self.index = {rid: k for k, rid in enumerate(self.ids)}
        self.slot = -1
        self.ended = False
        self.live: set[int] = set()
        self._tokens: Counter[int] = Counter()
        for rid in live or ():
            self.agent_up(rid)
        self._held: list[tuple[int, int, int, Any]] = []
        self._queried: dict[int, int] = {}
        """The slot of each robot's latest ranging query: one exchange per slot."""

    # ----------------------------------------------------------------------------- the clock
    def start_slot(self, slot: int) -> tuple[Clock, list[Ranging]]:
        """Start ``slot``: its clock, and the outcome of every held ranging query (those for
        this slot answered or lost, any other ended), to be sent after the clock."""
        if not self.slot < slot < self.slots or self.ended:
            raise ValueError(f"slot {slot} cannot start after slot {self.slot}")
        self.slot = slot
        return self._clock(slot), self._release(slot)

    def finish(self) -> tuple[Clock, list[Ranging]]:
        """End the run: the final clock (``end``), which finishes the last slot, and every
        held query ended."""
        self.ended = True
        return self._clock(self.slots, end=True), self._release(None)

    def release_all(self) -> list[Ranging]:
        """Every held query, ended (the run stops)."""
        return self._release(None)

    def truth(self, slot: int) -> Truth:
        """The world-frame truth of ``slot``."""
        return Truth(
            slot, self.schedule.slot_time(slot), self.ids, self.truth_m[slot], run=self.run
        )

    # ------------------------------------------------------------------------------- ranging
    def range_query(
        self, src: int, dst: int, slot: int, handle: Any = None, run: int | None = None
    ) -> Ranging:
        """What robot ``src``'s ranging query of ``dst`` for ``slot`` (of run ``run``, default
        this one) gives.

        A query for the current slot is answered or lost now; one for the next slot (the
        agents send theirs one slot early, ``docs/design.md`` §2) is held with ``handle``
        until that slot starts, or ended if the run never reaches it.

        Whom the owner ranges is its ranging schedule's choice (round robin, or the link that
        most needs it: :data:`rfloc_agent.wire.tdma.RANGING_SCHEDULES`); the medium, like a radio,
        answers any team mate, but only one exchange per slot.

        Raises
        ------
        OutOfPlaceError
            If the query is of another run, ``src`` does not own ``slot``, ``slot`` is neither
            the current nor the next one, ``dst`` is not a team mate of ``src``, or ``src``
            has already sent a query for ``slot``.
        """
        if run is not None:
            self.check_run(run, "ranging query", src)
        early = slot == self.slot + 1
        if (slot != self.slot and not early) or self.schedule.owner(slot) != src:
            raise OutOfPlaceError(f"robot {src} may not range in slot {slot}")
        if dst == src or dst not in self.index:
            raise OutOfPlaceError(f"robot {src} ranges {dst}, not a team mate")
        if early and (slot >= self.slots or self.ended):
            return Ranging(Exchange.ENDED, handle=handle)
        if slot <= self._queried.get(src, -1):
            raise OutOfPlaceError(f"robot {src} ranges a second time in slot {slot}")
        self._queried[src] = slot
        if not early:
            return self._exchange(slot, src, dst, handle)
        self._held.append((slot, src, dst, handle))
        return Ranging(Exchange.HELD, handle=handle)

    def exchange(self, slot: int, src: int, dst: int) -> RangeReply | None:
        """The ranging exchange of ``src`` with ``dst`` in ``slot``, or None when it is lost or
        ``dst`` has no live agent (no radio to answer).

        Drawn by the channel (Eq. 18-20), or, with measured ranges, the pair's recorded
        exchange nearest to the slot's time within the tolerance, each used once
        (:meth:`RangePlayback.take`; none: lost)."""
        if dst not in self.live:
            return None
        if self.playback is not None:
            t = self._t0_s + slot * self.spec.slot_s
            taken = self.playback.take(src, dst, t)
            if taken is None:
                return None
            return RangeReply(slot, src, dst, taken[0], taken[1], run=self.run)
        d = separation_m(self.truth_m[slot], self.index[src], self.index[dst])
        result = self.channel.ranging(slot, src, dst, d)
        return None if result is None else RangeReply(slot, src, dst, *result, run=self.run)

    # ------------------------------------------------------------------------------ broadcast
    def check_row(self, src: int, row: Row) -> bool:
        """Check a row that robot ``src`` broadcast; returns whether it is of the current
        slot (False: a row of an earlier slot, late).

        Raises
        ------
        OutOfPlaceError
            For a row of another run, a robot outside the run, a slot not begun, or a robot
            that does not own the row's slot.
        """
        self.check_run(row.run, "row", src)
        if src not in self.index or row.slot > self.slot or row.slot < 0:
            raise OutOfPlaceError(f"row of robot {src} for slot {row.slot} out of place")
        if self.schedule.owner(row.slot) != src:
            raise OutOfPlaceError(f"robot {src} does not own slot {row.slot}")
        return row.slot == self.slot

    def deliveries(self, row: Row) -> list[tuple[int, float | None]]:
        """Who receives the broadcast ``row`` and with what RSSI: ``(robot, rssi_dbm)`` for
        every other robot with a live agent whose frame gets through, in team order; the
        geometry and draws are those of the row's slot. With measured ranges the frames
        travel as the channel decides but carry no RSSI (None): the recording has none of
        them, and the model's would not be the real radio's."""
        p = self.truth_m[row.slot]
        src = self.index[row.src]
        out = []
        for rid in self.team:
            if rid == row.src or rid not in self.live:
                continue
            rssi = self.channel.broadcast(
                row.slot, row.src, rid, separation_m(p, src, self.index[rid])
            )
            if rssi is not None:
                out.append((rid, rssi if self.playback is None else None))
        return out

    def check_estimate(self, estimate: Estimate) -> None:
        """Check that ``estimate`` may be of this run now: of this run, and of a slot that has
        finished (``estimate(k)`` follows ``clock(k + 1)``; after the final clock, the last
        slot's).

        Raises
        ------
        OutOfPlaceError
        """
        self.check_run(estimate.run, "estimate", estimate.src)
        finished = self.slot if self.ended else self.slot - 1
        if estimate.slot > finished:
            raise OutOfPlaceError(
                f"estimate of robot {estimate.src} for slot {estimate.slot}, which has not finished"
            )

    def check_run(self, run: int, what: str, src: int) -> None:
        """Raise :class:`~rfloc_agent.wire.messages.OutOfPlaceError` unless ``run``, the run of
        robot ``src``'s message ``what`` ("row", "estimate", ...), is this run."""
        if run != self.run:
            raise OutOfPlaceError(
                f"{what} of robot {src} is of run {format_run(run)}, not of this run "
                f"({format_run(self.run)})"
            )

    # ----------------------------------------------------------------------------- the team
    def agent_up(self, rid: int) -> bool:
        """An agent of robot ``rid`` appeared; returns whether the robot just joined.

        Agents are counted, not flagged: a restarted agent can appear before the old one is
        known to be gone (the transport notices a lost link only at its lease's end).

        Raises
        ------
        OutOfPlaceError
            If ``rid`` is not in the team.
        """
        self._check_member(rid)
        self._tokens[rid] += 1
        joined = rid not in self.live
        self.live.add(rid)
        return joined

    def agent_down(self, rid: int) -> bool:
        """An agent of robot ``rid`` went away; returns whether the robot has none left."""
        self._check_member(rid)
        self._tokens[rid] = max(self._tokens[rid] - 1, 0)
        if self._tokens[rid] == 0 and rid in self.live:
            self.live.discard(rid)
            return True
        return False

    # ------------------------------------------------------------------------------ internals
    def _check_member(self, rid: int) -> None:
        if rid not in self.index:
            raise OutOfPlaceError(f"robot {rid} is not in the team {self.team}")

    def _clock(self, slot: int, end: bool = False) -> Clock:
        s = self.schedule
        return Clock(
            slot,
            s.slot_time(slot),
            s.owner(slot),
            self.team,
            end,
            slots=self.slots,
            lockstep=self.lockstep,
            run=self.run,
        )

    def _exchange(self, slot: int, src: int, dst: int, handle: Any) -> Ranging:
        reply = self.exchange(slot, src, dst)
        if reply is None:
            return Ranging(Exchange.LOST, handle=handle)
        return Ranging(Exchange.ANSWERED, reply, handle)

    def _release(self, slot: int | None) -> list[Ranging]:
        held, self._held = self._held, []
        return [
            self._exchange(s, src, dst, handle)
            if s == slot
            else Ranging(Exchange.ENDED, handle=handle)
            for s, src, dst, handle in held
        ]
