"""Removing the rigid-motion ambiguity of MDS output (Eq. 6-9) and least-squares alignment.

Positions are row vectors, as in the paper: a rotation by ``alpha`` counter-clockwise is
``F = T @ [[cos a, sin a], [-sin a, cos a]]`` (Eq. 9). All functions accept a batch of
configurations ``(..., n, 2)`` and work on every member independently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

TWO_PI = 2.0 * np.pi

MIRROR_Y = np.array([-1.0, 1.0])
"""Eq. 6: ``M' = M diag(-1, 1)``, the mirror image along the y-axis."""


def rotation_matrix(alpha: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Row-vector rotation matrix of Eq. 9, ``[[cos a, sin a], [-sin a, cos a]]``.

    Returns
    -------
    ndarray of shape (..., 2, 2)
    """
    alpha = np.asarray(alpha, dtype=float)
    c, s = np.cos(alpha), np.sin(alpha)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


@dataclass(frozen=True)
class Alignment:
    """Result of aligning a batch of configurations.

    Attributes
    ----------
    positions : ndarray of shape (..., n, 2)
        Aligned positions, ``self`` at the origin [m].
    mirrored : ndarray of shape (...,), bool
        Whether the mirror image was chosen.
    angle_rad : ndarray of shape (...,)
        Counter-clockwise rotation applied after the optional mirror [rad].
    """

    positions: NDArray[np.float64]
    mirrored: NDArray[np.bool_]
    angle_rad: NDArray[np.float64]


def _wrapped_std(phi: NDArray[np.float64], ddof: int) -> tuple[NDArray, NDArray]:
    """Angles wrapped to ``[-pi, pi)`` or ``[0, 2 pi)``, whichever has the smaller std (Eq. 9 note).

    Returns the chosen angles ``(..., m)`` and their standard deviation ``(...,)``.
    """
    a = np.mod(phi + np.pi, TWO_PI) - np.pi
    b = np.mod(phi, TWO_PI)
    m = phi.shape[-1]
    if m - ddof < 1:
        zeros = np.zeros(phi.shape[:-1])
        return a, zeros
    std_a = a.std(axis=-1, ddof=ddof)
    std_b = b.std(axis=-1, ddof=ddof)
    use_b = std_b < std_a
    return np.where(use_b[..., None], b, a), np.where(use_b, std_b, std_a)


def align_paper(
    M: NDArray[np.float64],
    reference: NDArray[np.float64],
    self_index: int,
    use: NDArray[np.bool_] | None = None,
    ddof: int = 1,
) -> Alignment:
    """The paper's flip and rotation removal, Eq. 6-9, exactly as written.

    1. Translate so that robot ``self_index`` is at the origin.
    2. Form the mirror image ``M' = M diag(-1, 1)`` (Eq. 6).
    3. Per robot, the angle to the reference, ``phi = atan2(L) - atan2(M)`` and likewise
       ``phi'``; each set is taken wrapped to ``[-pi, pi)`` or ``[0, 2 pi)``, whichever has the
       smaller standard deviation.
    4. Keep ``M`` if ``std(phi) < std(phi')``, else ``M'`` (Eq. 7).
    5. Drop robots whose residual exceeds one standard deviation in either set,
       ``|phi_e - mean(phi)| > std(phi)`` or ``|phi'_e - mean(phi')| > std(phi')``; ``alpha`` is the
       least-squares angle of the rest, their mean (Eq. 8). If every robot is dropped, all are used.
    6. ``F = T R(alpha)`` (Eq. 9).

    The paper does not say which standard deviation it uses; ``ddof=1`` (the sample standard
    deviation, MATLAB's default) is assumed.

    Parameters
    ----------
    M : ndarray of shape (..., n, 2)
        MDS output [m].
    reference : ndarray of shape (..., n, 2)
        Reference positions ``L`` with robot ``self_index`` at the origin [m]; broadcasts
        against ``M``.
    self_index : int
        Row of the robot making the estimate.
    use : ndarray of shape (n,), bool, optional
        Robots whose reference is valid; others are aligned but do not vote. Self never votes.
    ddof : int
        Delta degrees of freedom of the standard deviations.

    Returns
    -------
    Alignment
    """
    M = np.asarray(M, dtype=float)
    L = np.asarray(reference, dtype=float)
    n = M.shape[-2]
    if L.shape[-2:] != (n, 2):
        raise ValueError(f"reference must have shape (..., {n}, 2), got {L.shape}")
    voters = np.ones(n, dtype=bool) if use is None else np.asarray(use, dtype=bool).copy()
    voters[self_index] = False
    Mc = M - M[..., self_index : self_index + 1, :]
    Mm = Mc * MIRROR_Y
    batch = np.broadcast_shapes(M.shape[:-2], L.shape[:-2])
    if not voters.any():
        Mc = np.broadcast_to(Mc, (*batch, n, 2)).copy()
        return Alignment(Mc, np.zeros(batch, dtype=bool), np.zeros(batch))
    theta_L = np.arctan2(L[..., voters, 1], L[..., voters, 0])
    phi, std_phi = _wrapped_std(theta_L - np.arctan2(Mc[..., voters, 1], Mc[..., voters, 0]), ddof)
    phi_m, std_phi_m = _wrapped_std(
        theta_L - np.arctan2(Mm[..., voters, 1], Mm[..., voters, 0]), ddof
    )
    # Eq. 7: the hypothesis whose robots need the most similar rotation.
    keep_direct = std_phi < std_phi_m
    # Residual rejection at one standard deviation, in either hypothesis.
    outlier = (np.abs(phi - phi.mean(axis=-1, keepdims=True)) > std_phi[..., None]) | (
        np.abs(phi_m - phi_m.mean(axis=-1, keepdims=True)) > std_phi_m[..., None]
    )
    chosen = np.where(keep_direct[..., None], phi, phi_m)
    kept = ~outlier
    none_kept = ~kept.any(axis=-1, keepdims=True)
    kept = kept | none_kept
    # Eq. 8: argmin_a sum (phi - a)^2 over the kept robots is their mean.
    alpha = (chosen * kept).sum(axis=-1) / kept.sum(axis=-1)
    T = np.where(keep_direct[..., None, None], Mc, Mm)
    F = T @ rotation_matrix(alpha)
    return Alignment(F, ~keep_direct, alpha)


def align_least_squares(
    M: NDArray[np.float64],
    reference: NDArray[np.float64],
    self_index: int,
    use: NDArray[np.bool_] | None = None,
    allow_mirror: bool = True,
) -> Alignment:
    """Least-squares rotation about self, mirror image allowed (orthogonal Procrustes).

    Translates ``M`` so robot ``self_index`` is at the origin, then finds the orthogonal ``R``
    (a rotation, or a reflection when ``allow_mirror``) minimising
    ``sum_i ||m_i R - l_i||^2`` over the robots in ``use``. In 2-D the optimum is closed form:
    with ``a = sum m.l`` and ``b = sum m x l`` the best rotation is ``atan2(b, a)`` and its fit
    improves with ``hypot(a, b)``; the mirror image ``M diag(-1, 1)`` is chosen when its
    ``hypot`` is larger.

    Parameters
    ----------
    M : ndarray of shape (..., n, 2)
        Positions to align [m].
    reference : ndarray of shape (..., n, 2)
        Target positions with robot ``self_index`` at the origin [m]; broadcasts against ``M``.
    self_index : int
        Row of the robot that stays at the origin.
    use : ndarray of shape (n,), bool, optional
        Robots that enter the fit (default all).
    allow_mirror : bool
        Whether a reflection may be chosen.

    Returns
    -------
    Alignment
    """
    M = np.asarray(M, dtype=float)
    L = np.asarray(reference, dtype=float)
    Mc = M - M[..., self_index : self_index + 1, :]
    w = np.ones(M.shape[-2]) if use is None else np.asarray(use, dtype=float)

    def fit(X: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        a = (w * (X[..., 0] * L[..., 0] + X[..., 1] * L[..., 1])).sum(axis=-1)
        b = (w * (X[..., 0] * L[..., 1] - X[..., 1] * L[..., 0])).sum(axis=-1)
        return np.arctan2(b, a), np.hypot(a, b)

    angle, score = fit(Mc)
    if allow_mirror:
        Mm = Mc * MIRROR_Y
        angle_m, score_m = fit(Mm)
        mirrored = score_m > score
        angle = np.where(mirrored, angle_m, angle)
        T = np.where(mirrored[..., None, None], Mm, Mc)
    else:
        mirrored = np.zeros(angle.shape, dtype=bool)
        T = Mc
    return Alignment(T @ rotation_matrix(angle), mirrored, angle)
