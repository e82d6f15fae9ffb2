"""Which run an agent follows, and which clocks it believes (``docs/design.md`` §2.1), sans I/O.

* **Runs.** Every message carries its run's id. The agent follows the run of an emulator whose
  liveliness token is live. A clock of another run is dropped while the followed run's
  emulator lives (and an error says once that two emulators publish on the team); once that
  emulator is gone, or its run has ended, the next run with a live emulator is followed.
* **Clock sanity within a run.** A clock must advance: in lockstep by exactly one slot; in
  realtime by at most what the wall time elapsed since the last accepted clock allows (one
  slot, plus one per ``slot_s`` elapsed; such a gap, after a stall, is logged). Its team,
  length and pacing must be the run's, and its emulator must be live. A clock further ahead is
  dropped, not adopted -- except the first after the run's emulator has come back (this
  agent's link to it broke, and the clocks meanwhile went to nobody).
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field
from enum import Enum

from rfloc_agent.session.actions import Action, Log, SessionStats
from rfloc_agent.wire.messages import Clock, OutOfPlaceError, format_run
from rfloc_agent.wire.tdma import SLOT_S

ENDED_RUNS_KEPT = 64
"""How many ended runs are remembered, to drop their stray clocks."""


class Verdict(Enum):
    """What :meth:`RunFollowing.check` makes of a clock."""

    SAME = "same"
    """A clock of the run followed, accepted."""
    NEW = "new"
    """The first clock of a run that may now be followed (:meth:`RunFollowing.follow`)."""
    DROPPED = "dropped"
    """A clock of a second live emulator's run, dropped (its actions say so, once)."""


