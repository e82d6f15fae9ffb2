"""None"""

import math

import numpy as np
import pytest
import scipy.linalg

from radio_emulator.world.channel import Channel, ChannelConfig
from rfloc_agent.estimator.ranging import (
    LinkFilters,
    RangingConfig,
    process_noise,
    scalar_update,
    transition,
)
from rfloc_agent.wire.tdma import SLOT_S

TIGHT = 1e-12


def test_process_noise_known_answer():
    cfg = RangingConfig(accel_noise_m2_s3=2.0, rho0_walk_dbm2_s=0.5, alpha_walk_1_s=0.1)
    Q = process_noise(0.5, cfg)
    expected = np.zeros((4, 4))
    expected[0, 0] = 2.0 * 0.125 / 3
    expected[0, 1] = expected[1, 0] = 2.0 * 0.25 / 2
    expected[1, 1] = 1.0
    expected[2, 2] = 0.25
    expected[3, 3] = 0.05
    np.testing.assert_allclose(Q, expected, atol=TIGHT)


def _van_loan(dt: float, q: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """``F`` and ``Q`` of ``[d, d_dot]`` for ``d_dot' = -d_dot / tau + w``, ``E[w w'] = q``,
    by Van Loan's matrix exponential: an independent route to the closed form."""
    A = np.array([[0.0, 1.0], [0.0, -1.0 / tau]])
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[:2, 2:] = np.array([[0.0, 0.0], [0.0, q]])
    M[2:, 2:] = A.T
    E = scipy.linalg.expm(M * dt)
    F = E[2:, 2:].T
    return F, F @ E[:2, 2:]


@pytest.mark.parametrize(("tau", "dt"), [(3.0, 0.05), (3.0, 10.0), (0.7, 1.3), (1.0, 0.5)])
def test_singer_process_noise_and_transition_match_van_loan(tau, dt):
    cfg = RangingConfig(accel_noise_m2_s3=0.3, rate_time_constant_s=tau)
    F, Q = _van_loan(dt, 0.3, tau)
    a, b = transition(dt, cfg)
    np.testing.assert_allclose([[1.0, a], [0.0, b]], F, rtol=1e-12, atol=TIGHT)
    np.testing.assert_allclose(process_noise(dt, cfg)[:2, :2], Q, rtol=1e-9, atol=1e-16)


def test_singer_tends_to_constant_velocity_for_long_time_constants():
    cv, singer = RangingConfig(), RangingConfig(rate_time_constant_s=1e7)
    for dt in (0.05, 2.0):
        np.testing.assert_allclose(process_noise(dt, singer), process_noise(dt, cv), rtol=1e-5)
        np.testing.assert_allclose(transition(dt, singer), transition(dt, cv), rtol=1e-5)


def test_singer_spread_grows_linearly_and_the_rate_settles():
    """Over gaps much longer than tau the distance variance grows by q tau^2 per second and the
    rate's variance settles at q tau / 2 (the stationary variance of the rate)."""
    cfg = RangingConfig(accel_noise_m2_s3=0.3, rate_time_constant_s=2.0)
    q1, q2 = process_noise(100.0, cfg), process_noise(101.0, cfg)
    assert q2[0, 0] - q1[0, 0] == pytest.approx(0.3 * 2.0**2, rel=1e-9)
    assert q1[1, 1] == pytest.approx(0.3 * 2.0 / 2, rel=1e-12)


def test_singer_prediction_decays_the_rate():
    cfg = RangingConfig(rate_time_constant_s=2.0)
    f = LinkFilters(1, cfg)
    f.predict(0.0)
    f.update_tof(0, 5.0)
    f.x[0, 1] = 0.5
    P0 = f.P[0].copy()
    f.predict(2.0)
    a, b = 2.0 * (1 - math.exp(-1.0)), math.exp(-1.0)
    assert f.x[0, 0] == pytest.approx(5.0 - cfg.tof_bias_m + a * 0.5)
    assert f.x[0, 1] == pytest.approx(0.5 * b)
    F = np.eye(4)
    F[0, 1], F[1, 1] = a, b
    np.testing.assert_allclose(f.P[0], F @ P0 @ F.T + process_noise(2.0, cfg), rtol=1e-12)


def test_rate_time_constant_must_be_positive():
    with pytest.raises(ValueError, match="rate_time_constant_s"):
        RangingConfig(rate_time_constant_s=0.0)


def test_first_tof_initialises_with_bias_removed_and_priors():
    cfg = RangingConfig()
    f = LinkFilters(2, cfg)
    assert f.update_tof(1, 5.0)
    d, var = f.distances()
    assert d[1] == pytest.approx(5.0 - cfg.tof_bias_m, abs=TIGHT)
    assert var[1] == pytest.approx(cfg.tof_var_m2)
    assert var[0] == math.inf and d[0] == 0.0
    np.testing.assert_allclose(f.x[1, 2:], [cfg.prior_rho0_dbm, cfg.prior_alpha])


def test_rssi_before_initialisation_and_saturated_readings_are_skipped():
    f = LinkFilters(1, RangingConfig())
    assert not f.update_rssi(0, -60.0)
    f.update_tof(0, 3.0)
    assert not f.update_rssi(0, -35.0)
    assert not f.update_rssi(0, -97.0)
    assert f.update_rssi(0, -50.0)


def test_tof_update_is_the_scalar_kalman_formula():
    cfg = RangingConfig()
    f = LinkFilters(1, cfg)
    f.update_tof(0, 4.0)
    x0, P0 = f.x[0].copy(), f.P[0].copy()
    z = 4.5
    f.update_tof(0, z)
    H = np.array([1.0, 0, 0, 0])
    S = P0[0, 0] + cfg.tof_var_m2
    K = P0 @ H / S
    x1 = x0 + K * (z - x0[0] - cfg.tof_bias_m)
    P1 = P0 - np.outer(K, H @ P0)
    np.testing.assert_allclose(f.x[0], x1, atol=TIGHT)
    np.testing.assert_allclose(f.P[0], P1, atol=TIGHT)


def test_rssi_jacobian_matches_finite_differences():
    cfg = RangingConfig()
    f = LinkFilters(1, cfg)
    f.update_tof(0, 6.0)
    f.x[0] = [6.0, 0.1, -42.0, 1.7]
    x = f.x[0].copy()

    def h(s):
        return s[2] - 10 * s[3] * math.log10(s[0])

    eps = 1e-6
    numeric = np.array([(h(x + eps * e) - h(x - eps * e)) / (2 * eps) for e in np.eye(4)])
    P0 = f.P[0].copy()
    f.update_rssi(0, -55.0)
    # recover H from the gain: K S = P H'
    S_plus = numeric @ P0 @ numeric + cfg.rssi_total_var_dbm2
    K = P0 @ numeric / S_plus
    np.testing.assert_allclose(f.x[0], x + K * (-55.0 - h(x)), rtol=1e-7)


def test_joseph_update_keeps_covariance_symmetric_positive_definite(rng):
    x = np.zeros(4)
    A = rng.normal(size=(4, 4))
    P = A @ A.T + 0.1 * np.eye(4)
    for _ in range(200):
        H = rng.normal(size=4)
        scalar_update(x, P, float(rng.normal()), H, 1e-6)
        assert np.allclose(P, P.T, atol=1e-12)
        assert np.linalg.eigvalsh(P).min() > -1e-12


def test_gate_rejects_outliers():
    cfg = RangingConfig(gate_chi2=9.0)
    f = LinkFilters(1, cfg)
    f.update_tof(0, 5.0)
    before = f.x[0].copy()
    assert not f.update_tof(0, 50.0)
    np.testing.assert_array_equal(f.x[0], before)
    assert f.rejected == 1
    assert f.update_tof(0, 5.5)


def test_distance_is_clamped():
    cfg = RangingConfig()
    f = LinkFilters(1, cfg)
    f.update_tof(0, -3.0)
    assert f.distances()[0][0] == cfg.min_distance_m


def test_predict_backwards_is_an_error():
    f = LinkFilters(1, RangingConfig())
    f.predict(1.0)
    with pytest.raises(ValueError, match="backwards"):
        f.predict(0.5)


def test_constant_velocity_prediction():
    f = LinkFilters(1, RangingConfig())
    f.predict(0.0)
    f.update_tof(0, 5.0)
    f.x[0, 1] = 0.5
    f.predict(2.0)
    assert f.x[0, 0] == pytest.approx(5.0 - RangingConfig().tof_bias_m + 1.0)


# --- a single simulated link --------------------------------------------------------------
LEARN_SLOTS = 60 * 20 * 10  # 10 minutes of 50 ms slots
CONVERGED_S = 120.0


COVERAGE_2SIGMA_MIN = 0.90


def _simulate_link(seed: int):
    """One link with the paper's channel: RSSI every 0.25 s, ToF every 1 s, distance oscillating
    between 2 and 22 m (so that the path-loss parameters are observable)."""
    channel = Channel(ChannelConfig(), seed=seed)
    f = LinkFilters(1, RangingConfig())
    inside, n, est = 0, 0, []
    for k in range(LEARN_SLOTS):
        t = SLOT_S * k
        d = 12.0 + 10.0 * math.sin(2 * math.pi * t / 60.0)
        f.predict(t)
        if k % 20 == 0:
            r = channel.ranging(k, 1, 2, d)
            if r is not None:
                f.update_tof(0, r[0])
                f.update_rssi(0, r[1])
        elif k % 5 == 0:
            rssi = channel.broadcast(k, 2, 1, d)
            if rssi is not None:
                f.update_rssi(0, rssi)
        if t >= CONVERGED_S and f.initialised[0]:
            dist, var = f.distances()
            n += 1
            inside += abs(dist[0] - d) <= 2 * math.sqrt(var[0])
        est.append(f.x[0].copy())
    return f, inside / n


def test_single_link_learns_path_loss_and_is_calibrated():
    f, coverage = _simulate_link(seed=11)
    rho0, alpha = f.x[0, 2], f.x[0, 3]
    sd_rho0, sd_alpha = np.sqrt(f.P[0, 2, 2]), np.sqrt(f.P[0, 3, 3])
    # learned from priors -45 dBm and 2.0 to the channel's -39.70 dBm and 1.156
    assert abs(rho0 - ChannelConfig().rho0_dbm) < max(3 * sd_rho0, 1.5)
    assert abs(alpha - ChannelConfig().alpha) < max(3 * sd_alpha, 0.25)
    assert abs(alpha - ChannelConfig().alpha) < abs(2.0 - ChannelConfig().alpha) / 2
    assert coverage >= COVERAGE_2SIGMA_MIN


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


# ----------------------------------------------------- noise fitted online (noise_scale_window)
NOISE_SCALE_TOLERANCE = 0.15
"""Relative tolerance on the fitted noise scale from 200 innovations (the median's spread)."""


def test_the_noise_scale_is_fitted_to_the_innovations_median():
    """Innovations whose variance is a tenth of what the filter predicts at scale 1: the
    fitted scale comes out at 0.1, and a few wild readings do not move it."""
    config = RangingConfig(noise_scale_window=200)
    links = LinkFilters(1, config)
    rng = np.random.default_rng(3)
    unit_S = 0.5
    for k in range(200):
        y = rng.normal(0.0, np.sqrt(0.1 * unit_S))
        if k % 20 == 0:
            y = 5.0  # a non-line-of-sight reading
        links._fit_noise_scale(y, unit_S * links.noise_scale)
    assert links.noise_scale == pytest.approx(0.1, rel=NOISE_SCALE_TOLERANCE)


def test_the_noise_scale_stays_1_until_ten_innovations_and_within_its_bounds():
    config = RangingConfig(noise_scale_window=30, noise_scale_bounds=(0.05, 2.0))
    links = LinkFilters(1, config)
    for _ in range(9):
        links._fit_noise_scale(1e-6, 1.0)
    assert links.noise_scale == 1.0
    for _ in range(30):
        links._fit_noise_scale(1e-6, 1.0)
    assert links.noise_scale == 0.05
    for _ in range(30):
        links._fit_noise_scale(100.0, 1.0)
    assert links.noise_scale == 2.0
    with pytest.raises(ValueError, match="noise_scale_window"):
        RangingConfig(noise_scale_window=5)


def test_a_link_ranged_without_rssi_keeps_its_path_loss_prior_and_stays_finite():
    from rfloc_agent.estimator.core import AgentCore

    core = AgentCore(1, (1, 2, 3))
    c = core.config.ranging
    for slot in range(0, 60, 3):
        core.start_slot(slot, 0.05 * slot)
        core.on_range(2 + (slot // 3) % 2, 4.0 + c.tof_bias_m, None)
    x = core.links.x
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(core.links.P))
    np.testing.assert_array_equal(x[:, 2], c.prior_rho0_dbm)  # no RSSI: never updated
    np.testing.assert_array_equal(x[:, 3], c.prior_alpha)
    np.testing.assert_allclose(x[:, 0], 4.0, atol=1e-6)
