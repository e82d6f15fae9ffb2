"""Known answers and invariances of classical MDS (Eq. 5)."""

import math

import numpy as np
import pytest
from helpers import distance_matrix, random_points
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator.alignment import align_least_squares, rotation_matrix
from rfloc_agent.estimator.mds import classical_mds

EXACT = 1e-9


seeds = st.integers(0, 2**32 - 1)


sizes = st.integers(3, 12)


angles = st.floats(-math.pi, math.pi)


def rotate(p, angle):
    return p @ rotation_matrix(angle)


@given(seeds, sizes)
def test_mds_of_exact_distances_recovers_points_after_rigid_alignment(seed, n):
    p = random_points(np.random.default_rng(seed), n)
    p = p - p[0]
    M = classical_mds(distance_matrix(p))
    aligned = align_least_squares(M, p, 0).positions
    np.testing.assert_allclose(aligned, p, atol=EXACT)


@given(seeds, sizes)
def test_mds_output_is_centred_and_preserves_distances(seed, n):
    p = random_points(np.random.default_rng(seed), n)
    M = classical_mds(distance_matrix(p))
    np.testing.assert_allclose(M.mean(axis=0), 0.0, atol=EXACT)
    np.testing.assert_allclose(distance_matrix(M), distance_matrix(p), atol=EXACT)


@given(seeds, sizes, angles, st.booleans())
def test_mds_is_invariant_to_rigid_motion_of_its_input(seed, n, angle, mirror):
    """MDS sees only distances: a moved, rotated or mirrored formation gives the same output."""
    p = random_points(np.random.default_rng(seed), n)
    q = rotate(p * ([-1.0, 1.0] if mirror else [1.0, 1.0]), angle) + [3.0, -7.0]
    np.testing.assert_allclose(
        classical_mds(distance_matrix(q)), classical_mds(distance_matrix(p)), atol=1e-8
    )


def test_mds_batch_equals_single(rng):
    G = np.stack([distance_matrix(random_points(rng, 6)) for _ in range(4)])
    batch = classical_mds(G)
    for k in range(4):
        np.testing.assert_array_equal(batch[k], classical_mds(G[k]))


def test_mds_sign_convention_largest_entry_positive(rng):
    M = classical_mds(distance_matrix(random_points(rng, 7)))
    for col in range(2):
        assert M[np.argmax(np.abs(M[:, col])), col] > 0


def test_mds_clips_negative_eigenvalues():
    # a non-Euclidean "triangle": 1, 1, 3 violates the triangle inequality
    G = np.array([[0, 1, 1], [1, 0, 3], [1, 3, 0.0]])
    assert np.all(np.isfinite(classical_mds(G)))


@pytest.mark.parametrize("shape", [(3,), (3, 4)])
def test_mds_rejects_non_square(shape):
    with pytest.raises(ValueError, match="square"):
        classical_mds(np.zeros(shape))