@dataclass
class RunFollowing:
    """The run followed, the live emulators' runs, and the rules a clock must pass.

    Parameters
    ----------
    slot_s : float
        TDMA slot [s].
    stats : SessionStats
        Counts ``runs``, ``clock_gaps`` and ``foreign_clocks`` here.

    Attributes
    ----------
    run : int or None
        The run followed (None before the first clock).
    lockstep : bool
        The pacing of the run followed (lockstep before any run).
    team : tuple of int
        The run's team, sorted.
    closing : bool
        The run's final clock was accepted.
    """

    slot_s: float = SLOT_S
    stats: SessionStats = field(default_factory=SessionStats)
    run: int | None = field(default=None, init=False)
    lockstep: bool = field(default=True, init=False)
    team: tuple[int, ...] = field(default=(), init=False)
    closing: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self._emulators: Counter[int] = Counter()
        """Live emulator tokens per run: counted, so that a stray token that comes and goes
        does not make an emulator look gone."""
        self._ended: deque[int] = deque(maxlen=ENDED_RUNS_KEPT)
        self._reported: deque[tuple[int, int]] = deque(maxlen=ENDED_RUNS_KEPT)
        """Pairs of runs already reported as two emulators on the team (the latest ones: a
        forger of many runs makes it report again, not grow)."""
        self._slots = 0
        self._last: tuple[int, float] = (-1, 0.0)
        """Slot and reception time of the last clock accepted."""
        self._resync = False
        """The run's emulator was gone (this agent's link to it broke): its next clock may
        be any number of slots ahead."""

    @property
    def emulator_present(self) -> bool:
        """Whether the emulator of the run followed (or, before any run, any emulator) is
        live."""
        if self.run is None:
            return any(self._emulators.values())
        return self._emulators[self.run] > 0

    def emulator_seen(self, run: int) -> None:
        """The liveliness token of run ``run``'s emulator appeared."""
        self._emulators[run] += 1

    def emulator_gone(self, run: int) -> bool:
        """The liveliness token of run ``run``'s emulator went away; True when that leaves the
        run followed (not yet closing) without an emulator: its next clock may then be any
        number of slots ahead."""
        if self._emulators[run] == 0:
            return False
        self._emulators[run] -= 1
        if self._emulators[run] > 0:
            return False
        del self._emulators[run]
        if run != self.run or self.closing:
            return False
        self._resync = True
        return True

    def check(self, clock: Clock, received_s: float) -> tuple[Verdict, list[Action]]:
        """Judge ``clock``, received at ``received_s`` (monotonic [s]); a clock of the run
        followed that passes is accepted here.

        Raises
        ------
        OutOfPlaceError
            If the clock is of a run that cannot be followed (ended, or without a live
            emulator), or fails the rules of its run; the clock changes nothing.
        """
        if clock.run != self.run:
            return self._other_run(clock)
        if self.closing:
            raise OutOfPlaceError(
                f"clock {clock.slot} of run {format_run(clock.run)} after its end"
            )
        last_slot, last_received = self._last
        team = self.team
        if clock.team != team and tuple(sorted(clock.team)) != team:
            raise OutOfPlaceError(
                f"clock {clock.slot}: the team of run {format_run(clock.run)} is {list(team)}, "
                f"not {list(clock.team)}"
            )
        if clock.slots != self._slots or clock.lockstep != self.lockstep:
            raise OutOfPlaceError(
                f"clock {clock.slot}: run {format_run(clock.run)} has {self._slots} slots "
                f"{'in lockstep' if self.lockstep else 'in realtime'}, not {clock.slots} "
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
            if not self._resync and (self.lockstep or ahead > 1 + int(elapsed / self.slot_s + 0.5)):
                raise OutOfPlaceError(
                    f"clock {clock.slot} is {ahead} slots ahead of clock {last_slot}, "
                    f"received {elapsed:.3f} s after it"
                )
            self.stats.clock_gaps += 1
            actions.append(
                Log(logging.WARNING, f"clock gap: {ahead - 1} slot(s) after {last_slot} missed")
            )
        self._resync = False  # only now: a refused clock changes nothing
        self._accept(clock, received_s)
        return Verdict.SAME, actions

    def follow(self, clock: Clock, received_s: float) -> list[Action]:
        """Follow the run of ``clock``, judged :attr:`Verdict.NEW`, from this clock on."""
        current = self.run
        if current is not None and current not in self._ended:
            self._ended.append(current)
        self.run = clock.run
        self.team = tuple(sorted(clock.team))
        self._slots = clock.slots
        self.lockstep = clock.lockstep
        self._resync = False
        self.stats.runs += 1
        self._accept(clock, received_s)
        pacing = "lockstep" if clock.lockstep else "realtime"
        return [
            Log(
                logging.INFO,
                f"following run {format_run(clock.run)} ({pacing}) from slot {clock.slot}",
            )
        ]

    def ended(self, run: int) -> None:
        """Run ``run``'s final clock has been handled: its stray clocks are dropped."""
        self._ended.append(run)

    def _accept(self, clock: Clock, received_s: float) -> None:
        self._last = (clock.slot, received_s)
        self.closing = clock.end

    def _other_run(self, clock: Clock) -> tuple[Verdict, list[Action]]:
        """A clock of a run that is not the one followed: may it be followed?"""
        run, current = clock.run, self.run
        if run in self._ended:
            raise OutOfPlaceError(f"clock {clock.slot} of run {format_run(run)}, which has ended")
        if self._emulators[run] == 0:
            raise OutOfPlaceError(
                f"clock {clock.slot} of run {format_run(run)}, whose emulator is not live"
            )
        if current is None or self.closing:
            return Verdict.NEW, []
        if self._emulators[current] > 0:
            self.stats.foreign_clocks += 1
            if (current, run) in self._reported:
                raise OutOfPlaceError(
                    f"clock of run {format_run(run)} while run {format_run(current)} goes on"
                )
            self._reported.append((current, run))
            return Verdict.DROPPED, [
                Log(
                    logging.ERROR,
                    f"two emulators publish on the team: run {format_run(current)} "
                    f"(followed) and run {format_run(run)}, whose clocks are dropped",
                )
            ]
        return Verdict.NEW, [
            Log(
                logging.WARNING,
                f"run {format_run(current)} is over (its emulator left); following run "
                f"{format_run(run)}",
            )
        ]
