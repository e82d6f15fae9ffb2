"""Confidence ellipses and their coverage probability."""

import numpy as np
import pytest

from rfloc_agent.alignment import rotation_matrix
from rfloc_agent.ellipse import confidence_ellipse, coverage_probability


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
