"""The ``improved`` profile: link fusion, weighted SMACOF, Fisher covariance, folds, censoring."""

import math

import numpy as np
import pytest
from conftest import distance_matrix, random_points
from hypothesis import given
from hypothesis import strategies as st

from radio_emulator.scenarios import build_runs
from radio_emulator.simulation import Simulation
from rfloc_agent.alignment import align_least_squares, rotation_matrix
from rfloc_agent.config import AgentConfig, RangingConfig
from rfloc_agent.core import AgentCore
from rfloc_agent.covariance import fisher_covariance, fisher_traces
from rfloc_agent.mds import classical_mds
from rfloc_agent.measurement import fold_spread_kernel, improved_measurement_kernel
from rfloc_agent.messages import Row
from rfloc_agent.ranging import LinkFilters
from rfloc_agent.rows import fuse
from rfloc_agent.smacof import smacof_kernel, stress_kernel, v_pinv_kernel, weighted_smacof
from rfloc_agent.tracker import PositionTracker, motion_variance

INF = math.inf
TIGHT = 1e-9
CRB_TOLERANCE = 0.1
"""Weighted SMACOF's error covariance is within 10 % of the bound at small noise."""
MC_TRIALS = 1500


def _weights(W):
    m = W.shape[0]
    w = np.zeros((m, m))
    off = ~np.eye(m, dtype=bool)
    w[off] = 1.0 / W[off]
    return w


# ------------------------------------------------------------------------------------- fusion
def test_fuse_is_inverse_variance_weighting_known_answer():
    D = np.array([[0.0, 10.0], [12.0, 0.0]])
    V = np.array([[0.0, 1.0], [3.0, 0.0]])
    G, W = fuse(D, V, np.zeros(2))
    assert G[0, 1] == G[1, 0] == pytest.approx(10.5, abs=TIGHT)  # (10*3 + 12*1) / 4
    assert W[0, 1] == W[1, 0] == pytest.approx(0.75, abs=TIGHT)  # 1*3 / 4
    assert G[0, 0] == W[1, 1] == 0.0


def test_fuse_ages_rows_and_keeps_the_known_direction():
    D = np.array([[0.0, 10.0, 4.0], [12.0, 0.0, 5.0], [0.0, 6.0, 0.0]])
    V = np.array([[0.0, 1.0, 0.5], [1.0, 0.0, INF], [INF, 2.0, 0.0]])
    G, W = fuse(D, V, np.array([0.0, 1.0, 0.0]))
    # row 1 aged: v = 1 + 1 = 2 against 1 -> W = 2/3, G = (10*2 + 12*1) / 3
    assert W[0, 1] == pytest.approx(2 / 3, abs=TIGHT)
    assert G[0, 1] == pytest.approx(32 / 3, abs=TIGHT)
    # link 0-2 known only from row 0, link 1-2 only from row 2
    assert (G[0, 2], W[0, 2]) == (4.0, 0.5)
    assert (G[1, 2], W[1, 2]) == (6.0, 2.0)
    assert np.array_equal(G, G.T) and np.array_equal(W, W.T)


def test_fuse_unknown_both_ways_stays_unknown_and_checks_shapes():
    D = np.zeros((2, 2))
    V = np.array([[0.0, INF], [INF, 0.0]])
    assert fuse(D, V, np.zeros(2))[1][0, 1] == INF
    with pytest.raises(ValueError, match="age_var"):
        fuse(D, V, np.zeros(3))
    with pytest.raises(ValueError, match="square"):
        fuse(np.zeros((2, 3)), V, np.zeros(2))


# ------------------------------------------------------------------------------------ SMACOF
@given(st.integers(0, 2**31), st.integers(3, 8))
def test_smacof_recovers_exact_distances(seed, n):
    rng = np.random.default_rng(seed)
    p = random_points(rng, n)
    G = distance_matrix(p)
    W = np.where(np.eye(n, dtype=bool), 0.0, rng.uniform(0.1, 2.0, (n, n)))
    W = np.maximum(W, W.T)
    X, stress = weighted_smacof(G, W, classical_mds(G))
    np.testing.assert_allclose(distance_matrix(X), G, atol=1e-5)
    assert stress < 1e-8


