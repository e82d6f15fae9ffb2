"""Scoring estimates against ground truth (docs/design.md §6).

For each estimate of agent ``i`` at slot ``k`` and each robot ``j != i`` in it, ground truth of
slot ``k`` is brought into the estimate's frame in two ways:

* **least-squares frame** (the primary score): translate so robot ``i`` is at the origin, then
  the least-squares rotation about ``i``, mirror image allowed;
* **paper frame**: the paper's own transform, Eq. 6-9 applied to ground truth with the estimate
  as the reference, as the paper did for its figures.

Then the error ``|p_hat_j - p_j|`` [m] and the squared Mahalanobis distance
``e' C_j^-1 e`` with the estimate's 2x2 covariance ``C_j``. Coverage at ``k`` sigma is the
fraction with squared Mahalanobis distance ``<= k^2``; for a calibrated estimator it is
``1 - exp(-k^2 / 2)``. NEES is the mean squared Mahalanobis distance (ideal 2 for 2-D).

The physical limit (docs/design.md §6): for estimates that carry their link variances ``W``, the
anchor-free Cramér-Rao bound of the true geometry with those variances, in the least-squares
frame (self at the origin, rotation about self removed: :func:`fisher_covariance`); each
sample gets the trace of its robot's 2x2 block, and the report gives the RMS error over the
RMS bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.alignment import align_least_squares, align_paper
from rfloc_agent.estimator.covariance import fisher_traces
from rfloc_agent.estimator.ellipse import coverage_probability
from rfloc_agent.wire.messages import Estimate

SIGMAS = tuple(range(1, 11))
"""Scales ``k`` at which coverage is reported."""

_COV_FLOOR_M2 = 1e-12


@dataclass
class Samples:
    """Per-(estimate, robot) scores, as flat arrays of equal length."""

    agent: NDArray[np.int64]
    target: NDArray[np.int64]
    slot: NDArray[np.int64]
    t_s: NDArray[np.float64]
    error_m: NDArray[np.float64]
    mahalanobis2: NDArray[np.float64]
    paper_error_m: NDArray[np.float64]
    paper_mahalanobis2: NDArray[np.float64]
    crb_m2: NDArray[np.float64]
    """Trace of the robot's Cramér-Rao bound [m^2]; NaN where the estimate has no (complete)
    link variances."""
    crb_actual_m2: NDArray[np.float64]
    """Trace of the bound with the links' actual error variances over the run
    (:class:`LinkErrors`) [m^2]; NaN for estimates that do not hold the whole team."""

    @classmethod
    def concatenate(cls, parts: list[Samples]) -> Samples:
        names = list(cls.__dataclass_fields__)
        if not parts:
            empty = {
                n: np.zeros(0, dtype=np.int64 if n in ("agent", "target", "slot") else float)
                for n in names
            }
            return cls(**empty)
        return cls(**{n: np.concatenate([getattr(p, n) for p in parts]) for n in names})

    def select(self, mask: NDArray[np.bool_]) -> Samples:
        return Samples(**{n: getattr(self, n)[mask] for n in self.__dataclass_fields__})

    def __len__(self) -> int:
        return int(self.error_m.size)


def mahalanobis2(error: NDArray[np.float64], cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """Squared Mahalanobis distances ``e' C^-1 e`` of errors (..., 2) under covariances (..., 2, 2).

    Covariances are regularised by a 1e-12 m^2 floor on the diagonal, so a (near-)singular
    covariance gives a huge distance rather than a division by zero.
    """
    a = cov[..., 0, 0] + _COV_FLOOR_M2
    b = 0.5 * (cov[..., 0, 1] + cov[..., 1, 0])
    c = cov[..., 1, 1] + _COV_FLOOR_M2
    det = a * c - b * b
    ex, ey = error[..., 0], error[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = (c * ex * ex - 2.0 * b * ex * ey + a * ey * ey) / det
    return np.where(det > 0, d2, np.inf)


_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""Fractional part of the golden ratio: ``frac(g φ)`` spreads any number of groups evenly."""


