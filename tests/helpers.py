"""Helpers shared by the tests: geometry for the numerical ones, ROS 2 message definitions."""

from __future__ import annotations

import numpy as np


def random_points(rng: np.random.Generator, n: int, spread: float = 10.0) -> np.ndarray:
    """``n`` planar points with no two closer than 0.5 m (shape (n, 2))."""
    while True:
        p = rng.uniform(-spread, spread, size=(n, 2))
        d = np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        if d.min() > 0.5:
            return p


def distance_matrix(p: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances of points (n, 2), shape (n, n)."""
    return np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))


def inverse_variance_weights(W: np.ndarray) -> np.ndarray:
    """SMACOF weights ``1 / W`` off the diagonal, 0 on it (shape (m, m))."""
    m = W.shape[0]
    w = np.zeros((m, m))
    off = ~np.eye(m, dtype=bool)
    w[off] = 1.0 / W[off]
    return w


def ros2_msg_definitions(typename: str) -> dict[str, str]:
    """The .msg text of ``typename`` and of every type it uses, by type name
    (``pkg/msg/Name``), as rosbags has the Jazzy definitions: the first entry is
    ``typename``'s own."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    text, _ = store.generate_msgdef(typename, ros_version=2)
    main, *sections = text.split("=" * 80 + "\n")
    out = {typename: main}
    for section in sections:
        head, _, body = section.partition("\n")
        package, *_, name = head.removeprefix("MSG: ").strip().split("/")
        out[f"{package}/msg/{name}"] = body
    return out
