"""Tests of the factor-graph peer (radio_emulator.evaluation.factor_graph).

The scenarios are TDMA-like: one exchange per 0.05-s slot, the pairs of the team in turn.
Positions are compared after a least-squares rigid alignment (mirror image allowed) of the
truth onto the estimate, as the benchmark scores them.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from radio_emulator.evaluation.factor_graph import PeerConfig, smooth

SLOT_S = 0.05
RANGE_SD_M = 0.1

STATIC_TOL_M = 1e-3
"""Noise-free static square: largest aligned position error [m]."""

OFFSETS_RMS_TOL_M = 0.08
"""Noise-free moving team with range offsets: RMS aligned error once the window is full [m]
(not 0: the truth moves smoothly, the model is a random walk on 0.25-s keyframes)."""

OFFSETS_COST_TOL_M = 0.01
"""... and at most this much more than the same run without offsets [m]."""

OFFSETS_MATTER_FACTOR = 3.0
"""The same run with the offsets pinned at 0 must be at least this many times worse."""

NEES_BAND = (0.5, 2.0)
"""Mean NEES over its dimension ``2n - 3``: allowed range."""

HUBER_TOL_M = 0.06
"""A +5-m outlier: largest mean RMS change of the aligned estimate it may cause over the 7 s
after it [m]."""

HUBER_OWN_ERROR_FRACTION = 0.5
"""... and at most this fraction of the estimate's own RMS error over those 7 s."""

LEAST_SQUARES_FACTOR = 4.0
"""Without the Huber kernel the same outlier must move the estimate at least this many times
more."""

BOUNDED_INFLUENCE_RTOL = 0.05
"""With the Huber kernel a +50-m outlier moves the estimate as much as a +5-m one, to this
relative tolerance."""

BATCH_TOL_M = 0.01
"""Fixed-lag against batch solution: largest aligned position difference [m] (measured 2 mm;
the estimate's standard deviation is 8 cm)."""

BATCH_COV_RTOL = 0.1
"""... and relative difference of the position variances (measured 2 %)."""

GAUGE_TOL = 1e-6
"""Aligned error and NEES after a rigid motion of the truth: largest change."""