@given(st.integers(0, 2**31))
def test_smacof_never_raises_the_stress(seed):
    rng = np.random.default_rng(seed)
    n = 6
    G = distance_matrix(random_points(rng, n)) + np.triu(rng.normal(0, 0.5, (n, n)), 1)
    G = np.abs(np.triu(G, 1) + np.triu(G, 1).T)
    W = np.where(np.eye(n, dtype=bool), 0.0, 0.3)
    w = _weights(W)
    Vp = v_pinv_kernel(w)
    X = rng.normal(0, 5, (n, 2))
    last = stress_kernel(G, w, X)
    for _ in range(30):
        now = smacof_kernel(G, w, Vp, X, 1, 0.0)
        assert now <= last * (1 + 1e-12)
        last = now


def test_smacof_weights_follow_the_variances():
    # four robots on a square; one link reads 3 m too long but with a huge variance
    p = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
    G = distance_matrix(p)
    G[0, 2] = G[2, 0] = G[0, 2] + 3.0
    W = np.full((4, 4), 0.01)
    np.fill_diagonal(W, 0.0)
    W[0, 2] = W[2, 0] = 1e6
    X, _ = weighted_smacof(G, W, classical_mds(G))
    D = distance_matrix(X)
    off = ~np.eye(4, dtype=bool)
    off[0, 2] = off[2, 0] = False
    np.testing.assert_allclose(D[off], distance_matrix(p)[off], atol=1e-3)


def test_smacof_input_errors():
    with pytest.raises(ValueError, match="finite and > 0"):
        weighted_smacof(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        weighted_smacof(np.zeros((3, 3)), np.ones((3, 3)), np.zeros((4, 2)))


# ------------------------------------------------------------------------- Fisher covariance
def _reference_bound(X, W, self_index):
    """J^+ straight from DESIGN 6's definition, with numpy's pseudo-inverse."""
    m = X.shape[0]
    others = [i for i in range(m) if i != self_index]
    col = {r: 2 * k for k, r in enumerate(others)}
    J = np.zeros((2 * (m - 1), 2 * (m - 1)))
    for i in range(m):
        for j in range(i + 1, m):
            u = (X[i] - X[j]) / np.linalg.norm(X[i] - X[j])
            a = np.zeros(2 * (m - 1))
            if i in col:
                a[col[i] : col[i] + 2] = u
            if j in col:
                a[col[j] : col[j] + 2] = -u
            J += np.outer(a, a) / W[i, j]
    return np.linalg.pinv(J, rcond=1e-10)


@given(st.integers(0, 2**31), st.integers(3, 7), st.integers(0, 6))
def test_fisher_covariance_is_the_pseudo_inverse_of_design_6(seed, n, s):
    rng = np.random.default_rng(seed)
    s = s % n
    X = random_points(rng, n)
    W = rng.uniform(0.05, 1.0, (n, n))
    W = np.triu(W, 1) + np.triu(W, 1).T
    C = fisher_covariance(X, W, s)
    np.testing.assert_allclose(C, _reference_bound(X, W, s), atol=1e-8, rtol=1e-6)
    np.testing.assert_allclose(C, C.T, atol=1e-12)
    assert np.linalg.eigvalsh(C).min() > -1e-10


@given(st.integers(0, 2**31), st.floats(-math.pi, math.pi), st.floats(0.1, 10.0))
def test_fisher_covariance_rotates_with_the_geometry_and_scales_with_w(seed, angle, k):
    rng = np.random.default_rng(seed)
    X = random_points(rng, 5)
    X -= X[1]
    W = rng.uniform(0.05, 1.0, (5, 5))
    W = np.triu(W, 1) + np.triu(W, 1).T
    C = fisher_covariance(X, W, 1)
    R = rotation_matrix(angle)  # row vectors: x R
    big = np.kron(np.eye(4), R)
    np.testing.assert_allclose(fisher_covariance(X @ R, W, 1), big.T @ C @ big, atol=1e-9)
    np.testing.assert_allclose(fisher_covariance(X, k * W, 1), k * C, rtol=1e-8, atol=1e-12)


def test_fisher_covariance_prior_bounds_unseen_directions():
    # four robots on a line: the links see nothing across it
    X = np.array([[0.0, 0.0], [2.0, 0.0], [5.0, 0.0], [9.0, 0.0]])
    W = np.full((4, 4), 0.1)
    C = fisher_covariance(X, W, 0, prior_var_m2=4.0)
    across = C[1::2, 1::2].diagonal()  # y variances
    assert np.all(across > 0.5) and np.all(across <= 4.0 + TIGHT)
    along = C[0::2, 0::2].diagonal()
    assert np.all(along < 0.5)


def test_weighted_smacof_reaches_the_bound_where_classical_mds_does_not(rng):
    p = random_points(rng, 5)
    p -= p[0]
    G = distance_matrix(p)
    sigma = 0.05
    W = np.full((5, 5), sigma**2)
    np.fill_diagonal(W, 0.0)
    bound = np.trace(fisher_covariance(p, W, 0))
    err_w, err_c = [], []
    iu = np.triu_indices(5, 1)
    for _ in range(MC_TRIALS):
        noisy = G.copy()
        noisy[iu] += rng.normal(0, sigma, iu[0].size)
        noisy[(iu[1], iu[0])] = noisy[iu]
        M = classical_mds(noisy)
        X, _ = weighted_smacof(noisy, W, M)
        err_w.append((align_least_squares(X, p, 0).positions - p)[1:].reshape(-1))
        err_c.append((align_least_squares(M, p, 0).positions - p)[1:].reshape(-1))
    ratio_w = np.trace(np.cov(np.array(err_w).T)) / bound
    ratio_c = np.trace(np.cov(np.array(err_c).T)) / bound
    assert abs(ratio_w - 1.0) < CRB_TOLERANCE
    assert ratio_c > ratio_w


def test_fisher_traces_batch_matches_single(rng):
    X = np.stack([random_points(rng, 4) for _ in range(3)])
    W = np.full((3, 4, 4), 0.2)
    out = fisher_traces(X, W, 2)
    for k in range(3):
        C = fisher_covariance(X[k], W[k], 2)
        np.testing.assert_allclose(out[k], C.diagonal().reshape(-1, 2).sum(1), atol=1e-12)


# --------------------------------------------------------------------------------- the folds
def _fold_case(w_self_r):
    # self S, A and B on a vertical line, r just right of it: reflected, r is just left of it
    X = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [7.0, 1.0]])
    G = distance_matrix(X)
    W = np.full((4, 4), 0.01)
    np.fill_diagonal(W, 0.0)
    W[0, 3] = W[3, 0] = w_self_r
    w = _weights(W)
    out = np.zeros((6, 6))
    fold_spread_kernel(G, w, v_pinv_kernel(w), X - X.mean(0), 0.0, 0, 1.0, out)
    return out


