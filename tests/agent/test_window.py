"""The windowed positions stage (rfloc_agent/estimator/window.py, docs/design.md §4.11)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfloc_agent.estimator.window import TrajectoryWindow, WindowConfig

SLOT_S = 0.05
TIGHT = 1e-9
POSITION_TOL_M = 0.02
"""Noise-free data: what is left once the window has converged."""
MOVING_TOL_M = 0.04
"""Noise-free moving team: what the motion prior's smoothing leaves (accelerations of 0.1 m/s^2
against the prior's q)."""
OFFSET_TOL_M = 0.08
"""The links' own errors take a share of the offsets that 20 s of motion cannot tell apart."""
NEES_BAND = (0.6, 1.6)
"""Mean NEES per degree of freedom of draws from the model itself (a consistency check, loose
for the draws' spread and the linearisation)."""


def team_paths(n: int, t: float, moving: bool = True) -> np.ndarray:
    """Smooth made-up paths (n, 2) [m] at ``t`` [s]: a spread-out team, each robot on its own
    ellipse (0.2-0.5 m/s), or standing still."""
    angle = np.arange(n) * 2 * math.pi / n
    base = np.stack([6 * np.cos(angle), 4 * np.sin(angle)], axis=1)
    if not moving:
        return base
    phase = np.arange(n, dtype=float)
    wiggle = np.stack([np.cos(0.3 * t + phase), np.sin(0.25 * t + 2 * phase)], axis=1)
    return base + 1.2 * wiggle


def aligned_error(P: np.ndarray, X: np.ndarray) -> float:
    """Mean distance [m] after the least-squares rigid alignment of ``P`` onto ``X``."""
    Pc, Xc = P - P.mean(0), X - X.mean(0)
    U, _, Vt = np.linalg.svd(Pc.T @ Xc)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return float(np.mean(np.linalg.norm(Pc @ R - Xc, axis=1)))


def run_team(
    n: int,
    offsets: np.ndarray,
    seconds: float,
    noise_sd: float = 0.0,
    moving: bool = True,
    config: WindowConfig | None = None,
    rng: np.random.Generator | None = None,
    outlier_at: int | None = None,
    link_errors: np.ndarray | None = None,
    start_error_m: float = 0.3,
    frame: tuple[np.ndarray, np.ndarray] | None = None,
    gap: tuple[float, float] | None = None,
):
    """One exchange per slot in round robin, the window solved every slot (but in ``gap``,
    ``(from, to)`` [s]); started at the truth (rotated and shifted by ``frame``) with noise;
    returns the window and, per solved slot after the first second, (truth, positions,
    covariance)."""
    config = config or WindowConfig()
    rng = rng or np.random.default_rng(0)
    prior = np.eye(n) * 0.04 + 0.05
    window = TrajectoryWindow(n, config, n * SLOT_S, prior, 0.02, 400)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    index = {p: k for k, p in enumerate(pairs)}
    out = []
    for slot in range(round(seconds / SLOT_S)):
        t = slot * SLOT_S
        a, b = pairs[slot % len(pairs)]
        X = team_paths(n, t, moving)
        z = np.linalg.norm(X[a] - X[b]) + offsets[a] + offsets[b] + noise_sd * rng.normal()
        if link_errors is not None:
            z += link_errors[index[(a, b)]]
        if slot == outlier_at:
            z += 5.0
        window.add(t, a, b, z)
        if slot == 20:
            start = X if frame is None else X @ frame[0].T + frame[1]
            window.initialise(t, start + rng.normal(0, start_error_m, X.shape), 4.0)
        if gap is not None and gap[0] <= t < gap[1]:
            continue
        if window.initialised and window.stale(t):
            window.initialise(t, X + rng.normal(0, start_error_m, X.shape), 4.0)
        if window.initialised:
            P, C = window.solve(t, max(noise_sd, 0.01) ** 2)
            if t >= 1.0:
                out.append((X, P, C))
    return window, out


def test_static_team_without_offsets_converges_to_its_shape():
    n = 4
    _, out = run_team(n, np.zeros(n), 12.0, moving=False)
    X, P, _ = out[-1]
    assert aligned_error(P, X) < POSITION_TOL_M


def test_moving_team_learns_its_offsets():
    """Seven robots moving: 21 links against 11 degrees of freedom of shape and 7 offsets, so
    that the offsets are told apart from the links' own errors, and the window finds them."""
    n = 7
    offsets = np.array([0.1, 0.3, 0.0, 0.2, 0.5, 0.05, 0.15])
    config = WindowConfig(max_iterations=3)
    window, out = run_team(n, offsets, 20.0, config=config)
    X, P, _ = out[-1]
    assert aligned_error(P, X) < MOVING_TOL_M
    np.testing.assert_allclose(window.offsets_m, offsets, atol=OFFSET_TOL_M)


