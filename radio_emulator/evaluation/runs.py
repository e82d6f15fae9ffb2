"""A run: what it keeps (:class:`RunRecorder`) and what it gave (:class:`RunResult`); what to run
is :class:`radio_emulator.world.spec.RunSpec`.

The in-process simulator and the emulator process both record a run with one
:class:`RunRecorder`: every estimate is checked against the run, scored against the truth of
its slot (``docs/design.md`` §6), and noted for the figures (the Fig. 4 snapshot, the first
slot in which every agent's estimate held every robot), in whatever order estimates arrive.
"""

from __future__ import annotations

import tempfile
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from radio_emulator.evaluation.scoring import (
    LINK_WARMUP_S,
    LinkErrors,
    Samples,
    Scorer,
    actual_bounds,
)
from radio_emulator.world.spec import RunSpec
from rfloc_agent.wire.messages import Estimate, OutOfPlaceError, Row


@dataclass
class RunResult:
    """What one run produced."""

    spec: RunSpec
    samples: Samples
    slots: int
    """Slots run (fewer than ``spec.slots`` if the run was stopped)."""
    estimates: int
    """Estimates scored."""
    wall_s: float
    """Wall-clock time of the run [s]."""
    snapshot: tuple[Estimate, NDArray[np.float64]] | None = None
    """One estimate of the first robot and the world-frame truth of its robots (for Fig. 4)."""
    all_links_measured_s: float | None = None
    """Time of the first slot in which every agent's estimate held every robot [s]."""
    kept: list[Estimate] = field(default_factory=list)
    """Every scored estimate, if the recorder was asked to keep them."""

    @property
    def simulated_s(self) -> float:
        """Virtual time run [s]."""
        return self.slots * self.spec.slot_s


_NONE: frozenset[int] = frozenset()