def align_onto(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Least-squares rigid transform (rotation, translation, mirror allowed) of ``Y`` (n, 2)
    onto ``X`` (n, 2); returns the transformed ``Y``."""
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    U, _, Vt = np.linalg.svd((Y - my).T @ (X - mx))
    return (Y - my) @ (U @ Vt) + mx


def rms(E: np.ndarray) -> float:
    """RMS over robots of the 2-D errors ``E`` (n, 2) [m]."""
    return float(np.sqrt(np.mean(np.sum(E * E, axis=1))))


def nees(X: np.ndarray, C: np.ndarray, truth: np.ndarray) -> float:
    """Squared Mahalanobis distance of the aligned error with the gauge-free covariance."""
    e = (X - align_onto(X, truth)).reshape(-1)
    w, V = np.linalg.eigh(C)
    keep = w > 1e-9 * w.max()
    return float(np.sum((V[:, keep].T @ e) ** 2 / w[keep]))


def round_robin(n: int, t_end_s: float, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Exchange times [s] and robot indices: one exchange per slot, all pairs in turn (in a
    shuffled order, each with a random initiator)."""
    pairs = np.array(list(itertools.combinations(range(n), 2)))
    pairs = pairs[rng.permutation(len(pairs))]
    t = np.arange(0.0, t_end_s, SLOT_S)
    p = pairs[np.arange(t.size) % len(pairs)]
    flip = rng.random(t.size) < 0.5
    i = np.where(flip, p[:, 1], p[:, 0])
    j = np.where(flip, p[:, 0], p[:, 1])
    return t, i, j


def ranges(
    truth: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
    offsets: np.ndarray,
    sd: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Measured ranges [m] of exchanges with true positions ``truth`` (m, n, 2) at their
    times."""
    k = np.arange(truth.shape[0])
    d = np.linalg.norm(truth[k, i] - truth[k, j], axis=1)
    return d + offsets[i] + offsets[j] + sd * rng.standard_normal(d.size)


def smooth_team(n: int, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Smooth trajectories (m, n, 2) [m] at the times ``t_s``: robots on a 6-m circle, each
    on its own Lissajous curve (amplitudes 1-2 m, peak speed about 0.2 m/s)."""
    ang = 2 * np.pi * np.arange(n) / n
    centre = 6.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    amp = rng.uniform(1.0, 2.0, (n, 2))
    omega = 0.2 / amp * rng.uniform(0.7, 1.0, (n, 2))
    phase = rng.uniform(0, 2 * np.pi, (n, 2))
    return centre + amp * np.sin(omega * t_s[:, None, None] + phase)


def keyframe_random_walk(
    n: int, t_s: np.ndarray, config: PeerConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A team that moves exactly as the peer's model says: a random walk of intensity
    ``config.q_m2_s`` on the keyframe grid, the position at an exchange that of its nearest
    keyframe. Returns the positions at the times ``t_s`` (m, n, 2) and per keyframe."""
    ang = 2 * np.pi * np.arange(n) / n
    start = 6.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    keyframe = np.floor(t_s / config.step_s + 0.5).astype(int)
    steps = np.sqrt(config.q_m2_s * config.step_s) * rng.standard_normal((keyframe.max() + 1, n, 2))
    steps[0] = 0.0
    per_keyframe = start + np.cumsum(steps, axis=0)
    return per_keyframe[keyframe], per_keyframe


def at(truth_t_s: np.ndarray, truth: np.ndarray, t: float) -> np.ndarray:
    """True positions (n, 2) at the latest truth time ``<= t``."""
    return truth[np.searchsorted(truth_t_s, t + 1e-9) - 1]


# ---- accuracy ---------------------------------------------------------------------------


def test_static_square_without_offsets_is_exact():
    rng = np.random.default_rng(1)
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    t, i, j = round_robin(4, 20.0, rng)
    truth = np.repeat(square[None], t.size, axis=0)
    z = ranges(truth, i, j, np.zeros(4), 0.0, rng)
    ids = (3, 5, 8, 13)
    ids_arr = np.array(ids)
    for out_t in (np.arange(0.0, 20.0, 0.25), np.array([5.0, 17.0, 19.9])):
        out = smooth(ids, t, ids_arr[i], ids_arr[j], z, out_t)
        assert out, "the smoother never initialised"
        # all 6 pairs are in the window from the 6th exchange on (t = 0.25 s), not before
        assert out[0][0] >= t[5]
        for t_out, X, C in out:
            assert X.shape == (4, 2) and C.shape == (8, 8)
            err = np.abs(X - align_onto(X, square)).max()
            assert err < STATIC_TOL_M, (t_out, err)


def test_moving_team_recovers_the_offsets():
    n = 6
    offsets = np.array([0.1, 0.3, 0.0, 0.2, 0.15, 0.05])
    rng = np.random.default_rng(7)
    t, i, j = round_robin(n, 30.0, rng)
    truth = smooth_team(n, t, rng)
    out_t = np.arange(12.0, 30.0, 0.5)

    def error(true_offsets: np.ndarray, config: PeerConfig) -> float:
        z = ranges(truth, i, j, true_offsets, 0.0, rng)
        out = smooth(tuple(range(n)), t, i, j, z, out_t, config)
        assert len(out) == out_t.size
        return rms(np.concatenate([X - align_onto(X, at(t, truth, s)) for s, X, _ in out]))

    with_offsets = error(offsets, PeerConfig())
    assert with_offsets < OFFSETS_RMS_TOL_M
    # once estimated, the offsets cost (almost) nothing: the error is that of the motion
    # model (a random walk, exchanges at the nearest keyframe) with no offsets at all
    assert with_offsets < error(np.zeros(n), PeerConfig()) + OFFSETS_COST_TOL_M
    # the same run with the offsets held at 0 by their prior is much worse
    assert error(offsets, PeerConfig(offset_sd_m=1e-4)) > OFFSETS_MATTER_FACTOR * with_offsets


def test_missing_pair_initialises_after_a_full_lag():
    n = 5
    rng = np.random.default_rng(2)
    config = PeerConfig()
    places = np.array([[0.0, 0.0], [5.0, 0.5], [6.0, 5.0], [0.5, 6.0], [3.0, 2.5]])
    t, i, j = round_robin(n, 16.0, rng)
    keep = ~(((i == 0) & (j == 2)) | ((i == 2) & (j == 0)))  # this pair never ranges
    t, i, j = t[keep], i[keep], j[keep]
    truth = np.repeat(places[None], t.size, axis=0)
    z = ranges(truth, i, j, np.zeros(n), 0.0, rng)
    out = smooth(tuple(range(n)), t, i, j, z, np.arange(0.0, 16.0, 0.25), config)
    assert out
    assert out[0][0] >= t[0] + config.lag_s  # waited for the pair, then used shortest paths
    for _, X, _ in out:
        assert np.abs(X - align_onto(X, places)).max() < STATIC_TOL_M


def test_marginalisation_matches_the_batch_solution():
    # a well-determined team (7 robots, precise ranges, slow random walk) whose offsets must be
    # learned over the whole run: the fixed-lag smoother (lag 6 s) carries what it eliminates in
    # its marginal prior, so it must agree with the batch solution that keeps every keyframe
    n = 7
    rng = np.random.default_rng(4)
    config = PeerConfig(lag_s=6.0, q_m2_s=0.01, range_sd_m=0.02)
    t, i, j = round_robin(n, 20.0, rng)
    truth, _ = keyframe_random_walk(n, t, config, rng)
    truth = truth + rng.uniform(-2.0, 2.0, (1, n, 2))  # off the regular polygon
    z = ranges(truth, i, j, np.linspace(0.0, 0.3, n), config.range_sd_m, rng)
    out_t = np.arange(1.0, 20.0, 0.5)
    fixed_lag = smooth(tuple(range(n)), t, i, j, z, out_t, config)
    batch = smooth(tuple(range(n)), t, i, j, z, out_t, replace(config, lag_s=1e3))
    assert len(fixed_lag) == len(batch) == out_t.size
    for (_, Xf, Cf), (_, Xb, Cb) in zip(fixed_lag, batch, strict=True):
        assert np.abs(Xf - align_onto(Xf, Xb)).max() < BATCH_TOL_M  # frames may differ
        np.testing.assert_allclose(np.diag(Cf), np.diag(Cb), rtol=BATCH_COV_RTOL)


# ---- causality and gauge ------------------------------------------------------------------


def test_output_at_t_ignores_later_exchanges():
    n = 5
    rng = np.random.default_rng(3)
    t, i, j = round_robin(n, 16.0, rng)
    truth = smooth_team(n, t, rng)
    z = ranges(truth, i, j, np.full(n, 0.1), RANGE_SD_M, rng)
    # cut at an exchange time (the output there uses it), just before one (it does not), in
    # the middle of a slot, and after the window first slid
    cuts = [t[100], t[160] - 1e-9, t[230] + 0.02, t[300]]
    out_t = np.union1d(np.sort(rng.uniform(0.0, 16.0, 100)), cuts)
    full = smooth(tuple(range(n)), t, i, j, z, out_t)
    for cut in cuts:
        keep = t <= cut
        part = smooth(tuple(range(n)), t[keep], i[keep], j[keep], z[keep], out_t[out_t <= cut])
        assert part[-1][0] == cut
        for (ta, Xa, Ca), (tb, Xb, Cb) in zip(full, part, strict=False):
            assert ta == tb
            np.testing.assert_array_equal(Xa, Xb)
            np.testing.assert_array_equal(Ca, Cb)


def test_rigid_motion_of_the_truth_changes_nothing():
    n = 5
    rng = np.random.default_rng(11)
    t, i, j = round_robin(n, 15.0, rng)
    truth = smooth_team(n, t, rng)
    noise_seed = 5
    angle = 0.7
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moved = truth @ R.T + np.array([100.0, -50.0])
    out_t = np.arange(11.0, 15.0, 0.5)
    scores = []
    for world in (truth, moved):
        z = ranges(world, i, j, np.full(n, 0.05), RANGE_SD_M, np.random.default_rng(noise_seed))
        out = smooth(tuple(range(n)), t, i, j, z, out_t)
        scores.append(
            [
                (rms(X - align_onto(X, at(t, world, s))), nees(X, C, at(t, world, s)))
                for s, X, C in out
            ]
        )
    np.testing.assert_allclose(scores[0], scores[1], rtol=GAUGE_TOL, atol=GAUGE_TOL)


# ---- covariance ---------------------------------------------------------------------------


def gauge_directions(X: np.ndarray) -> np.ndarray:
    """Translations and rotation of a configuration (n, 2), as columns (2n, 3)."""
    c = X - X.mean(axis=0)
    G = np.zeros((2 * X.shape[0], 3))
    G[0::2, 0] = 1.0
    G[1::2, 1] = 1.0
    G[0::2, 2] = -c[:, 1]
    G[1::2, 2] = c[:, 0]
    return G


def test_covariance_is_gauge_free_and_consistent():
    n = 6
    config = PeerConfig()
    values = []
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed)
        t, i, j = round_robin(n, 32.0, rng)
        truth, per_keyframe = keyframe_random_walk(n, t, config, rng)
        separation = np.linalg.norm(per_keyframe[:, :, None] - per_keyframe[:, None], axis=-1)
        assert separation[:, ~np.eye(n, dtype=bool)].min() > 0.5  # the scenario is sane
        z = ranges(truth, i, j, rng.normal(0.0, 0.2, n), config.range_sd_m, rng)
        out = smooth(tuple(range(n)), t, i, j, z, np.arange(12.0, 32.0, 0.5), config)
        for s, X, C in out:
            np.testing.assert_allclose(C, C.T, atol=1e-12)
            w = np.linalg.eigvalsh(C)
            assert w[0] > -1e-9 * w[-1]  # positive semi-definite
            assert np.sum(w > 1e-6 * w[-1]) == 2 * n - 3  # exactly the gauge removed
            np.testing.assert_allclose(C @ gauge_directions(X), 0.0, atol=1e-9 * w[-1])
            keyframe = int(np.floor(s / config.step_s + 0.5))
            values.append(nees(X, C, per_keyframe[keyframe]))
    ratio = np.mean(values) / (2 * n - 3)
    assert NEES_BAND[0] < ratio < NEES_BAND[1], ratio


# ---- robustness -------------------------------------------------------------------------


def test_huber_kernel_resists_a_gross_outlier():
    n = 6
    rng = np.random.default_rng(21)
    t, i, j = round_robin(n, 22.0, rng)
    truth = smooth_team(n, t, rng)
    z = ranges(truth, i, j, np.full(n, 0.1), RANGE_SD_M, rng)
    bad = int(np.searchsorted(t, 15.0))
    out_t = np.arange(10.0, 22.0, 0.25)  # initialised well before the outlier
    after = out_t >= t[bad]

    def run(config: PeerConfig, outlier_m: float) -> list:
        z_bad = z.copy()
        z_bad[bad] += outlier_m
        return smooth(tuple(range(n)), t, i, j, z_bad, out_t, config)

    def mean_change(config: PeerConfig, outlier_m: float) -> float:
        """Mean over the outputs after the outlier of the RMS change it causes [m]."""
        clean, dirty = run(config, 0.0), run(config, outlier_m)
        pairs = zip(clean, dirty, strict=True)
        changes = [rms(Xd - align_onto(Xd, Xc)) for (_, Xc, _), (_, Xd, _) in pairs]
        return float(np.mean(np.array(changes)[after]))

    huber = mean_change(PeerConfig(), 5.0)
    clean = run(PeerConfig(), 0.0)
    own_error = rms(
        np.concatenate([X - align_onto(X, at(t, truth, s)) for s, X, _ in clean if s >= t[bad]])
    )
    assert huber < HUBER_TOL_M
    assert huber < HUBER_OWN_ERROR_FRACTION * own_error
    assert mean_change(PeerConfig(huber_k=1e6), 5.0) > LEAST_SQUARES_FACTOR * huber
    # bounded influence: ten times the outlier moves the estimate no more
    assert mean_change(PeerConfig(), 50.0) == pytest.approx(huber, rel=BOUNDED_INFLUENCE_RTOL)


# ---- input validation ---------------------------------------------------------------------


def valid_inputs() -> dict:
    return {
        "ids": (1, 2, 3),
        "t_s": np.array([0.0, 0.05, 0.1]),
        "i": np.array([1, 2, 3]),
        "j": np.array([2, 3, 1]),
        "range_m": np.array([1.0, 1.0, 1.0]),
        "out_t_s": np.array([0.1, 0.2]),
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"range_m": np.array([1.0, 1.0])}, "same length"),
        ({"i": np.array([1, 2])}, "same length"),
        ({"j": np.array([2, 3, 9])}, "not in the team"),
        ({"j": np.array([2, 3, 3])}, "i == j"),
        ({"t_s": np.array([0.0, 0.1, 0.05])}, "non-decreasing"),
        ({"out_t_s": np.array([0.2, 0.1])}, "increasing"),
        ({"out_t_s": np.array([0.1, 0.1])}, "increasing"),
        ({"range_m": np.array([1.0, np.nan, 1.0])}, "finite"),
        ({"t_s": np.array([0.0, np.inf, np.inf])}, "finite"),
        ({"out_t_s": np.array([0.1, np.nan])}, "finite"),
        ({"i": np.array([1.5, 2.0, 3.0])}, "integer"),
        ({"ids": (3, 2, 1)}, "sorted"),
        ({"ids": (1, 2)}, "at least 3"),
        ({"t_s": np.zeros((3, 1))}, "1-D"),
    ],
)
def test_invalid_inputs_are_refused(change, message):
    with pytest.raises(ValueError, match=message):
        smooth(**(valid_inputs() | change))


def test_valid_inputs_run():
    out = smooth(**valid_inputs())  # every pair ranged by t = 0.1 s: both times get output
    assert [t for t, _, _ in out] == [0.1, 0.2]


@pytest.mark.parametrize(
    "change", [{"q_m2_s": 0.0}, {"range_sd_m": -1.0}, {"lag_s": np.nan}, {"max_iterations": 0}]
)
def test_invalid_settings_are_refused(change):
    with pytest.raises(ValueError, match="PeerConfig"):
        PeerConfig(**change)
