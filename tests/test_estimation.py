"""Rows and symmetrisation (Eq. 3-4), tracker (Eq. 10-15), Monte-Carlo covariance (Eq. 16-17)."""

import math

import numpy as np
import pytest
from conftest import distance_matrix, random_points

from rfloc_agent.covariance import perturbed_distances, sample_covariance
from rfloc_agent.rows import select_connected, symmetrise
from rfloc_agent.tracker import PositionTracker, paper_process_variance

INF = math.inf
TIGHT = 1e-12


def test_symmetrise_takes_the_direction_with_smaller_variance():
    D = np.array([[0, 1.0, 2.0], [1.5, 0, 3.0], [2.5, 3.5, 0]])
    V = np.array([[0, 0.1, 0.9], [0.2, 0, 0.5], [0.3, 0.4, 0]])
    G, W = symmetrise(D, V)
    np.testing.assert_array_equal(G, [[0, 1.0, 2.5], [1.0, 0, 3.5], [2.5, 3.5, 0]])
    np.testing.assert_array_equal(W, [[0, 0.1, 0.3], [0.1, 0, 0.4], [0.3, 0.4, 0]])


def test_symmetrise_ties_take_the_later_robots_entry_and_stay_symmetric():
    """Eq. 3 read for i < j: G(i, j) = D(i, j) only if V(i, j) < V(j, i), otherwise D(j, i); the
    lower triangle mirrors it (Eq. 3 applied literally to both triangles would be asymmetric on
    ties)."""
    D = np.array([[0, 1.0], [2.0, 0]])
    V = np.array([[0, 0.5], [0.5, 0]])
    G, _ = symmetrise(D, V)
    assert G[0, 1] == 2.0 and G[1, 0] == 2.0


def test_symmetrise_unknown_both_ways_stays_unknown():
    V = np.array([[0, INF, 0.1], [INF, 0, INF], [0.2, 0.3, 0]])
    _, W = symmetrise(np.ones((3, 3)), V)
    assert W[0, 1] == INF and W[1, 0] == INF
    assert W[1, 2] == 0.3


def test_symmetrise_shape_errors():
    with pytest.raises(ValueError, match="square"):
        symmetrise(np.zeros((2, 3)), np.zeros((2, 3)))


def test_select_connected_leaves_out_the_robot_with_most_unknown_links():
    W = np.full((5, 5), 0.1)
    np.fill_diagonal(W, 0)
    W[3, [0, 1, 4]] = W[[0, 1, 4], 3] = INF  # robot 3 unknown to three robots
    W[1, 4] = W[4, 1] = INF  # one more missing link: 1 or 4 must go
    sel = select_connected(W, self_index=0)
    np.testing.assert_array_equal(sel, [True, True, True, False, False])


def test_select_connected_never_drops_self():
    W = np.full((3, 3), INF)
    np.fill_diagonal(W, 0)
    sel = select_connected(W, self_index=2)
    np.testing.assert_array_equal(sel, [False, False, True])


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


def test_perturbed_distances_are_symmetric_clipped_and_zero_on_diagonal(rng):
    G = distance_matrix(random_points(rng, 5, spread=1.0))
    W = np.full((5, 5), 4.0)
    a = rng.normal(size=(50, 10))
    out = perturbed_distances(G, W, a)
    np.testing.assert_array_equal(out, out.transpose(0, 2, 1))
    assert np.all(out >= 0)
    assert np.all(out[:, range(5), range(5)] == 0)
    iu = np.triu_indices(5, 1)
    unclipped = G[iu] + 2.0 * a
    np.testing.assert_allclose(out[:, iu[0], iu[1]], np.maximum(unclipped, 0))


def test_perturbed_distances_shape_error():
    with pytest.raises(ValueError, match="shape"):
        perturbed_distances(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((2, 4)))


def test_sample_covariance_known_answer():
    runs = np.zeros((3, 2, 2))
    runs[:, 1] = [[1.0, 0.0], [2.0, 1.0], [3.0, 2.0]]
    Q = sample_covariance(runs, self_index=0)
    np.testing.assert_allclose(Q, [[1.0, 1.0], [1.0, 1.0]])


def test_independent_noise_gives_a_larger_covariance_than_one_scalar(rng):
    """Why A has independent entries (DESIGN 4.7): a single scalar only rescales the formation."""
    from rfloc_agent.alignment import align_least_squares
    from rfloc_agent.mds import classical_mds

    p = random_points(rng, 5)
    p -= p[0]
    G = distance_matrix(p)
    W = np.full((5, 5), 0.4)
    q = 2000
    indep = perturbed_distances(G, W, rng.normal(size=(q, 10)))
    scalar = perturbed_distances(G, W, np.repeat(rng.normal(size=(q, 1)), 10, axis=1))
    trace = []
    for batch in (indep, scalar):
        aligned = align_least_squares(classical_mds(batch), p, 0).positions
        trace.append(np.trace(sample_covariance(aligned, 0)))
    assert trace[0] > 3 * trace[1]