class RunRecorder:
    """Checks, scores and keeps the estimates of one run, in any order of arrival.

    Parameters
    ----------
    spec : RunSpec
    truth_m : ndarray of shape (spec.slots, n, 2)
        World-frame truth of every slot [m], robots in the trajectory's order.
    snapshot_slot : int, optional
        The snapshot (Fig. 4) is the first robot's first estimate at or after this slot
        (default: the middle of the run).
    keep_estimates : bool
        Keep every scored estimate in the result.
    spool : bool
        Keep the scores in a temporary file until :meth:`result` (a long run's memory stays
        flat: :class:`~radio_emulator.evaluation.scoring.Scorer`), not in memory.

    Attributes
    ----------
    profiles : Counter
        Estimates recorded per profile name.
    """

    def __init__(
        self,
        spec: RunSpec,
        truth_m: NDArray[np.float64],
        snapshot_slot: int | None = None,
        keep_estimates: bool = False,
        spool: bool = False,
    ) -> None:
        self.spec = spec
        self.ids = tuple(spec.trajectory.ids)
        self.slots = spec.slots
        if truth_m.shape != (self.slots, len(self.ids), 2):
            raise ValueError(
                f"truth_m must have shape {(self.slots, len(self.ids), 2)}, got {truth_m.shape}"
            )
        self.truth_m = truth_m
        self.snapshot_slot = self.slots // 2 if snapshot_slot is None else snapshot_slot
        self.first = min(self.ids)
        self.keep_estimates = keep_estimates
        self.profiles: Counter[str] = Counter()
        self.scorer = Scorer(spool=tempfile.TemporaryFile() if spool else None)
        self.snapshot: tuple[Estimate, NDArray[np.float64]] | None = None
        self.all_links_measured_s: float | None = None
        self._index = {rid: k for k, rid in enumerate(self.ids)}
        self._estimated: dict[int, set[int]] = {}
        self._known_ids: set[tuple[int, ...]] = set()
        """Robot sets already found to be of the run (checked once each)."""
        self._full: dict[int, set[int]] = {}
        self._kept: list[Estimate] = []
        self._pending: dict[int, list[Estimate]] = {}
        """Estimates recorded and not yet scored, by slot (:meth:`score`)."""
        self.links = LinkErrors(self.ids)
        """The links' actual errors, from every row broadcast after :data:`LINK_WARMUP_S`."""

    def add_row(self, row: Row) -> None:
        """Note a row as broadcast in its slot: its distances' errors against the truth give
        the links' actual error variances (the bound of :func:`actual_bounds`). Rows out of
        the run are ignored."""
        in_run = row.src in self._index and 0 <= row.slot < self.slots
        if in_run and row.slot * self.spec.slot_s >= LINK_WARMUP_S:
            self.links.add(row.src, row.ids, row.d_m, row.var_m2, self.truth_m[row.slot])

    def add(self, estimate: Estimate) -> None:
        """Record ``estimate``: check it, then score it and note it for the figures.

        An estimate of a robot alone (``ids == (src,)``, published while it cannot estimate
        yet) is recorded as the robot's estimate of its slot but not scored.

        Raises
        ------
        OutOfPlaceError
            For a robot outside the run, a slot outside the run, a second estimate of one
            robot for one slot, or robots outside the run in ``ids``; the estimate is not
            recorded.
        """
        src, slot, ids = estimate.src, estimate.slot, estimate.ids
        if src not in self._index or not 0 <= slot < self.slots:
            raise OutOfPlaceError(f"estimate of robot {src} for slot {slot} out of place")
        done = self._estimated.get(slot)
        if done is None:
            done = self._estimated[slot] = set()
        elif src in done:
            raise OutOfPlaceError(f"second estimate of robot {src} for slot {slot}")
        if ids not in self._known_ids:
            if any(rid not in self._index for rid in ids):
                raise OutOfPlaceError(f"estimate of robot {src} names unknown robots")
            self._known_ids.add(ids)
        done.add(src)
        self.profiles[estimate.profile] += 1
        if len(ids) < 2:
            return  # the robot could not estimate yet
        self._pending.setdefault(slot, []).append(estimate)

    def score(self, through: int | None = None) -> None:
        """Score the estimates recorded for slots up to ``through`` (every slot: None), slot
        by slot and each slot's by robot id: the order of arrival then changes no bit of the
        scores (their sums are taken in this order), so two lockstep runs of one seed, and a
        lockstep run and the simulator, give reports equal to the last bit."""
        for slot in sorted(s for s in self._pending if through is None or s <= through):
            truth = self.truth_m[slot]
            for estimate in sorted(self._pending.pop(slot), key=lambda e: e.src):
                self.scorer.add(estimate, truth, self.ids)
                if self.snapshot is None or self.all_links_measured_s is None:
                    self._note(estimate, truth)
                if self.keep_estimates:
                    self._kept.append(estimate)

    def estimated(self, slot: int) -> set[int] | frozenset[int]:
        """The robots whose estimate of ``slot`` has been recorded (until :meth:`forget`)."""
        return self._estimated.get(slot, _NONE)

    def forget(self, slot: int) -> None:
        """Stop remembering which robots estimated ``slot`` (a later estimate of that slot
        is then no longer known as a second one), and score the estimates of it and of the
        slots before; bounds the memory of a long run."""
        self._estimated.pop(slot, None)
        self.score(through=slot)

    def result(self, slots: int, wall_s: float) -> RunResult:
        """The run's result after ``slots`` slots and ``wall_s`` seconds of wall time."""
        self.score()
        samples = self.scorer.samples()
        samples.crb_actual_m2 = actual_bounds(
            samples, self.truth_m, self.ids, self.links.variances()
        )
        return RunResult(
            spec=self.spec,
            samples=samples,
            slots=slots,
            estimates=self.scorer.count,
            wall_s=wall_s,
            snapshot=self.snapshot,
            all_links_measured_s=self.all_links_measured_s,
            kept=list(self._kept),
        )

    def _note(self, estimate: Estimate, truth_m: NDArray[np.float64]) -> None:
        """The figures' highlights: the snapshot and the first slot with every link."""
        n = len(self.ids)
        if self.all_links_measured_s is None and len(estimate.ids) == n:
            full = self._full.setdefault(estimate.slot, set())
            full.add(estimate.src)
            if len(full) == n:
                self.all_links_measured_s = estimate.slot * self.spec.slot_s
                self._full.clear()
        if (
            self.snapshot is None
            and estimate.src == self.first
            and estimate.slot >= self.snapshot_slot
        ):
            self.snapshot = (estimate, truth_m[[self._index[r] for r in estimate.ids]])
