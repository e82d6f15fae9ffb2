"""Confidence ellipses of 2-D position covariances (docs/design.md §4.8)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Ellipse:
    """The ``k``-sigma confidence ellipse ``{x : x' C^-1 x <= k^2}`` of a 2x2 covariance ``C``.

    Attributes
    ----------
    semi_major_m, semi_minor_m : float
        Semi-axes [m]: ``k sqrt(lambda_max)``, ``k sqrt(lambda_min)``.
    angle_rad : float
        Angle of the major axis from the x-axis, counter-clockwise, in ``(-pi/2, pi/2]`` [rad].
    k : float
        Scale in standard deviations. A 2-D Gaussian falls inside with probability
        ``1 - exp(-k^2 / 2)`` (39.3 %, 86.5 %, 98.9 % at 1, 2, 3).
    """

    semi_major_m: float
    semi_minor_m: float
    angle_rad: float
    k: float


def confidence_ellipse(cov_m2: NDArray[np.float64], k: float = 1.0) -> Ellipse:
    """Axes and orientation of the ``k``-sigma ellipse of a 2x2 covariance [m^2]."""
    C = np.asarray(cov_m2, dtype=float)
    if C.shape != (2, 2):
        raise ValueError(f"covariance must have shape (2, 2), got {C.shape}")
    if not np.all(np.isfinite(C)):
        raise ValueError("covariance must be finite")
    if abs(C[0, 1] - C[1, 0]) > 1e-9 * max(1.0, abs(C).max()):
        raise ValueError("covariance must be symmetric")
    if k < 0:
        raise ValueError(f"k must be >= 0, got {k}")
    eigval, eigvec = np.linalg.eigh(0.5 * (C + C.T))
    if eigval[0] < -1e-12 * max(1.0, eigval[1]):
        raise ValueError(f"covariance must be positive semi-definite, eigenvalues {eigval}")
    eigval = np.maximum(eigval, 0.0)
    major = eigvec[:, 1]
    angle = math.atan2(major[1], major[0])
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return Ellipse(k * math.sqrt(eigval[1]), k * math.sqrt(eigval[0]), angle, k)


def coverage_probability(k: float | NDArray[np.float64]):
    """Probability that a 2-D Gaussian falls inside its ``k``-sigma ellipse: ``1 - exp(-k^2/2)``."""
    return 1.0 - np.exp(-0.5 * np.asarray(k, dtype=float) ** 2)


def ellipse_axes(
    cov_m2: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The 1-sigma ellipses of many 2x2 covariances at once, in closed form.

    The ``k``-sigma ellipse of each has semi-axes ``k`` times these (as
    :func:`confidence_ellipse` gives them one at a time, without its checks: for drawing).

    Parameters
    ----------
    cov_m2 : ndarray, shape (n, 2, 2)
        Symmetric positive semi-definite covariances [m^2].

    Returns
    -------
    semi_major_m, semi_minor_m : ndarray, shape (n,)
        ``sqrt(lambda_max)``, ``sqrt(lambda_min)`` [m]; negative eigenvalues (rounding) count 0.
    angle_rad : ndarray, shape (n,)
        Angle of the major axis from the x-axis, counter-clockwise, in ``(-pi/2, pi/2]``
        [rad]: ``atan2(2 c_xy, c_xx - c_yy) / 2``.
    """
    C = np.asarray(cov_m2, dtype=float)
    a, b, d = C[:, 0, 0], 0.5 * (C[:, 0, 1] + C[:, 1, 0]), C[:, 1, 1]
    mean, half = 0.5 * (a + d), np.hypot(0.5 * (a - d), b)
    angle = 0.5 * np.arctan2(2.0 * b, a - d)
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    major = np.sqrt(np.maximum(mean + half, 0.0))
    minor = np.sqrt(np.maximum(mean - half, 0.0))
    return major, minor, angle
