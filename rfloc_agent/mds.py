"""Classical multidimensional scaling (Eq. 5).

``M = MDS(G)``: double-centre the squared distances, ``B = -1/2 J (G o G) J`` with
``J = I - 11'/n``, and keep the two largest eigenpairs, ``M = V_2 sqrt(Lambda_2)``. Negative
eigenvalues (distances that no planar point set could have) are clipped to zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def classical_mds(G: NDArray[np.float64], dim: int = 2) -> NDArray[np.float64]:
    """Positions whose pairwise distances best match ``G`` in the classical-MDS sense.

    Deterministic: eigenvalues are taken in descending order and each eigenvector's sign is fixed
    so that its entry of largest magnitude is positive (as scikit-learn's ``svd_flip``).

    Parameters
    ----------
    G : ndarray of shape (..., n, n)
        Symmetric distance matrices [m] with zero diagonal; leading dimensions are a batch.
    dim : int
        Output dimension.

    Returns
    -------
    ndarray of shape (..., n, dim)
        Positions [m], centred on their centroid, up to rotation and reflection.
    """
    G = np.asarray(G, dtype=float)
    if G.ndim < 2 or G.shape[-1] != G.shape[-2]:
        raise ValueError(f"G must be square (..., n, n), got shape {G.shape}")
    n = G.shape[-1]
    if n < dim:
        raise ValueError(f"need at least {dim} points for {dim}-D MDS, got {n}")
    D2 = G * G
    row_mean = D2.mean(axis=-1, keepdims=True)
    col_mean = D2.mean(axis=-2, keepdims=True)
    grand_mean = row_mean.mean(axis=-2, keepdims=True)
    # B = -1/2 J (G o G) J
    B = -0.5 * (D2 - row_mean - col_mean + grand_mean)
    eigval, eigvec = np.linalg.eigh(B)  # ascending
    eigval = eigval[..., ::-1][..., :dim]
    eigvec = eigvec[..., :, ::-1][..., :, :dim]
    # Set the signs of eigenvectors to enforce deterministic output.
    largest = np.argmax(np.abs(eigvec), axis=-2, keepdims=True)
    signs = np.sign(np.take_along_axis(eigvec, largest, axis=-2))
    signs[signs == 0] = 1.0
    eigvec = eigvec * signs
    return eigvec * np.sqrt(np.maximum(eigval, 0.0))[..., None, :]