class Scorer:
    """Collects estimates with their ground truth and scores them in batches, in bounded memory.

    Use :meth:`add` once per estimate, then :meth:`samples`. The estimates of one agent and
    robot set are scored ``chunk`` at a time as they come, and only their scores are kept --
    in memory, or written to ``spool`` (a binary file open for reading and writing, e.g.
    ``tempfile.TemporaryFile()``) so that a run of any length holds at most ``chunk`` estimates
    per group in memory. Scores are the same whatever ``chunk`` and ``spool``: each estimate is
    scored on its own, and :meth:`samples` orders them as one batch would (by group, in the
    order the groups first came, then by arrival).

    The first chunk of the ``g``-th group is shorter by the fraction ``frac(g φ)`` of a chunk
    (φ the golden ratio), so the groups of a team's agents, which start together and grow at
    the same rate, fall due in different calls of :meth:`add`: in a realtime emulator a
    chunk is scored between two clocks, and all 20 agents' chunks of n = 20 at once held its
    main loop for ~0.5 s every 256 slots.

    Parameters
    ----------
    chunk : int
        Estimates of one group scored together.
    spool : binary file, optional
        Where scored chunks go (default: kept in memory).
    """

    FIELDS = tuple(Samples.__dataclass_fields__)

    def __init__(self, chunk: int = 256, spool=None) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.chunk = chunk
        self.spool = spool
        self.count = 0
        self._pending: dict[tuple[int, tuple[int, ...]], list] = {}
        self._group: dict[tuple[int, tuple[int, ...]], int] = {}
        """Each group's number, in the order groups first came."""
        self._scored: list[tuple[int, Samples | int]] = []
        """Per scored chunk: its group's number and its scores (or, spooled, their offset)."""
        self._index: dict[tuple[int, ...], dict[int, int]] = {}
        self._first_due: dict[tuple[int, tuple[int, ...]], int] = {}
        """Size of each new group's first chunk, until it is scored."""

    def add(
        self, estimate: Estimate, truth_m: NDArray[np.float64], truth_ids: tuple[int, ...]
    ) -> None:
        """Record ``estimate`` with the world-frame truth (n, 2) [m] of robots ``truth_ids``."""
        index = self._index.get(truth_ids)
        if index is None:
            index = self._index[truth_ids] = {rid: k for k, rid in enumerate(truth_ids)}
        rows = [index[rid] for rid in estimate.ids]
        key = (estimate.src, estimate.ids)
        pending = self._pending.get(key)
        if pending is None:
            pending = self._pending[key] = []
            if key not in self._group:
                group = self._group[key] = len(self._group)
                self._first_due[key] = self.chunk - int((group * _GOLDEN) % 1.0 * self.chunk)
        pending.append((estimate, truth_m[rows]))
        self.count += 1
        if len(pending) >= self._first_due.get(key, self.chunk):
            self._first_due.pop(key, None)
            self._score(key)

    def _score(self, key: tuple[int, tuple[int, ...]]) -> None:
        items = self._pending.pop(key)
        scores = self._score_group(key[0], key[1], items)
        if self.spool is None:
            self._scored.append((self._group[key], scores))
            return
        self.spool.seek(0, 2)
        offset = self.spool.tell()
        for name in self.FIELDS:
            np.save(self.spool, getattr(scores, name), allow_pickle=False)
        self._scored.append((self._group[key], offset))

    def _read(self, where: Samples | int) -> Samples:
        if isinstance(where, Samples):
            return where
        self.spool.seek(where)
        return Samples(**{n: np.load(self.spool, allow_pickle=False) for n in self.FIELDS})

    def samples(self) -> Samples:
        """Scores of everything added so far (ordered by agent and robot set as they first
        came, then by arrival)."""
        for key in list(self._pending):
            self._score(key)
        order = sorted(range(len(self._scored)), key=lambda k: self._scored[k][0])  # stable
        return Samples.concatenate([self._read(self._scored[k][1]) for k in order])

    @staticmethod
    def _score_group(src: int, ids: tuple[int, ...], items: list) -> Samples:
        est_pos = np.stack([e.pos_m for e, _ in items])  # (b, m, 2)
        est_cov = np.stack([e.cov_m2 for e, _ in items])  # (b, m, 2, 2)
        truth = np.stack([t for _, t in items])
        slots = np.array([e.slot for e, _ in items], dtype=np.int64)
        times = np.array([e.t for e, _ in items])
        i = ids.index(src)
        others = [k for k in range(len(ids)) if k != i]
        ls = align_least_squares(truth, est_pos, i).positions
        err = (est_pos - ls)[:, others]
        paper = align_paper(truth, est_pos, i).positions
        err_p = (est_pos - paper)[:, others]
        cov = est_cov[:, others]
        b, m = err.shape[:2]
        return Samples(
            agent=np.full(b * m, src, dtype=np.int64),
            target=np.tile(np.array([ids[k] for k in others], dtype=np.int64), b),
            slot=np.repeat(slots, m),
            t_s=np.repeat(times, m),
            error_m=np.hypot(err[..., 0], err[..., 1]).reshape(-1),
            mahalanobis2=mahalanobis2(err, cov).reshape(-1),
            paper_error_m=np.hypot(err_p[..., 0], err_p[..., 1]).reshape(-1),
            paper_mahalanobis2=mahalanobis2(err_p, cov).reshape(-1),
            crb_m2=_crb_traces(items, truth, i).reshape(-1),
            crb_actual_m2=np.full(b * m, np.nan),  # known at the run's end: RunRecorder
        )


