"""The slot's position measurement and its covariance, one kernel per profile.

``paper`` (Eq. 5-9 and 16-17):

``P_bar(k)`` is classical MDS of the symmetric distances ``G`` (Eq. 5), with the flip and rotation
removed against the tracker's previous state (Eq. 6-9). Its covariance ``Q`` is the sample
covariance of ``q`` Monte-Carlo MDS runs on ``G + A o H`` (Eq. 16-17), each aligned to ``P_bar(k)``
with the same Eq. 6-9 procedure ("adjust the robots positions to minimise the error with relation
to P_bar(k)"; the paper uses these words for Eq. 6-9).

The measurement and its runs share one batched MDS.

``improved``: weighted SMACOF (weights ``1/W``) started from classical MDS and from the previous
estimate, keeping the lower stress; least-squares rotation about self onto the previous estimate
with the mirror image chosen by residual; covariance from the Fisher information of the links at
the solution (no Monte-Carlo draws).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.alignment import (
    align_about_self_kernel,
    align_paper_kernel,
    alignment_rotation_kernel,
)
from rfloc_agent.estimator.covariance import (
    fisher_covariance_kernel,
    perturb_kernel,
    sample_covariance_kernel,
)
from rfloc_agent.estimator.jit import njit
from rfloc_agent.estimator.mds import mds_kernel
from rfloc_agent.estimator.smacof import smacof_kernel, v_pinv_kernel


@njit
def paper_measurement_kernel(
    G: NDArray[np.float64],
    W: NDArray[np.float64],
    a: NDArray[np.float64],
    reference: NDArray[np.float64],
    voters: NDArray[np.bool_],
    self_index: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Aligned MDS positions of a team and their Monte-Carlo covariance.

    Parameters
    ----------
    G, W : ndarray of shape (m, m)
        Symmetric distances [m] and their variances [m^2] (Eq. 3-4), all finite.
    a : ndarray of shape (q, m (m - 1) / 2)
        Standard-normal draws for the ``q`` Monte-Carlo runs (see
        :func:`rfloc_agent.estimator.covariance.perturbed_distances`).
    reference : ndarray of shape (m, 2)
        The tracker's previous positions, self at the origin [m].
    voters : ndarray of shape (m,), bool
        Robots whose reference is valid (self excluded). If none, the measurement is only
        translated.
    self_index : int
        Row of the estimating robot.

    Returns
    -------
    measured : ndarray of shape (m, 2)
        ``P_bar(k)`` [m], self at the origin.
    Q : ndarray of shape (2 (m - 1), 2 (m - 1))
        Covariance of the stacked positions of the robots other than self [m^2].
    """
    q = a.shape[0]
    m = G.shape[0]
    batch = np.empty((q + 1, m, m))
    batch[0] = G
    perturb_kernel(G, W, a, batch[1:])
    M = mds_kernel(batch, 2)
    aligned = np.empty((q + 1, m, 2))
    mirrored = np.empty(q + 1, dtype=np.bool_)
    angle = np.empty(q + 1)
    align_paper_kernel(
        M[:1], reference.reshape(1, m, 2), self_index, voters, 1, aligned[:1], mirrored, angle
    )
    measured = aligned[0].copy()
    everyone = np.ones(m, dtype=np.bool_)
    everyone[self_index] = False
    targets = np.empty((q, m, 2))
    for z in range(q):
        targets[z] = measured
    align_paper_kernel(
        M[1:], targets, self_index, everyone, 1, aligned[1:], mirrored[1:], angle[1:]
    )
    return measured, sample_covariance_kernel(aligned[1:], self_index)


FOLD_STRESS_MARGIN = 16.0
"""Alternative (folded) solutions whose stress exceeds the best by more than this are ignored:
their weight ``exp(-margin / 2)`` is below 0.04 %."""
FOLD_POLISH_ITERATIONS = 30
"""Most SMACOF iterations that settle a folded start into its local minimum."""
FOLD_POLISH_TOLERANCE = 1e-4
"""Relative stress decrease at which a folded start counts as settled."""
FOLD_SAME_MODE_M = 0.25
"""A settled fold within this of the chosen solution, or of a fold already counted, is the
same mode [m]."""
FOLD_NEIGHBOURS = 2
"""Each robot is folded across the lines through pairs of its this many nearest robots."""
FOLD_MAX_ROBOTS = 12
"""Teams of more robots are not searched for folds: each robot has links enough that its
folded alternatives hardly widen the ellipses, while the search (one SMACOF polish per robot)
was about half of the measurement's time (issue 12: on seed 1, 3 x 120 s, coverage at
1 / 2 / 3 sigma moved by at most 0.2 points and mean NEES by at most 0.03 at n = 15 and 20;
``docs/design.md`` §10)."""


