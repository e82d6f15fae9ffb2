"""The team's rows and their symmetric link matrices: Eq. 3-4 (``paper``), inverse-variance
fusion with aging (``improved``), and the connected sub-team."""

import math

import numpy as np
import pytest

from rfloc_agent.estimator.rows import fuse, select_connected, symmetrise

INF = math.inf
TIGHT = 1e-12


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