def _crb_traces(items: list, truth: NDArray[np.float64], self_index: int) -> NDArray[np.float64]:
    """Per-(estimate, other robot) trace of the bound, (b, m - 1) [m^2]; NaN rows for
    estimates without link variances or with an unknown link among their robots."""
    b, m = truth.shape[:2]
    out = np.full((b, m - 1), np.nan)
    have = [k for k, (e, _) in enumerate(items) if e.link_var_m2 is not None]
    if not have:
        return out
    W = np.stack([items[k][0].link_var_m2 for k in have])
    off = ~np.eye(m, dtype=bool)
    complete = np.all(np.isfinite(W[:, off]), axis=1)
    rows = np.asarray(have)[complete]
    if rows.size:
        out[rows] = fisher_traces(truth[rows], W[complete], self_index)
    return out


def crb_stats(
    error_m: NDArray[np.float64], crb_m2: NDArray[np.float64], name: str = "crb"
) -> dict[str, float]:
    """RMS bound [m] and RMS error over RMS bound, over the samples that have a bound
    (keys ``<name>_rms_m``, ``rms_over_<name>``, ``<name>_samples``)."""
    ok = np.isfinite(crb_m2)
    if not ok.any():
        nan = float("nan")
        return {f"{name}_rms_m": nan, f"rms_over_{name}": nan, f"{name}_samples": 0}
    crb = float(np.sqrt(np.mean(crb_m2[ok])))
    rms = float(np.sqrt(np.mean(error_m[ok] ** 2)))
    return {f"{name}_rms_m": crb, f"rms_over_{name}": rms / crb, f"{name}_samples": int(ok.sum())}


LINK_WARMUP_S = 10.0
"""Rows before this virtual time do not enter the links' actual error variances [s] (the
report's default warm-up: the ranging filters' first, large errors)."""


class LinkErrors:
    """The links' actual error variances over a run: running sums, per ordered pair, of the
    squared error of every broadcast row's distances against the true distance of its slot.

    Parameters
    ----------
    ids : tuple of int
        The run's team, in the truth's order.
    """

    def __init__(self, ids: tuple[int, ...]) -> None:
        self.ids = tuple(ids)
        self._index = {rid: k for k, rid in enumerate(self.ids)}
        n = len(self.ids)
        self.sq_m2 = np.zeros((n, n))
        self.count = np.zeros((n, n), dtype=np.int64)

    def add(self, src: int, ids, d_m, var_m2, truth_m: NDArray[np.float64]) -> None:
        """One row of robot ``src`` (its entries' ``ids``, distances ``d_m`` [m] and variances
        ``var_m2``: links never measured, infinite, are left out) with the slot's truth (n, 2)."""
        i = self._index[src]
        for rid, d, v in zip(ids, d_m, var_m2, strict=True):
            j = self._index.get(rid)
            if j is None or j == i or not np.isfinite(v):
                continue
            true = float(np.hypot(*(truth_m[i] - truth_m[j])))
            self.sq_m2[i, j] += (float(d) - true) ** 2
            self.count[i, j] += 1

    def variances(self) -> NDArray[np.float64]:
        """Per link, the variance of the best use of both directions' distances: each
        direction's mean squared error ``s_ij``, combined as independent measurements,
        ``W_ij = 1 / (1 / s_ij + 1 / s_ji)`` (one direction alone: its own) [m^2], shape
        (n, n); 0 on the diagonal, ``inf`` for a link never measured."""
        with np.errstate(divide="ignore", invalid="ignore"):
            mse = np.where(self.count > 0, self.sq_m2 / np.maximum(self.count, 1), np.inf)
            information = 1.0 / mse + 1.0 / mse.T
            W = 1.0 / information
        np.fill_diagonal(W, 0.0)
        return W


def warm_up_scoring() -> None:
    """Score one made-up estimate of a 3-robot team, so that this process has loaded the
    scoring's kernels (alignments, the Cramér-Rao bound) and the LAPACK they use (scipy's,
    about 0.3 s to import) before its run goes live: a realtime emulator that did it at its
    first scored chunk stalled for 0.1-0.25 s and made every agent's estimates of three slots
    late (issue 12). Changes no state."""
    truth = np.array([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]])
    estimate = Estimate(
        src=1,
        slot=0,
        t=0.0,
        ids=(1, 2, 3),
        pos_m=truth + 0.1,
        cov_m2=np.broadcast_to(np.eye(2), (3, 2, 2)).copy(),
        profile="improved",
        measured=(2, 3),
        link_var_m2=np.full((3, 3), 0.5),
    )
    Scorer._score_group(1, (1, 2, 3), [(estimate, truth)])