def test_the_frame_does_not_matter():
    """A start rotated by 1 rad and shifted by (30, -20) m gives the same shape as the truth's
    own frame: relative ranges see neither."""
    n = 5
    c, s = math.cos(1.0), math.sin(1.0)
    R, shift = np.array([[c, -s], [s, c]]), np.array([30.0, -20.0])
    _, out_a = run_team(n, np.zeros(n), 12.0, noise_sd=0.05, frame=(R, shift))
    _, out_b = run_team(n, np.zeros(n), 12.0, noise_sd=0.05)
    (X, Pa, _), (_, Pb, _) = out_a[-1], out_b[-1]
    assert aligned_error(Pa, X) < MOVING_TOL_M + 0.05
    assert abs(aligned_error(Pa, X) - aligned_error(Pb, X)) < POSITION_TOL_M


def dense_normal_equations(window: TrajectoryWindow, t_s: float, var: float):
    """The window's normal equations built densely from their definition (module docstring of
    window.py): every unknown in one vector ``(o, c, X)``, every factor a row."""
    n, K, step = window.n, window.K, window.step_s
    t0 = (window.k_last - K + 1) * step
    keep = (window._t >= t0 - 1e-9) & (window._t <= t_s + 1e-9)
    N = window.border + window.Np
    x = np.concatenate([window.offsets_m, window.link_errors_m, window.X.ravel()])
    rows, res, wts = [], [], []
    held = (window._t[keep], window._a[keep], window._b[keep], window._z[keep])
    for te, a, b, z in zip(*held, strict=True):
        u = min(max((te - t0) / step, 0.0), K - 1.0)
        k = min(int(u), K - 2)
        u -= k
        pa = (1 - u) * window.X[k, a] + u * window.X[k + 1, a]
        pb = (1 - u) * window.X[k, b] + u * window.X[k + 1, b]
        d = np.linalg.norm(pa - pb)
        unit = (pa - pb) / d
        link = window._pair[a, b]
        err = d + window.offsets_m[a] + window.offsets_m[b] + window.link_errors_m[link] - z
        row = np.zeros(N)
        row[[a, b, n + link]] = 1.0
        for kk, w in ((k, 1 - u), (k + 1, u)):
            base = window.border + kk * 2 * n
            row[base + 2 * a : base + 2 * a + 2] += w * unit
            row[base + 2 * b : base + 2 * b + 2] -= w * unit
        huber = min(1.0, window.config.huber_k * math.sqrt(var) / max(abs(err), 1e-12))
        rows.append(row)
        res.append(err)
        wts.append(huber / var)
    J, r, w = np.array(rows), np.array(res), np.array(wts)
    H = J.T @ (J * w[:, None])
    H[window.border :, window.border :] += window._motion
    H[: window.border, : window.border] += window._F0
    g = J.T @ (w * r) + np.concatenate(
        [
            window._F0 @ (x[: window.border] - window._prior_mean),
            window._motion @ x[window.border :],
        ]
    )
    gauge = slice(window.border, window.border + 2 * n)
    H[gauge, gauge] += np.eye(2 * n) * window._gauge_information
    g[gauge] += (window.X[0].ravel() - window._anchor.ravel()) * window._gauge_information
    return H, g, x


def test_the_solve_is_the_dense_normal_equations_solved():
    """One Gauss-Newton step and the newest keyframes' covariance, against the normal equations
    built and inverted densely (4 robots, a 2-s window, noise and offsets; a posterior handed
    over as the offsets' prior)."""
    n, var = 4, 0.01
    config = WindowConfig(window_s=2.0, handover_every_s=1.0)
    window, _ = run_team(n, np.array([0.1, 0.3, 0.0, 0.2]), 6.0, 0.05, config=config)
    t = 6.0
    window.add(t, 0, 1, 7.0)
    window._advance(math.ceil(t / window.step_s - 1e-9))
    window._hand_over((window.k_last - window.K + 1) * window.step_s, t)
    assert np.abs(window._prior_mean).max() > 0.01  # a posterior is the prior
    H, g, x = dense_normal_equations(window, t, var)
    expected = x - np.linalg.solve(H, g)
    cov = np.linalg.inv(H)[-4 * n :, -4 * n :]
    u = float(np.clip(t / window.step_s - (window.k_last - 1), 0.0, 1.0))
    T = np.hstack([(1 - u) * np.eye(2 * n), u * np.eye(2 * n)])
    _, C = window.solve(t, var)
    got = np.concatenate([window.offsets_m, window.link_errors_m, window.X.ravel()])
    np.testing.assert_allclose(got, expected, atol=1e-9)
    np.testing.assert_allclose(C, T @ cov @ T.T, atol=1e-9)


