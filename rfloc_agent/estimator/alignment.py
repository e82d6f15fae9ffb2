"""Removing the rigid-motion ambiguity of MDS output (Eq. 6-9) and least-squares alignment.

Positions are row vectors, as in the paper: a rotation by ``alpha`` counter-clockwise is
``F = T @ [[cos a, sin a], [-sin a, cos a]]`` (Eq. 9). All functions accept a batch of
configurations ``(..., n, 2)`` and work on every member independently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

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


@njit
def _angle_spread_kernel(
    phi: NDArray[np.float64], m: int, ddof: int, wrapped: NDArray[np.float64]
) -> float:
    """Wrap ``phi[:m]`` into ``wrapped`` as ``[-pi, pi)`` or ``[0, 2 pi)``, whichever has the
    smaller standard deviation (the note under Eq. 9), and return that standard deviation."""
    if m - ddof < 1:
        for e in range(m):
            wrapped[e] = (phi[e] + math.pi) % TWO_PI - math.pi
        return 0.0
    mean_a = 0.0
    mean_b = 0.0
    for e in range(m):
        a = (phi[e] + math.pi) % TWO_PI - math.pi
        mean_a += a
        mean_b += phi[e] % TWO_PI
    mean_a /= m
    mean_b /= m
    var_a = 0.0
    var_b = 0.0
    for e in range(m):
        da = (phi[e] + math.pi) % TWO_PI - math.pi - mean_a
        db = phi[e] % TWO_PI - mean_b
        var_a += da * da
        var_b += db * db
    std_a = math.sqrt(var_a / (m - ddof))
    std_b = math.sqrt(var_b / (m - ddof))
    use_b = std_b < std_a
    for e in range(m):
        wrapped[e] = phi[e] % TWO_PI if use_b else (phi[e] + math.pi) % TWO_PI - math.pi
    return std_b if use_b else std_a


@njit
def align_paper_kernel(
    M: NDArray[np.float64],
    L: NDArray[np.float64],
    self_index: int,
    voters: NDArray[np.bool_],
    ddof: int,
    out: NDArray[np.float64],
    mirrored: NDArray[np.bool_],
    angle: NDArray[np.float64],
) -> None:
    """Eq. 6-9 for each configuration ``M[k]`` (n, 2) against ``L[k]``; writes the outputs."""
    b = M.shape[0]
    n = M.shape[1]
    m = 0
    for i in range(n):
        if voters[i]:
            m += 1
    phi = np.empty(m)
    phi_m = np.empty(m)
    w = np.empty(m)
    w_m = np.empty(m)
    for k in range(b):
        sx = M[k, self_index, 0]
        sy = M[k, self_index, 1]
        e = 0
        for i in range(n):
            if voters[i]:
                x = M[k, i, 0] - sx
                y = M[k, i, 1] - sy
                theta_l = math.atan2(L[k, i, 1], L[k, i, 0])
                phi[e] = theta_l - math.atan2(y, x)
                phi_m[e] = theta_l - math.atan2(y, -x)  # Eq. 6: mirror image along y
                e += 1
        std = _angle_spread_kernel(phi, m, ddof, w)
        std_m = _angle_spread_kernel(phi_m, m, ddof, w_m)
        keep_direct = std < std_m  # Eq. 7
        mean = 0.0
        mean_m = 0.0
        for e in range(m):
            mean += w[e]
            mean_m += w_m[e]
        if m > 0:
            mean /= m
            mean_m /= m
        # Residual rejection at one standard deviation in either hypothesis; Eq. 8 is the mean.
        total = 0.0
        kept = 0
        for e in range(m):
            if abs(w[e] - mean) > std or abs(w_m[e] - mean_m) > std_m:
                continue
            total += w[e] if keep_direct else w_m[e]
            kept += 1
        if kept == 0:
            total = 0.0
            for e in range(m):
                total += w[e] if keep_direct else w_m[e]
            kept = max(m, 1)
        alpha = total / kept if m > 0 else 0.0
        if m == 0:
            keep_direct = True
        c = math.cos(alpha)
        s = math.sin(alpha)
        flip = 1.0 if keep_direct else -1.0
        for i in range(n):
            x = flip * (M[k, i, 0] - sx)
            y = M[k, i, 1] - sy
            # Eq. 9: F = T [[cos a, sin a], [-sin a, cos a]]
            out[k, i, 0] = x * c - y * s
            out[k, i, 1] = x * s + y * c
        mirrored[k] = not keep_direct
        angle[k] = alpha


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
    if M.shape[-1] != 2 or L.shape[-2:] != (n, 2):
        raise ValueError(
            f"M and reference must have shapes (..., {n}, 2), got {M.shape}, {L.shape}"
        )
    if not 0 <= self_index < n:
        raise ValueError(f"self_index {self_index} out of range for {n} robots")
    voters = np.ones(n, dtype=bool) if use is None else np.asarray(use, dtype=bool).copy()
    voters[self_index] = False
    batch = np.broadcast_shapes(M.shape[:-2], L.shape[:-2])
    Mb = np.ascontiguousarray(np.broadcast_to(M, (*batch, n, 2)).reshape(-1, n, 2))
    Lb = np.ascontiguousarray(np.broadcast_to(L, (*batch, n, 2)).reshape(-1, n, 2))
    out = np.empty_like(Mb)
    mirrored = np.empty(Mb.shape[0], dtype=bool)
    angle = np.empty(Mb.shape[0])
    align_paper_kernel(Mb, Lb, self_index, voters, ddof, out, mirrored, angle)
    return Alignment(out.reshape(*batch, n, 2), mirrored.reshape(batch), angle.reshape(batch))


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


@njit
def alignment_rotation_kernel(X, aligned, self_index, mirrored):
    """The 2x2 map ``A`` (row vectors: ``aligned_i = (x_i - x_self) A``) that
    :func:`align_about_self_kernel` applied, recovered from one robot away from self."""
    A = np.eye(2)
    for i in range(X.shape[0]):
        dx = X[i, 0] - X[self_index, 0]
        dy = X[i, 1] - X[self_index, 1]
        if i != self_index and dx * dx + dy * dy > 1e-12:
            x = -dx if mirrored else dx
            # aligned = (x, dy) R(angle): solve for the angle
            angle = math.atan2(aligned[i, 1], aligned[i, 0]) - math.atan2(dy, x)
            c = math.cos(angle)
            s = math.sin(angle)
            A[0, 0] = c
            A[0, 1] = s
            A[1, 0] = -s
            A[1, 1] = c
            if mirrored:
                A[0, 0] = -c
                A[0, 1] = -s
            return A
    return A


@njit
def align_about_self_kernel(X, reference, use, self_index, out, allow_mirror=True):
    """Translate ``X`` (m, 2) so self is at the origin, then rotate it (or its mirror image,
    whichever fits better, if allowed) onto ``reference`` in least squares over the robots in
    ``use``; returns whether the mirror image was taken."""
    m = X.shape[0]
    sx = X[self_index, 0]
    sy = X[self_index, 1]
    a = 0.0
    b = 0.0
    am = 0.0
    bm = 0.0
    any_use = False
    for i in range(m):
        x = X[i, 0] - sx
        y = X[i, 1] - sy
        out[i, 0] = x
        out[i, 1] = y
        if use[i] and i != self_index:
            any_use = True
            lx = reference[i, 0]
            ly = reference[i, 1]
            a += x * lx + y * ly
            b += x * ly - y * lx
            am += -x * lx + y * ly  # mirror image: (-x, y)
            bm += -x * ly - y * lx
    if not any_use:
        return False
    mirrored = allow_mirror and math.hypot(am, bm) > math.hypot(a, b)
    angle = math.atan2(bm, am) if mirrored else math.atan2(b, a)
    c = math.cos(angle)
    s = math.sin(angle)
    for i in range(m):
        x = -out[i, 0] if mirrored else out[i, 0]
        y = out[i, 1]
        out[i, 0] = x * c - y * s
        out[i, 1] = x * s + y * c
    return mirrored
