"""What the agent session gives its runtime to carry out (actions) and what it counts.

Actions are named tuples: immutable, and cheap to make several times a slot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from rfloc_agent.wire.messages import Estimate, Row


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
