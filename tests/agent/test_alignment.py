"""Known answers and invariances of the alignments: Eq. 6-9 and least squares."""

import math

import numpy as np
import pytest
from helpers import random_points
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator.alignment import align_least_squares, align_paper, rotation_matrix

EXACT = 1e-9


seeds = st.integers(0, 2**32 - 1)


angles = st.floats(-math.pi, math.pi)


def rotate(p, angle):
    return p @ rotation_matrix(angle)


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
