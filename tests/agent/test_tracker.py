"""The position tracker (Eq. 10-15): the paper's process noise, the Kalman update, and the
``improved`` reset and motion variance."""

import numpy as np
import pytest

from rfloc_agent.estimator.tracker import PositionTracker, motion_variance, paper_process_variance

TIGHT = 1e-12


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


def test_paper_process_variance_known_answer():
    """Eq. 13-14 for three robots on a right angle, n = 3."""
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    W = np.array([[0, 0.3, 0.6], [0.3, 0, 0.9], [0.6, 0.9, 0]])
    r = paper_process_variance(pos, np.ones(3, dtype=bool), W, n_team=3)
    u12 = np.array([3.0, -4.0]) / 5.0  # from robot 2 (index 2) to robot 1 (index 1)
    expected = (
        np.array(
            [
                [0.3 * 1 + 0.6 * 0, 0.3 * 0 + 0.6 * 1],
                [0.3 * 1 + 0.9 * abs(u12[0]), 0.3 * 0 + 0.9 * abs(u12[1])],
                [0.6 * 0 + 0.9 * abs(u12[0]), 0.6 * 1 + 0.9 * abs(u12[1])],
            ]
        )
        / 3
    )
    np.testing.assert_allclose(r, expected, atol=TIGHT)


def test_tracker_first_update_initialises_from_measurement():
    t = PositionTracker(3, self_index=0)
    z = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 4.0]])
    Q = np.diag([0.1, 0.2, 0.3, 0.4])
    t.update(z, Q, np.ones(3, dtype=bool))
    np.testing.assert_array_equal(t.positions, z)
    np.testing.assert_array_equal(t.P[2:, 2:], Q)
    assert t.known.all()


def test_tracker_update_is_the_kalman_formula(rng):
    t = PositionTracker(3, self_index=1)
    sel = np.ones(3, dtype=bool)
    z0 = np.array([[1.0, 2.0], [0.0, 0.0], [3.0, 4.0]])
    A = rng.normal(size=(4, 4))
    Q0 = A @ A.T + 0.1 * np.eye(4)
    t.update(z0, Q0, sel)
    t.predict(np.array([[0.5, 0.5], [0.0, 0.0], [0.2, 0.3]]))
    P = t.P[np.ix_([0, 1, 4, 5], [0, 1, 4, 5])].copy()
    x = t.positions[[0, 2]].reshape(-1).copy()
    z = np.array([[1.5, 2.5], [0.0, 0.0], [2.0, 4.5]])
    B = rng.normal(size=(4, 4))
    Q = B @ B.T + 0.1 * np.eye(4)
    t.update(z, Q, sel)
    K = P @ np.linalg.inv(P + Q)
    x_post = x + K @ (z[[0, 2]].reshape(-1) - x)
    P_post = (np.eye(4) - K) @ P
    np.testing.assert_allclose(t.positions[[0, 2]].reshape(-1), x_post, atol=1e-8)
    np.testing.assert_allclose(t.P[np.ix_([0, 1, 4, 5], [0, 1, 4, 5])], P_post, atol=1e-8)
    np.testing.assert_array_equal(t.positions[1], [0.0, 0.0])
    assert np.linalg.eigvalsh(t.P).min() > -1e-12


def test_tracker_partial_measurement_updates_only_selected_robots():
    t = PositionTracker(4, self_index=0)
    z = np.array([[0, 0], [1.0, 0], [0, 1.0], [1.0, 1.0]])
    t.update(z, 0.1 * np.eye(6), np.ones(4, dtype=bool))
    before = t.positions.copy()
    sel = np.array([True, True, True, False])
    t.update(z + 0.5, 0.1 * np.eye(4), sel)
    np.testing.assert_array_equal(t.positions[3], before[3])
    assert np.all(t.positions[1:3] != before[1:3])