def test_a_fold_the_links_cannot_rule_out_widens_the_covariance():
    spread = _fold_case(w_self_r=1e4)  # self's link to r says next to nothing
    r_block = spread[4:6, 4:6]
    # the fold moves r by about 2 m along x, weighted about 1/2
    assert r_block[0, 0] > 1.0
    assert abs(r_block[1, 1]) < 0.2 * r_block[0, 0]


def test_a_fold_the_links_rule_out_adds_nothing():
    assert np.abs(_fold_case(w_self_r=0.01)).max() == 0.0


def test_improved_measurement_aligns_to_the_reference_and_has_a_bound(rng):
    p = random_points(rng, 5)
    p -= p[2]
    G = distance_matrix(p)
    W = np.full((5, 5), 0.04)
    np.fill_diagonal(W, 0.0)
    angle = 0.7
    seen = p @ rotation_matrix(angle) * np.array([-1.0, 1.0])  # a rotated mirror image
    use = np.ones(5, dtype=bool)
    use[2] = False
    measured, Q, stress = improved_measurement_kernel(G, W, seen, use, 2, 100, 1e-9, 0.5, 0.0)
    np.testing.assert_allclose(measured, seen, atol=1e-6)
    assert stress < 1e-10
    prior = 0.25 * np.mean(G[np.triu_indices(5, 1)] ** 2)  # (0.5 x RMS distance)^2
    assert Q.shape == (8, 8) and np.all(np.isfinite(Q))
    np.testing.assert_allclose(
        np.trace(Q), np.trace(fisher_covariance(seen, W, 2, prior_var_m2=prior)), rtol=1e-9
    )


# ------------------------------------------------------------------------ tracker and motion
def test_motion_variance_grows_as_the_square_of_the_time_unmeasured():
    out = motion_variance(np.array([0, 1, 2, 3]), 0.1)
    np.testing.assert_allclose(out[:, 0], [0.0, 0.01, 0.03, 0.05], atol=TIGHT)
    # summed over the slots of a gap of a slots: (a * step)^2
    assert sum(motion_variance(np.array([a]), 0.1)[0, 0] for a in (1, 2, 3)) == pytest.approx(0.09)


