"""What the live view shows, computed without a network or a GUI (``docs/design.md`` §6.2).

:func:`view_of` places one robot's estimate over the truth with the least-squares alignment the
scoring uses (``docs/design.md`` §6): the estimate's frame ``robot_<id>`` sits in ``world`` at
the robot's true position, rotated by the alignment. A frame transform cannot mirror, so when
the alignment chose the mirror image the estimate is shown mirrored in its own frame (positions
and covariances through the reflection ``M = Rᵀ D R``, ``D = diag(-1, 1)``) and the transform
stays a rotation by ``yaw``: ``x_world = (estimate · M) · R(yaw) + p_self`` (row vectors,
``R`` of ``rfloc_agent.estimator.alignment.rotation_matrix``).
:class:`RunningFigures` keeps the plottable figures of a run as running counts (memory flat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from radio_emulator.evaluation.scoring import mahalanobis2
from rfloc_agent.estimator.alignment import MIRROR_Y, align_least_squares, rotation_matrix
from rfloc_agent.wire.messages import Estimate, Truth

SIGMAS = (1, 2, 3)
"""The confidence ellipses drawn around every team mate [standard deviations]."""
FINAL_AFTER_SLOTS = 2
"""A slot's estimates are counted as missing this many slots after its truth; later ones are
late."""


@dataclass(frozen=True)
class RobotView:
    """One robot's estimate of one slot, placed over the truth.

    Attributes
    ----------
    src, slot : int
    t : float
        The slot's virtual time [s].
    ids : tuple of int
        Robots in the estimate.
    pos_m : ndarray of shape (m, 2)
        Positions in the frame ``robot_<src>`` as shown (mirror image if ``mirrored``) [m].
    cov_m2 : ndarray of shape (m, 2, 2)
        Their covariances in that frame [m²].
    mirrored : bool
        The least-squares alignment chose the mirror image.
    translation_m : ndarray of shape (2,)
        The robot's true position in ``world`` (the frame's origin) [m].
    yaw_rad : float
        Rotation of the frame in ``world``, counter-clockwise [rad].
    error_m : dict of int to float
        Error of each team mate after the alignment [m].
    nees : float
        Mean squared Mahalanobis distance of the team mates (ideal 2).
    """

    src: int
    slot: int
    t: float
    ids: tuple[int, ...]
    pos_m: NDArray[np.float64]
    cov_m2: NDArray[np.float64]
    mirrored: bool
    translation_m: NDArray[np.float64]
    yaw_rad: float
    error_m: dict[int, float]
    nees: float
    mahalanobis2: NDArray[np.float64] = field(repr=False)
    """Per team mate, in the order of ``ids`` without ``src``."""


def view_of(estimate: Estimate, truth: Truth) -> RobotView | None:
    """``estimate`` placed over ``truth`` (of its slot); None for a robot still alone."""
    ids = estimate.ids
    if len(ids) < 2:
        return None
    index = {rid: k for k, rid in enumerate(truth.ids)}
    world = truth.pos_m[[index[r] for r in ids]]
    i = ids.index(estimate.src)
    est = np.asarray(estimate.pos_m, dtype=float)
    fit = align_least_squares(world, est, i)
    R = rotation_matrix(float(fit.angle_rad))
    M = R.T @ np.diag(MIRROR_Y) @ R if bool(fit.mirrored) else np.eye(2)
    others = [k for k in range(len(ids)) if k != i]
    err = est - fit.positions
    m2 = mahalanobis2(err[others], np.asarray(estimate.cov_m2)[others])
    return RobotView(
        src=estimate.src,
        slot=estimate.slot,
        t=estimate.t,
        ids=ids,
        pos_m=est @ M,
        cov_m2=M @ np.asarray(estimate.cov_m2, dtype=float) @ M,
        mirrored=bool(fit.mirrored),
        translation_m=world[i].copy(),
        yaw_rad=math.atan2(R[1, 0], R[0, 0]),
        error_m={ids[k]: float(np.hypot(*err[k])) for k in others},
        nees=float(m2.mean()),
        mahalanobis2=m2,
    )


def to_world(view: RobotView) -> NDArray[np.float64]:
    """The shown positions of ``view`` in ``world`` [m], shape (m, 2)."""
    return view.pos_m @ rotation_matrix(view.yaw_rad) + view.translation_m


@dataclass
class RunningFigures:
    """A run's plottable figures as running counts: coverage at 1/2/3 σ and mean NEES since
    the warm-up, the latest error per robot, and estimates missing or late.

    Parameters
    ----------
    warmup_s : float
        Estimates before this virtual time do not enter coverage and NEES [s].
    """

    warmup_s: float = 10.0
    samples: int = 0
    inside: dict[int, int] = field(default_factory=lambda: dict.fromkeys(SIGMAS, 0))
    nees_sum: float = 0.0
    missing: int = 0
    late: int = 0
    latest_error_m: dict[int, float] = field(default_factory=dict)
    _seen: dict[int, set[int]] = field(default_factory=dict, repr=False)
    _last_final: int = -1
    _started: bool = False

    def add(self, view: RobotView) -> None:
        """Count one placed estimate."""
        if view.slot <= self._last_final:
            self.late += 1
        else:
            self._seen.setdefault(view.slot, set()).add(view.src)
        errors = list(view.error_m.values())
        self.latest_error_m[view.src] = math.fsum(errors) / len(errors)
        if view.t < self.warmup_s:
            return
        m2 = view.mahalanobis2
        values = m2.tolist()  # a few numbers: plain floats beat numpy's per-call cost
        self.samples += len(values)
        for k in SIGMAS:
            self.inside[k] += sum(v <= k * k for v in values)
        self.nees_sum += float(m2.sum())

    def alone(self, estimate: Estimate) -> None:
        """Count the estimate of a robot still alone (it is on time, not placed)."""
        if estimate.slot > self._last_final:
            self._seen.setdefault(estimate.slot, set()).add(estimate.src)

    def slot_started(self, slot: int, team: tuple[int, ...]) -> None:
        """The truth of ``slot`` arrived: the estimates of ``slot - FINAL_AFTER_SLOTS`` are
        final (missing ones counted). Slots before the first truth heard are not counted."""
        if self._last_final < 0 and not self._started:
            self._started = True
            self._last_final = slot - 1
        done = slot - FINAL_AFTER_SLOTS
        if done <= self._last_final:
            return
        for k in range(max(self._last_final + 1, done - 100), done + 1):
            got = self._seen.pop(k, set())
            self.missing += len(set(team) - got)
        self._last_final = done
        for k in [k for k in self._seen if k <= done]:
            del self._seen[k]

    def coverage(self, k: int) -> float | None:
        """Share of team mates inside the ``k``-σ ellipse so far (None before any)."""
        return self.inside[k] / self.samples if self.samples else None

    @property
    def nees_mean(self) -> float | None:
        return self.nees_sum / self.samples if self.samples else None

    def as_message(self, slot: int, t: float) -> dict:
        """The figures as a JSON-compatible message (plottable fields)."""
        return {
            "slot": slot,
            "t": t,
            "coverage_1sigma": self.coverage(1),
            "coverage_2sigma": self.coverage(2),
            "coverage_3sigma": self.coverage(3),
            "nees_mean": self.nees_mean,
            "error_m": {str(r): e for r, e in sorted(self.latest_error_m.items())},
            "missing": self.missing,
            "late": self.late,
        }