@njit
def fold_spread_kernel(G, w, Vp, X, stress, self_index, fold_prior, out):
    """Add to ``out`` (2 (m - 1), 2 (m - 1)) the spread of the folded alternatives of ``X``.

    A robot whose distances to the rest are explained almost as well after reflecting it
    across the line through two nearby robots (a flip ambiguity: the links cannot tell the two
    sides apart) has a second likelihood mode. Each such alternative, settled by a few SMACOF
    iterations and translated so self is at the origin, enters with weight
    ``exp(-(stress_k - stress) / 2)`` (the likelihood ratio of the two least-squares fits) and
    adds ``pi_k d_k d_k'`` to the covariance, ``d_k`` its displacement from ``X`` and ``pi_k``
    its normalised weight: the second moment of the mixture about the chosen mode. Teams of
    fewer than 4 or more than :data:`FOLD_MAX_ROBOTS` robots add nothing.
    """
    m = X.shape[0]
    if m < 4 or m > FOLD_MAX_ROBOTS:
        return
    k_near = min(FOLD_NEIGHBOURS, m - 1)
    dist = np.empty(m)
    near = np.empty(k_near, dtype=np.int64)
    Y = np.empty((m, 2))
    Z = np.empty((m, 2))
    Xs = np.empty((m, 2))
    everyone = np.ones(m, dtype=np.bool_)
    for i in range(m):
        Xs[i, 0] = X[i, 0] - X[self_index, 0]
        Xs[i, 1] = X[i, 1] - X[self_index, 1]
    deltas = np.zeros((m * k_near * k_near, 2 * (m - 1)))
    weights = np.zeros(m * k_near * k_near)
    count = 0
    total = 1.0
    for r in range(m):
        if r == self_index:
            continue
        for j in range(m):
            dist[j] = math.hypot(X[j, 0] - X[r, 0], X[j, 1] - X[r, 1]) if j != r else np.inf
        order = np.argsort(dist)
        for c in range(k_near):
            near[c] = order[c]
        for p in range(k_near):
            for q in range(p + 1, k_near):
                a = near[p]
                b = near[q]
                ux = X[b, 0] - X[a, 0]
                uy = X[b, 1] - X[a, 1]
                uu = ux * ux + uy * uy
                if uu <= 1e-12:
                    continue
                Y[:, :] = X
                # reflect robot r across the line through a and b
                px = X[r, 0] - X[a, 0]
                py = X[r, 1] - X[a, 1]
                t = (px * ux + py * uy) / uu
                Y[r, 0] = X[a, 0] + 2.0 * t * ux - px
                Y[r, 1] = X[a, 1] + 2.0 * t * uy - py
                s_k = smacof_kernel(G, w, Vp, Y, FOLD_POLISH_ITERATIONS, FOLD_POLISH_TOLERANCE)
                excess = s_k - stress
                if excess > FOLD_STRESS_MARGIN:
                    continue
                # the displacement, the fold rotated onto X about self; a fold that settled
                # into X's mirror image is X itself once aligned to the reference
                align_about_self_kernel(Y, Xs, everyone, self_index, Z, True)
                e = 0
                far = 0.0
                for i in range(m):
                    if i == self_index:
                        continue
                    dx = Z[i, 0] - Xs[i, 0]
                    dy = Z[i, 1] - Xs[i, 1]
                    deltas[count, e] = dx
                    deltas[count, e + 1] = dy
                    far = max(far, math.hypot(dx, dy))
                    e += 2
                if far < FOLD_SAME_MODE_M:
                    continue  # it settled back into the chosen mode
                seen = False
                for k in range(count):
                    gap = 0.0
                    for i in range(0, 2 * (m - 1), 2):
                        gap = max(
                            gap,
                            math.hypot(
                                deltas[count, i] - deltas[k, i],
                                deltas[count, i + 1] - deltas[k, i + 1],
                            ),
                        )
                    if gap < FOLD_SAME_MODE_M:
                        seen = True
                        break
                if seen:
                    continue
                weights[count] = fold_prior * math.exp(-0.5 * max(excess, 0.0))
                total += weights[count]
                count += 1
    d = 2 * (m - 1)
    for k in range(count):
        pi = weights[k] / total
        for i in range(d):
            for j in range(d):
                out[i, j] += pi * deltas[k, i] * deltas[k, j]


