"""The slot's position measurement and its covariance (Eq. 5-9 and 16-17), in one kernel.

``P_bar(k)`` is classical MDS of the symmetric distances ``G`` (Eq. 5), with the flip and rotation
removed against the tracker's previous state (Eq. 6-9). Its covariance ``Q`` is the sample
covariance of ``q`` Monte-Carlo MDS runs on ``G + A o H`` (Eq. 16-17), each aligned to ``P_bar(k)``
with the same Eq. 6-9 procedure ("adjust the robots positions to minimise the error with relation
to P_bar(k)"; the paper uses these words for Eq. 6-9).

The measurement and its runs share one batched MDS.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rfloc_agent._jit import njit
from rfloc_agent.alignment import _align_paper_batch
from rfloc_agent.covariance import _perturb, _sample_covariance
from rfloc_agent.mds import _mds_batch


@njit
def paper_measurement(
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
        :func:`rfloc_agent.covariance.perturbed_distances`).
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
    _perturb(G, W, a, batch[1:])
    M = _mds_batch(batch, 2)
    aligned = np.empty((q + 1, m, 2))
    mirrored = np.empty(q + 1, dtype=np.bool_)
    angle = np.empty(q + 1)
    _align_paper_batch(
        M[:1], reference.reshape(1, m, 2), self_index, voters, 1, aligned[:1], mirrored, angle
    )
    measured = aligned[0].copy()
    everyone = np.ones(m, dtype=np.bool_)
    everyone[self_index] = False
    targets = np.empty((q, m, 2))
    for z in range(q):
        targets[z] = measured
    _align_paper_batch(
        M[1:], targets, self_index, everyone, 1, aligned[1:], mirrored[1:], angle[1:]
    )
    return measured, _sample_covariance(aligned[1:], self_index)
