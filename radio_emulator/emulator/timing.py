"""When the estimates of a run arrive against its clocks, sans I/O (``docs/design.md`` §2):
each robot's latency from ``clock(k + 1)`` to ``estimate(k)``, estimates that missed their slot
in realtime, and those too late to score, in bounded memory.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from radio_emulator.evaluation.histogram import LogHistogram

CLOCKS_KEPT = 1200
"""Slots whose clock's wall time is kept to time the estimates, and whose estimates are known
to catch a second one (60 s of 50-ms slots): a long realtime run's memory stays flat."""


@dataclass
class EstimateTiming:
    """The recent clocks' times and what they make of an estimate's arrival.

    Attributes
    ----------
    latency_s : dict of int to LogHistogram
        Per robot: ``clock(k + 1)`` sent -> ``estimate(k)`` heard [s].
    late_after_next_clock : int
        Estimates of slot ``k`` that arrived after ``clock(k + 2)`` had been sent.
    forgotten : int
        Estimates that came more than :data:`CLOCKS_KEPT` slots late (not scored).
    """

    latency_s: dict[int, LogHistogram] = field(default_factory=lambda: defaultdict(LogHistogram))
    late_after_next_clock: int = 0
    forgotten: int = 0

    def __post_init__(self) -> None:
        self._sent: dict[int, float] = {}
        """When each recent slot's clock was sent [s], the last :data:`CLOCKS_KEPT`."""
        self._forgotten_before = 0
        """Slots before this have their clock's time forgotten."""

    def clock_sent(self, slot: int, at_s: float) -> int | None:
        """``clock(slot)`` went out at ``at_s`` [s]; returns the slot whose clock is forgotten
        now (its estimates are late whatever their time), if any."""
        self._sent[slot] = at_s
        old = slot - CLOCKS_KEPT
        if old < 0:
            return None
        self._sent.pop(old, None)
        self._forgotten_before = old + 1
        return old

    def estimate_arrived(self, src: int, slot: int, at_s: float) -> bool:
        """Robot ``src``'s estimate of ``slot`` arrived at ``at_s`` [s]; False when it is too
        late to be scored (counted as forgotten)."""
        if slot < self._forgotten_before:
            self.late_after_next_clock += 1
            self.forgotten += 1
            return False
        sent = self._sent.get(slot + 1)
        if sent is not None:
            self.latency_s[src].add(at_s - sent)
        next_clock = self._sent.get(slot + 2)
        if next_clock is not None and at_s > next_clock:
            self.late_after_next_clock += 1  # realtime: it missed its slot
        return True