@njit
def improved_measurement_kernel(
    G: NDArray[np.float64],
    W: NDArray[np.float64],
    reference: NDArray[np.float64],
    use: NDArray[np.bool_],
    self_index: int,
    max_iterations: int,
    tolerance: float,
    prior_fraction: float,
    fold_prior: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Weighted-least-squares positions of a team and their Cramér-Rao covariance.

    Parameters
    ----------
    G, W : ndarray of shape (m, m)
        Symmetric distances [m] and their variances [m^2], finite, ``W > 0`` off the diagonal.
    reference : ndarray of shape (m, 2)
        The previous estimate, self at the origin [m]: start and alignment target.
    use : ndarray of shape (m,), bool
        Robots whose reference is valid (self excluded). If every other robot's is, SMACOF
        also starts from the reference; if none is, the result is only translated.
    self_index : int
        Row of the estimating robot.
    max_iterations : int
    tolerance : float
        SMACOF stopping rule (:func:`rfloc_agent.estimator.smacof.weighted_smacof`).
    prior_fraction : float
        Standard deviation of the weak isotropic prior on each position for the covariance,
        as a fraction of the RMS of the distances ``G`` [-]
        (:func:`rfloc_agent.estimator.covariance.fisher_covariance`).
    fold_prior : float
        Prior weight of a folded alternative (:func:`fold_spread_kernel`).

    Returns
    -------
    measured : ndarray of shape (m, 2)
        Positions [m], self at the origin, aligned to ``reference``.
    Q : ndarray of shape (2 (m - 1), 2 (m - 1))
        Covariance of the stacked positions of the robots other than self [m^2]:
        ``J^+`` of :func:`rfloc_agent.estimator.covariance.fisher_covariance` at ``measured``.
    stress : float
        Weighted stress of the solution: a chi-square with ``m (m - 1) / 2 - (2 m - 3)``
        degrees of freedom when the variances are right.
    """
    m = G.shape[0]
    w = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            if i != j:
                w[i, j] = 1.0 / W[i, j]
    Vp = v_pinv_kernel(w)
    X = mds_kernel(G.reshape(1, m, m), 2)[0]
    stress = smacof_kernel(G, w, Vp, X, max_iterations, tolerance)
    warm = True
    for i in range(m):
        if i != self_index and not use[i]:
            warm = False
    if warm:
        Y = reference.copy()
        s_warm = smacof_kernel(G, w, Vp, Y, max_iterations, tolerance)
        if s_warm < stress:
            X = Y
            stress = s_warm
    measured = np.empty((m, 2))
    mirrored = align_about_self_kernel(X, reference, use, self_index, measured)
    square_sum = 0.0
    for i in range(m):
        for j in range(i + 1, m):
            square_sum += G[i, j] * G[i, j]
    prior_var = prior_fraction * prior_fraction * square_sum / (m * (m - 1) / 2)
    Q = fisher_covariance_kernel(measured, W, self_index, prior_var)
    # the folds are searched in SMACOF's own frame and their spread rotated like X
    spread = np.zeros_like(Q)
    fold_spread_kernel(G, w, Vp, X, stress, self_index, fold_prior, spread)
    R = alignment_rotation_kernel(X, measured, self_index, mirrored)
    for i in range(0, Q.shape[0], 2):
        for j in range(0, Q.shape[0], 2):
            Q[i : i + 2, j : j + 2] += R.T @ np.ascontiguousarray(spread[i : i + 2, j : j + 2]) @ R
    return measured, Q, stress
