"""Confidence ellipses and their coverage probability."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.estimator.alignment import rotation_matrix
from rfloc_agent.estimator.ellipse import confidence_ellipse, coverage_probability, ellipse_axes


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


AXES_TOL = 1e-9
"""Closed form against eigh [m, rad]."""


def test_ellipse_axes_known_answers():
    R = rotation_matrix(np.radians(30.0)).T
    covs = np.stack([np.diag([4.0, 1.0]), np.diag([1.0, 4.0]), R @ np.diag([9.0, 0.25]) @ R.T])
    major, minor, angle = ellipse_axes(covs)
    np.testing.assert_allclose(major, [2.0, 2.0, 3.0], atol=AXES_TOL)
    np.testing.assert_allclose(minor, [1.0, 1.0, 0.5], atol=AXES_TOL)
    np.testing.assert_allclose(angle, [0.0, np.pi / 2, np.radians(30.0)], atol=AXES_TOL)


@given(
    st.floats(0.01, 100.0),
    st.floats(0.0, 1.0),
    st.floats(-np.pi / 2, np.pi / 2),
)
def test_ellipse_axes_equal_the_one_at_a_time_ellipse(major_var, ratio, angle):
    """Every covariance (not a circle, whose axis is any) gives confidence_ellipse's axes."""
    R = rotation_matrix(angle).T
    C = R @ np.diag([major_var, major_var * ratio * 0.99]) @ R.T
    one = confidence_ellipse(C, k=1)
    major, minor, got = ellipse_axes(C[None])
    assert major[0] == pytest.approx(one.semi_major_m, rel=1e-7, abs=AXES_TOL)
    assert minor[0] == pytest.approx(one.semi_minor_m, rel=1e-6, abs=1e-6)
    turn = (got[0] - one.angle_rad + np.pi / 2) % np.pi - np.pi / 2  # axes: modulo pi
    assert turn == pytest.approx(0.0, abs=1e-6)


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