def test_tracker_reset_replaces_the_selected_robots_only():
    t = PositionTracker(3, 0)
    t.reset(np.array([[0, 0], [1.0, 2.0], [3.0, 4.0]]), np.eye(4) * 0.5, np.ones(3, bool))
    selected = np.array([True, True, False])
    t.reset(np.array([[0, 0], [5.0, 6.0], [9.0, 9.0]]), np.eye(2) * 0.1, selected)
    np.testing.assert_allclose(t.positions, [[0, 0], [5, 6], [3, 4]])
    np.testing.assert_allclose(t.covariances()[1], np.eye(2) * 0.1)
    np.testing.assert_allclose(t.covariances()[2], np.eye(2) * 0.5)
    assert np.all(t.P[2:4, 4:6] == 0)


# -------------------------------------------------------------------------- RSSI censoring
def test_rssi_near_saturation_is_skipped_by_the_prediction_not_the_reading():
    config = RangingConfig(rssi_censor_margin_db=4.5)
    links = LinkFilters(1, config)
    links.predict(0.0)
    links.update_tof(0, 0.5 + config.tof_bias_m)  # 0.5 m: predicted about -33 dBm with priors
    assert not links.update_rssi(0, -40.0)  # an unsaturated reading, still skipped
    far = LinkFilters(1, config)
    far.predict(0.0)
    far.update_tof(0, 10.0 + config.tof_bias_m)  # predicted -65 dBm
    assert far.update_rssi(0, -60.0)
    plain = LinkFilters(1, RangingConfig())
    plain.predict(0.0)
    plain.update_tof(0, 0.5 + config.tof_bias_m)
    assert plain.update_rssi(0, -40.0)


def test_profile_defaults_and_overrides():
    assert AgentConfig(profile="improved").ranging.rssi_censor_margin_db == 4.5
    assert AgentConfig(profile="paper").ranging.rssi_censor_margin_db is None
    custom = RangingConfig.for_profile("improved", accel_noise_m2_s3=1.0)
    assert custom.rssi_censor_margin_db == 4.5 and custom.accel_noise_m2_s3 == 1.0
    with pytest.raises(ValueError, match="unknown profile"):
        RangingConfig.for_profile("best")
    with pytest.raises(ValueError, match="prior_sd_fraction"):
        AgentConfig(profile="improved", prior_sd_fraction=0.0)


# ---------------------------------------------------------------------------- the whole core
def test_improved_core_by_hand_gives_the_triangle_in_own_frame():
    core = AgentCore(1, (1, 2, 3), AgentConfig(profile="improved"), seed=0)
    bias = core.config.ranging.tof_bias_m
    SATURATED = -35.0  # skipped: the distances come from ToF and the rows alone
    core.start_slot(0, 0.0)
    core.on_range(2, 3.0 + bias, SATURATED)
    core.on_range(3, 4.0 + bias, SATURATED)
    core.on_row(Row(2, 0, (1, 2, 3), [3.0, 0.0, 5.0], [0.4, 0.0, 0.4]), SATURATED)
    core.on_row(Row(3, 0, (1, 2, 3), [4.0, 5.0, 0.0], [0.4, 0.4, 0.0]), SATURATED)
    est = core.finish_slot()
    assert est is not None and est.profile == "improved" and est.ids == (1, 2, 3)
    np.testing.assert_allclose(est.pos_m[0], [0.0, 0.0], atol=TIGHT)
    d = distance_matrix(est.pos_m)
    np.testing.assert_allclose([d[0, 1], d[0, 2], d[1, 2]], [3.0, 4.0, 5.0], atol=0.05)
    assert est.link_var_m2 is not None and est.link_var_m2.shape == (3, 3)
    for c in est.cov_m2[1:]:
        assert np.all(np.linalg.eigvalsh(c) > 0)


def test_improved_simulation_is_finite_and_deterministic():
    spec = build_runs("paper", 1, 20.0, seed=4)[0]

    def estimates():
        sim = Simulation(spec, AgentConfig(profile="improved"))
        out = []
        for k in range(400):
            out.extend(sim.step(k))
        return out

    a, b = estimates(), estimates()
    assert len(a) == len(b) > 1500
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.pos_m, y.pos_m) and np.array_equal(x.cov_m2, y.cov_m2)
        assert np.all(np.isfinite(x.pos_m)) and np.all(np.isfinite(x.cov_m2))