def actual_bounds(
    samples: Samples,
    truth_m: NDArray[np.float64],
    ids: tuple[int, ...],
    W: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Per sample, the trace of the anchor-free bound of the slot's true geometry with the
    links' actual error variances ``W`` [m^2], for estimates that hold the whole team (n - 1
    samples of one agent and slot); NaN for the others, or everywhere if a link is unknown.

    Parameters
    ----------
    samples : Samples
        Their ``agent``, ``target`` (robot ids) and ``slot``.
    truth_m : ndarray of shape (slots, n, 2)
        The run's truth [m], robots in the order of ``ids``.
    ids : tuple of int
    W : ndarray of shape (n, n)
        :meth:`LinkErrors.variances`.
    """
    out = np.full(len(samples), np.nan)
    n = len(ids)
    if len(samples) == 0 or not np.all(np.isfinite(W)):
        return out
    index = {rid: k for k, rid in enumerate(ids)}
    agents, slots = samples.agent, samples.slot
    _, inverse, counts = np.unique(
        agents * (int(slots.max()) + 1) + slots, return_inverse=True, return_counts=True
    )
    whole = counts[inverse] == n - 1
    for rid in ids:
        mask = whole & (agents == rid)
        if not mask.any():
            continue
        i = index[rid]
        at = np.unique(slots[mask])
        traces = fisher_traces(truth_m[at], np.broadcast_to(W, (at.size, n, n)), i)
        target = np.array([index[int(t)] for t in samples.target[mask]])
        out[mask] = traces[
            np.searchsorted(at, slots[mask]), np.where(target > i, target - 1, target)
        ]
    return out


def error_stats(error_m: NDArray[np.float64]) -> dict[str, float]:
    """Mean, median, 90th percentile, max and RMS of errors [m]."""
    if error_m.size == 0:
        nan = float("nan")
        return {
            "mean_error_m": nan,
            "median_error_m": nan,
            "p90_error_m": nan,
            "max_error_m": nan,
            "rms_error_m": nan,
        }
    return {
        "mean_error_m": float(np.mean(error_m)),
        "median_error_m": float(np.median(error_m)),
        "p90_error_m": float(np.percentile(error_m, 90)),
        "max_error_m": float(np.max(error_m)),
        "rms_error_m": float(np.sqrt(np.mean(error_m**2))),
    }


def coverage(mahalanobis2_values: NDArray[np.float64]) -> dict[str, float]:
    """Fraction of samples inside the ``k``-sigma ellipse, for ``k`` in :data:`SIGMAS`."""
    n = max(mahalanobis2_values.size, 1)
    return {str(k): float(np.count_nonzero(mahalanobis2_values <= k * k) / n) for k in SIGMAS}


def ideal_coverage() -> dict[str, float]:
    """``1 - exp(-k^2 / 2)`` for ``k`` in :data:`SIGMAS`."""
    return {str(k): float(coverage_probability(k)) for k in SIGMAS}


def summarise(samples: Samples, warmup_s: float) -> dict:
    """The report's metrics over the samples at ``t >= warmup_s``.

    Returns
    -------
    dict
        ``samples``, the error statistics, ``coverage``, ``nees_mean`` (least-squares frame) and
        ``paper_frame`` with the same fields in the paper's frame.
    """
    s = samples.select(samples.t_s >= warmup_s)
    finite = np.isfinite(s.mahalanobis2)
    out: dict = {"samples": len(s), **error_stats(s.error_m)}
    out["coverage"] = coverage(s.mahalanobis2)
    out["nees_mean"] = float(np.mean(s.mahalanobis2[finite])) if finite.any() else float("nan")
    # The mean is dominated by a few near-singular covariances; the median (ideal 2 ln 2 = 1.386
    # for a calibrated 2-D estimator) shows the bulk.
    out["nees_median"] = float(np.median(s.mahalanobis2)) if len(s) else float("nan")
    out.update(crb_stats(s.error_m, s.crb_m2))
    out.update(crb_stats(s.error_m, s.crb_actual_m2, "crb_actual"))
    pf = np.isfinite(s.paper_mahalanobis2)
    out["paper_frame"] = {
        **error_stats(s.paper_error_m),
        "coverage": coverage(s.paper_mahalanobis2),
        "nees_mean": float(np.mean(s.paper_mahalanobis2[pf])) if pf.any() else float("nan"),
    }
    return out
