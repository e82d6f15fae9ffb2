"""Known answers and invariances of MDS (Eq. 5), the alignments (Eq. 6-9) and ellipses."""

import math

import numpy as np
import pytest
from conftest import distance_matrix, random_points
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.alignment import align_least_squares, align_paper, rotation_matrix
from rfloc_agent.ellipse import confidence_ellipse, coverage_probability
from rfloc_agent.mds import classical_mds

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


# --- Eq. 6-9 -----------------------------------------------------------------------------
@given(seeds, st.integers(3, 10), st.floats(-3.0, 3.0))
def test_paper_alignment_recovers_a_known_rotation(seed, n, angle):
    ref = random_points(np.random.default_rng(seed), n)
    ref = ref - ref[1]
    turned = rotate(ref, -angle) + [5.0, 2.0]  # undo the rotation, then translate
    result = align_paper(turned, ref, self_index=1)
    np.testing.assert_allclose(result.positions, ref, atol=EXACT)
    assert not result.mirrored


@given(seeds, st.integers(3, 10), st.floats(-3.0, 3.0))
def test_paper_alignment_recovers_a_known_mirror_image(seed, n, angle):
    ref = random_points(np.random.default_rng(seed), n)
    ref = ref - ref[0]
    mirrored = rotate(ref * [-1.0, 1.0], angle)
    result = align_paper(mirrored, ref, self_index=0)
    np.testing.assert_allclose(result.positions, ref, atol=EXACT)
    assert result.mirrored


def test_paper_alignment_known_answer_with_residual_rejection():
    """Four robots need rotations of 10, 12, 14 and 90 degrees: the 90-degree one is more than one
    (sample) standard deviation from the mean and is dropped, so alpha = 12 degrees."""
    deg = np.radians
    ref_angles = deg(np.array([30.0, 100.0, 200.0, 300.0]))
    need = deg(np.array([10.0, 12.0, 14.0, 90.0]))
    radii = np.array([2.0, 3.0, 4.0, 5.0])
    L = np.vstack([[0, 0], np.c_[radii * np.cos(ref_angles), radii * np.sin(ref_angles)]])
    m_ang = ref_angles - need
    M = np.vstack([[0, 0], np.c_[radii * np.cos(m_ang), radii * np.sin(m_ang)]])
    result = align_paper(M, L, self_index=0)
    assert not result.mirrored
    assert result.angle_rad == pytest.approx(deg(12.0), abs=1e-12)


def test_paper_alignment_uses_the_wrap_with_the_smaller_spread():
    """Rotations of 175, -175 and 180 degrees: in [-pi, pi) their mean would be near 60 degrees,
    in [0, 2 pi) they are 10 degrees apart around 180. Whichever robots the residual rejection
    drops, alpha stays within 5 degrees of 180."""
    deg = np.radians
    ref_angles = deg(np.array([0.0, 90.0, 200.0]))
    need = deg(np.array([175.0, -175.0, 180.0]))
    L = np.vstack([[0, 0], np.c_[np.cos(ref_angles), np.sin(ref_angles)] * [[2], [3], [4]]])
    m_ang = ref_angles - need
    M = np.vstack([[0, 0], np.c_[np.cos(m_ang), np.sin(m_ang)] * [[2], [3], [4]]])
    result = align_paper(M, L, self_index=0)
    assert not result.mirrored
    assert abs(np.mod(result.angle_rad, 2 * np.pi) - np.pi) <= np.radians(5.0)


def test_paper_alignment_batch_matches_single(rng):
    ref = random_points(rng, 5)
    ref -= ref[2]
    batch = np.stack([rotate(ref + rng.normal(0, 0.3, ref.shape), a) for a in (0.1, 2.0, -1.0)])
    together = align_paper(batch, ref, 2).positions
    for k in range(3):
        np.testing.assert_allclose(together[k], align_paper(batch[k], ref, 2).positions, atol=1e-15)


def test_paper_alignment_without_any_reference_only_translates(rng):
    M = random_points(rng, 4)
    result = align_paper(M, np.zeros((4, 2)), 3, use=np.zeros(4, dtype=bool))
    np.testing.assert_allclose(result.positions, M - M[3])


# --- least squares -------------------------------------------------------------------------
@given(seeds, st.integers(3, 10), angles, st.booleans())
def test_least_squares_recovers_rotation_and_mirror(seed, n, angle, mirror):
    ref = random_points(np.random.default_rng(seed), n)
    ref = ref - ref[0]
    moved = rotate(ref * ([-1.0, 1.0] if mirror else [1.0, 1.0]), angle) + [1.0, 1.0]
    result = align_least_squares(moved, ref, 0)
    np.testing.assert_allclose(result.positions, ref, atol=EXACT)
    assert bool(result.mirrored) == mirror


def test_least_squares_is_optimal_against_scipy_procrustes(rng):
    from scipy.linalg import orthogonal_procrustes

    ref = random_points(rng, 8)
    ref -= ref[0]
    noisy = rotate(ref, 0.7) + rng.normal(0, 0.5, ref.shape)
    noisy -= noisy[0]
    R, _ = orthogonal_procrustes(noisy, ref)
    ours = align_least_squares(noisy, ref, 0).positions
    assert np.sum((ours - ref) ** 2) == pytest.approx(np.sum((noisy @ R - ref) ** 2), rel=1e-12)


def test_least_squares_without_mirror_stays_proper(rng):
    ref = random_points(rng, 5)
    ref -= ref[0]
    result = align_least_squares(ref * [-1.0, 1.0], ref, 0, allow_mirror=False)
    assert not result.mirrored
    assert np.abs(result.positions - ref).max() > 0.1


# --- ellipses ------------------------------------------------------------------------------
def test_ellipse_of_diagonal_covariance():
    e = confidence_ellipse(np.diag([4.0, 1.0]), k=3)
    assert (e.semi_major_m, e.semi_minor_m, e.angle_rad) == pytest.approx((6.0, 3.0, 0.0))


def test_ellipse_of_rotated_covariance():
    R = rotation_matrix(np.radians(30.0)).T  # column-vector rotation by +30 degrees
    C = R @ np.diag([9.0, 0.25]) @ R.T
    e = confidence_ellipse(C, k=2)
    assert e.semi_major_m == pytest.approx(6.0)
    assert e.semi_minor_m == pytest.approx(1.0)
    assert e.angle_rad == pytest.approx(np.radians(30.0))


@pytest.mark.parametrize(
    "cov, message",
    [
        (np.eye(3), "shape"),
        ([[1, 2], [0, 1]], "symmetric"),
        ([[1, 0], [0, -1]], "semi-definite"),
        ([[np.nan, 0], [0, 1]], "finite"),
    ],
)
def test_ellipse_rejects_bad_covariance(cov, message):
    with pytest.raises(ValueError, match=message):
        confidence_ellipse(np.array(cov, dtype=float))


def test_coverage_probability_known_values():
    np.testing.assert_allclose(
        coverage_probability([1, 2, 3]), [0.3934693, 0.8646647, 0.9888910], atol=1e-7
    )


def test_ellipse_coverage_of_gaussian_samples(rng):
    C = np.array([[2.0, 0.8], [0.8, 1.0]])
    x = rng.multivariate_normal([0, 0], C, size=200_000)
    d2 = np.einsum("ij,jk,ik->i", x, np.linalg.inv(C), x)
    for k in (1, 2, 3):
        assert np.mean(d2 <= k * k) == pytest.approx(coverage_probability(k), abs=0.005)