def test_covariance_is_consistent_with_the_model():
    """Offsets, link errors and noise drawn from the window's own priors: the relative positions'
    errors are as large as their covariance says (NEES per degree of freedom near 1)."""
    n, noise = 5, 0.05
    rng = np.random.default_rng(11)
    nees = []
    for _ in range(6):
        offsets = rng.normal(0, 0.2, n) + rng.normal(0, math.sqrt(0.05))
        links = rng.normal(0, math.sqrt(0.02), n * (n - 1) // 2)
        config = WindowConfig(exchange_sd_m=noise)
        _, out = run_team(n, offsets, 16.0, noise, config=config, rng=rng, link_errors=links)
        for X, P, C in out[-100::10]:
            # relative to robot 0, the rotation about it removed by aligning to the truth
            rel_p, rel_x = P[1:] - P[0], X[1:] - X[0]
            T = np.zeros((2 * (n - 1), 2 * n))
            for j in range(1, n):
                T[2 * j - 2 : 2 * j, 2 * j : 2 * j + 2] = np.eye(2)
                T[2 * j - 2 : 2 * j, 0:2] = -np.eye(2)
            Crel = T @ C @ T.T
            r = np.empty(2 * (n - 1))
            r[0::2], r[1::2] = -rel_p[:, 1], rel_p[:, 0]
            r /= np.linalg.norm(r)
            Pr = np.eye(2 * (n - 1)) - np.outer(r, r)
            cross = rel_p[:, 0] * rel_x[:, 1] - rel_p[:, 1] * rel_x[:, 0]
            angle = math.atan2(float(cross.sum()), float(np.sum(rel_p * rel_x)))
            c, s = math.cos(angle), math.sin(angle)
            err = Pr @ ((rel_p @ np.array([[c, s], [-s, c]])) - rel_x).ravel()
            nees.append(err @ np.linalg.pinv(Pr @ Crel @ Pr, hermitian=True) @ err / (2 * n - 3))
    assert NEES_BAND[0] <= np.mean(nees) <= NEES_BAND[1], np.mean(nees)


def test_one_gross_outlier_barely_moves_the_positions():
    n = 5
    _, clean = run_team(n, np.zeros(n), 10.0, noise_sd=0.05, rng=np.random.default_rng(2))
    _, dirty = run_team(
        n, np.zeros(n), 10.0, noise_sd=0.05, rng=np.random.default_rng(2), outlier_at=150
    )
    X, P_clean, _ = clean[-40]
    _, P_dirty, _ = dirty[-40]
    assert aligned_error(P_dirty, X) - aligned_error(P_clean, X) < 0.02


def test_memory_is_bounded_by_the_capacity():
    window = TrajectoryWindow(3, WindowConfig(), 0.15, np.eye(3) * 0.05, 0.02, capacity=10)
    for k in range(100):
        window.add(k * SLOT_S, 0, 1 + k % 2, 3.0)
    assert window.count == 10 and window._t.size == 10
    assert window.held(90 * SLOT_S) == 10 and window.held(95 * SLOT_S) == 5
    window.add(100 * SLOT_S, 0, 1, math.nan)  # a bad number is never held
    window.add(100 * SLOT_S, 1, 1, 3.0)
    assert window.held(95 * SLOT_S) == 5


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"window_s": 0.0}, "window_s must be > 0"),
        ({"step_s": -1.0}, "step_s must be > 0"),
        ({"accel_psd_m2_s3": 0.0}, "accel_psd_m2_s3 must be > 0"),
        ({"speed_sd_m_s": 0.0}, "speed_sd_m_s must be > 0"),
        ({"exchange_sd_m": 0.0}, "exchange_sd_m must be > 0"),
        ({"huber_k": 0.0}, "huber_k must be > 0"),
        ({"max_iterations": 0}, "max_iterations must be >= 1"),
        ({"min_robots": 2}, "min_robots must be >= 3"),
        ({"tolerance_m": -1.0}, "tolerance_m must be >= 0"),
        ({"misfit_s": 0.0}, "misfit_s must be > 0"),
        ({"misfit_max": 0.0}, "misfit_max must be > 0"),
        ({"handover_every_s": 0.0}, "handover_every_s must be > 0"),
        ({"offset_walk_m2_s": -1e-4}, "offset_walk_m2_s must be >= 0"),
        ({"link_walk_m2_s": -1e-4}, "link_walk_m2_s must be >= 0"),
    ],
)
def test_bad_config_is_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        WindowConfig(**fields)


def test_solving_before_initialising_is_refused():
    window = TrajectoryWindow(3, WindowConfig(), 0.15, np.eye(3) * 0.05, 0.02, capacity=10)
    with pytest.raises(RuntimeError, match="initialise"):
        window.solve(1.0, 0.01)


