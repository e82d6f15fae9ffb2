"""Held-out variants of a recorded session (``docs/design.md`` §4.10): teams and drivers like a
user's own, made from the TIERS data by robot subset and rate.

A variant is a subset of the session's robots (its truth and the exchanges among them) at one of
two rates:

* ``raw``: every recorded exchange, as the radio made them (about 7 Hz per pair in TIERS);
* ``1hz``: per pair, the mean of each 1-s window's exchanges, stamped at the window's end
  (:func:`window_means`) -- what many UWB drivers and datasets deliver.

The split into halves is fixed before any setting is chosen (:func:`half`): a subset's robot
ids summed, even to ``tuning``, odd to ``held-out``. Both rates and both sessions of one subset
fall in the same half. The split is by subset only: the sessions, the radio and some pairs'
exchanges are shared between the halves (subsets 1,2,3 and 1,2,4 both hold pair 1-2), so a
held-out result says how a setting carries to other teams of this radio, not to another radio.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass

import numpy as np

from radio_emulator.world.ranges import MeasuredRanges, PairRanges
from radio_emulator.world.trajectory import Trajectory

RATES = ("raw", "1hz")
"""The variants' rates: every recorded exchange, or 1-s per-pair means at 1 Hz."""
WINDOW_S = 1.0
"""The window of the ``1hz`` rate's means [s]."""
HALVES = ("tuning", "held-out")


def half(robots: tuple[int, ...]) -> str:
    """The half a subset of robot ids belongs to: ``tuning`` when the ids sum to an even
    number, else ``held-out`` (the split rule, fixed before tuning)."""
    return HALVES[sum(robots) % 2]


@dataclass(frozen=True)
class Variant:
    """One variant: a session's robot subset at a rate.

    Attributes
    ----------
    test : int
        The TIERS case-4 test (3: 5 robots moving; 1: the static session).
    robots : tuple of int
        The subset's robot ids, ascending.
    rate : str
        One of :data:`RATES`.
    """

    test: int
    robots: tuple[int, ...]
    rate: str

    def __post_init__(self) -> None:
        if self.rate not in RATES:
            raise ValueError(f"rate must be one of {RATES}, got {self.rate!r}")

    @property
    def half(self) -> str:
        """:func:`half` of the subset."""
        return half(self.robots)

    @property
    def label(self) -> str:
        """E.g. ``test3 r3,4,5 1hz``."""
        return f"test{self.test} r{','.join(map(str, self.robots))} {self.rate}"

    def build(self, truth: Trajectory, ranges: MeasuredRanges) -> tuple[Trajectory, MeasuredRanges]:
        """The variant's truth and ranges from its session's whole truth and ranges."""
        t, r = subset(truth, ranges, self.robots)
        return t, (window_means(r, WINDOW_S) if self.rate == "1hz" else r)


def variants(
    tests: tuple[int, ...] = (3, 1), sizes: tuple[int, ...] = (3, 4, 5), robots: int = 7
) -> list[Variant]:
    """Every subset of ``sizes`` robots of ids ``1 .. robots`` of each test, at each rate."""
    return [
        Variant(test, combo, rate)
        for test in tests
        for size in sizes
        for combo in itertools.combinations(range(1, robots + 1), size)
        for rate in RATES
    ]


def subset(
    truth: Trajectory, ranges: MeasuredRanges, robots: tuple[int, ...]
) -> tuple[Trajectory, MeasuredRanges]:
    """The truth and exchanges of the robots ``robots`` only (ids of ``truth``).

    Raises
    ------
    ValueError
        For an id the truth does not have, or fewer than 3 robots.
    """
    robots = tuple(sorted(set(robots)))
    missing = [r for r in robots if r not in truth.ids]
    if missing or len(robots) < 3:
        raise ValueError(
            f"a subset needs 3 or more of the truth's robots {truth.ids}, got {robots}"
        )
    columns = [truth.ids.index(r) for r in robots]
    label = ",".join(map(str, robots))
    sub = Trajectory(robots, truth.t_s, truth.xy_m[:, columns], f"{truth.source} [{label}]")
    pairs = {k: p for k, p in ranges.pairs.items() if k[0] in robots and k[1] in robots}
    kept = MeasuredRanges(pairs, ranges.has_rssi, Counter(ranges.dropped), ranges.source)
    return sub, kept


def window_means(ranges: MeasuredRanges, window_s: float = WINDOW_S) -> MeasuredRanges:
    """Per pair, the mean range (and RSSI) of the exchanges in each window
    ``[t0 + k w, t0 + (k + 1) w)``, stamped at the window's end ``t0 + (k + 1) w`` (``t0`` the
    first exchange of any pair, ``w = window_s``); a window without exchanges gives none.

    A window that ends after the pair's last exchange is stamped at that exchange instead, so
    that every mean stays within the recording's time span.
    """
    if not window_s > 0:
        raise ValueError(f"window_s must be > 0, got {window_s}")
    t0 = min(float(p.t_s[0]) for p in ranges.pairs.values())
    pairs = {}
    for key, p in ranges.pairs.items():
        k = np.floor((p.t_s - t0) / window_s).astype(np.int64)
        bins, start, count = np.unique(k, return_index=True, return_counts=True)
        t = np.minimum(t0 + (bins + 1) * window_s, p.t_s[-1])
        mean = np.add.reduceat(p.range_m, start) / count
        rssi = None if p.rssi_dbm is None else np.add.reduceat(p.rssi_dbm, start) / count
        if t.size > 1 and not np.all(np.diff(t) > 0):  # only the last window can be clamped
            t, mean = t[:-1], mean[:-1]
            rssi = None if rssi is None else rssi[:-1]
        pairs[key] = PairRanges(t, mean, rssi)
    source = f"{ranges.source} [{window_s:g}-s means]"
    return MeasuredRanges(pairs, ranges.has_rssi, Counter(ranges.dropped), source)
