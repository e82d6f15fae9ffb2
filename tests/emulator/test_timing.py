"""When estimates arrive against their clocks (``radio_emulator/emulator/timing.py``): latency
from the next clock, estimates that missed their slot, and those too late to score, in bounded
memory."""

from __future__ import annotations

import pytest

from radio_emulator.emulator.timing import CLOCKS_KEPT, EstimateTiming


def test_latency_runs_from_the_clock_after_the_estimates_slot():
    timing = EstimateTiming()
    for k in range(3):
        assert timing.clock_sent(k, 10.0 + 0.05 * k) is None
    assert timing.estimate_arrived(2, 0, 10.06)  # clock(1) at 10.05: 10 ms
    assert timing.latency_s[2].count == 1
    assert timing.latency_s[2].summary(1e3)["max"] == pytest.approx(10.0, rel=0.05)
    assert timing.late_after_next_clock == 0
    assert timing.estimate_arrived(3, 0, 10.2)  # after clock(2): it missed its slot
    assert timing.late_after_next_clock == 1 and timing.forgotten == 0


def test_clocks_are_kept_for_a_minute_and_older_estimates_are_counted_not_scored():
    timing = EstimateTiming()
    forgotten = [timing.clock_sent(k, 0.05 * k) for k in range(CLOCKS_KEPT + 5)]
    assert forgotten[:CLOCKS_KEPT] == [None] * CLOCKS_KEPT
    assert forgotten[CLOCKS_KEPT:] == list(range(5))
    assert len(timing._sent) == CLOCKS_KEPT  # bounded
    assert not timing.estimate_arrived(1, 4, 70.0)
    assert timing.forgotten == 1 and timing.late_after_next_clock == 1
    assert timing.estimate_arrived(1, 5, 70.0) and timing.forgotten == 1