def test_a_robot_without_exchanges_keeps_its_place_with_a_wide_variance():
    """Only the priors hold it: its variance is the gauge's and the motion's over the window,
    metres squared, ten times that of a ranged robot relative to another (whose variance, in
    the window's gauge, still holds the team's rotation)."""
    n = 5
    window = TrajectoryWindow(n, WindowConfig(), n * SLOT_S, np.eye(n) * 0.05, 0.02, 400)
    X = team_paths(n, 0.0, moving=False)
    pairs = [(a, b) for a in range(n - 1) for b in range(a + 1, n - 1)]  # none with robot 4
    variances = []
    for slot in range(200):
        t = slot * SLOT_S
        a, b = pairs[slot % len(pairs)]
        window.add(t, a, b, float(np.linalg.norm(X[a] - X[b])))
        if slot == 10:
            window.initialise(t, X, 4.0)
        if window.initialised:
            P, C = window.solve(t, 0.01)
            variances.append((C[8, 8] + C[9, 9], C[2, 2] - 2 * C[0, 2] + C[0, 0]))
    assert np.isfinite(P).all() and np.linalg.norm(P[4] - X[4]) < 1e-6
    alone, ranged = variances[-1]
    assert alone > 1.0 and alone > 10 * ranged


def test_a_gap_longer_than_the_window_starts_it_again():
    """Unsolved for longer than the window (a robot cut off, an agent behind), it is stale and
    starts again; the estimate after the gap is as good as before it."""
    n = 5
    _, out = run_team(n, np.zeros(n), 30.0, noise_sd=0.05, gap=(8.0, 20.0))
    before = [aligned_error(P, X) for X, P, _ in out if True][:100]
    after = [aligned_error(P, X) for X, P, _ in out][-100:]
    assert np.mean(after) < np.mean(before) + POSITION_TOL_M


def test_solve_times_never_go_back():
    window = TrajectoryWindow(3, WindowConfig(), 0.15, np.eye(3) * 0.05, 0.02, capacity=10)
    window.add(0.0, 0, 1, 3.0)
    window.initialise(1.0, team_paths(3, 0.0), 4.0)
    window.solve(1.0, 0.01)
    with pytest.raises(ValueError, match="must not go back"):
        window.solve(0.5, 0.01)


def test_misfit_is_the_median_residual_of_the_newest_exchanges_in_sigmas():
    """Known answer: a static team started at the truth, every exchange of the last
    ``misfit_s`` read 3 sigma long and the older ones 20 sigma short: the misfit is 3 (the
    residuals before the step, the older exchanges not counted)."""
    n, sd = 5, 0.05
    X = team_paths(n, 0.0, moving=False)
    window = TrajectoryWindow(n, WindowConfig(), n * SLOT_S, np.eye(n) * 0.05, 0.02, 400)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    t_end = 99 * SLOT_S
    for slot in range(100):
        t = slot * SLOT_S
        a, b = pairs[slot % len(pairs)]
        error = 3 * sd if t > t_end - window.config.misfit_s else -20 * sd
        window.add(t, a, b, float(np.linalg.norm(X[a] - X[b])) + error)
    window.initialise(t_end, X, 4.0)
    window.solve(t_end, sd * sd)
    assert window.misfit == pytest.approx(3.0, abs=TIGHT)


def test_a_posterior_is_handed_over_only_once_the_window_has_left_its_exchanges(monkeypatch):
    """The prior of every solve comes from a posterior kept at or before the window's start:
    no exchange counts twice. A moving team's offsets and positions come out closer to the
    truth with the hand-over than with every window starting from the configured priors."""
    n = 5
    offsets = np.array([0.1, 0.3, 0.0, 0.2, 0.5])
    handed = []
    original = TrajectoryWindow._hand_over

    def spy(self, t0, t_s):
        original(self, t0, t_s)
        handed.append((self._prior_t, t0))

    monkeypatch.setattr(TrajectoryWindow, "_hand_over", spy)
    results = {}
    for every in (2.5, None):
        window, out = run_team(n, offsets, 40.0, 0.05, config=WindowConfig(handover_every_s=every))
        offset_error = float(np.abs(window.offsets_m - offsets).max())
        position_error = float(np.mean([aligned_error(P, X) for X, P, _ in out[-200:]]))
        results[every] = (offset_error, position_error)
    assert all(prior_t < t0 for prior_t, t0 in handed)  # the window holds t >= t0
    assert any(math.isfinite(prior_t) for prior_t, _ in handed)  # it did hand over
    (offset_on, position_on), (offset_off, position_off) = results[2.5], results[None]
    assert offset_on < offset_off and position_on < position_off
