"""The emulator's pacing, sans I/O (``docs/design.md`` §2, §5): in which order a run's slots
start, what each waits for and until when.

A plan is a generator of steps. The runtime carries out each step -- start a slot, handle
events until a row or the estimates of a slot are in or the step's deadline passes, handle
events until a due time, end the run -- and sends back the monotonic time [s] at which it was
done; the plan reads no clock of its own, so its unit tests drive it with made-up times.

* **Lockstep**: ``clock(k)``, then the owner's row of slot ``k`` (or its owner gone), then every
  live agent's estimate of slot ``k - 1``, each wait bounded by ``deadline_s`` from the end of
  the step before; after the last slot the final clock, and every agent's last estimate.
* **Realtime**: ``clock(k)`` due at ``t0 + k slot_s``, ``t0`` a lead after the plan starts; the
  final clock due one slot after the last, and every agent's last estimate waited for as in
  lockstep.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass

REALTIME_LEAD_S = 0.2
"""How long after the plan starts the first realtime slot is due [s]."""


@dataclass(frozen=True)
class StartSlot:
    """Send ``clock(slot)``: the slot starts."""

    slot: int


@dataclass(frozen=True)
class AwaitRow:
    """Handle events until the owner's row of ``slot`` is in (or its owner is gone), at most
    until ``deadline`` (monotonic [s]); then relay it."""

    slot: int
    deadline: float


@dataclass(frozen=True)
class AwaitEstimates:
    """Handle events until every live agent's estimate of ``slot`` is in, at most until
    ``deadline`` (monotonic [s]). With ``final``, every agent live at the final clock counts,
    gone since or not (agents exit right after it)."""

    slot: int
    deadline: float
    final: bool = False


@dataclass(frozen=True)
class Until:
    """Handle events until ``due`` (monotonic [s]), then go on: the time ``slot`` is due
    (None: the final clock)."""

    due: float
    slot: int | None = None


@dataclass(frozen=True)
class Finish:
    """Send the final clock: the run ends."""


Step = StartSlot | AwaitRow | AwaitEstimates | Until | Finish
Plan = Generator[Step, float, None]
"""Steps out; the monotonic time each was done at in."""


def lockstep(slots: int, deadline_s: float) -> Plan:
    """The lockstep plan of a run of ``slots`` slots, each wait bounded by ``deadline_s`` [s]."""
    for k in range(slots):
        now = yield StartSlot(k)
        now = yield AwaitRow(k, now + deadline_s)
        if k > 0:
            now = yield AwaitEstimates(k - 1, now + deadline_s)
    now = yield Finish()
    if slots > 0:
        yield AwaitEstimates(slots - 1, now + deadline_s, final=True)


def realtime(
    slots: int, slot_s: float, deadline_s: float, start_s: float, lead_s: float = REALTIME_LEAD_S
) -> Plan:
    """The realtime plan of a run of ``slots`` slots of ``slot_s`` [s], the first due
    ``lead_s`` after ``start_s`` (monotonic [s]); the final clock is due a slot after the last,
    and the last slot's estimates are waited for at most ``deadline_s`` after it."""
    t0 = start_s + lead_s
    for k in range(slots):
        yield Until(t0 + k * slot_s, k)
        yield StartSlot(k)
    yield Until(t0 + slots * slot_s)
    now = yield Finish()
    if slots > 0:
        yield AwaitEstimates(slots - 1, now + deadline_s, final=True)
