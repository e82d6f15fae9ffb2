"""Keyed (counter-based) random numbers.

Every random draw in rfloc is a pure function of a key such as ``(seed, slot, src, dst, kind)``,
not of how many draws came before. Two processes that make the same draw get the same number,
whatever the order in which messages arrived. This is what lets a distributed run reproduce the
in-process simulator exactly (docs/design.md §7).

The generator is SplitMix64 (Steele, Lea and Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014) used in counter mode: the key is folded into a 64-bit stream id ``h``
and the ``i``-th value of the stream is ``mix64(h + (i + 1) * GOLDEN)``. A scalar path in pure
Python (fast for the handful of draws the radio makes per slot) and a vectorised numpy path
(for Monte-Carlo batches), both compiled with numba, draw the same values bit for bit.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

from rfloc_agent.estimator.jit import njit

_GOLDEN = 0x9E3779B97F4A7C15
_M1 = 0xBF58476D1CE4E5B9
_M2 = 0x94D049BB133111EB
_TWO_PI = 2.0 * math.pi
_INV_2_53 = 1.0 / float(1 << 53)


class DrawKind(enum.IntEnum):
    """What a draw is for; part of every key so that streams never overlap."""

    BROADCAST_DELIVERY = 1
    BROADCAST_RSSI = 2
    RANGING_DELIVERY = 3
    RANGING_TOF = 4
    RANGING_RSSI = 5
    MONTE_CARLO = 6
    TRAJECTORY = 7


@njit
def _mix64_kernel(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_M1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_M2)
    return z ^ (z >> np.uint64(31))


@njit
def _stream_id_kernel(key) -> np.uint64:  # key: tuple of int64
    h = np.uint64(0x243F6A8885A308D3)
    position = 0
    for k in key:
        if k < 0:
            raise ValueError("key elements must be non-negative integers")
        position += 1
        h = _mix64_kernel((h ^ np.uint64(k)) + np.uint64(_GOLDEN) * np.uint64(position))
    return h


@njit
def _to_unit_kernel(v: np.uint64) -> float:
    return np.float64(v >> np.uint64(11)) * _INV_2_53


@njit
def _uniform_kernel(key) -> float:
    return _to_unit_kernel(_mix64_kernel(_stream_id_kernel(key) + np.uint64(_GOLDEN)))


@njit
def _normal_kernel(key) -> float:
    h = _stream_id_kernel(key)
    u0 = _to_unit_kernel(_mix64_kernel(h + np.uint64(_GOLDEN)))
    u1 = _to_unit_kernel(_mix64_kernel(h + np.uint64(2) * np.uint64(_GOLDEN)))
    return math.sqrt(-2.0 * math.log1p(-u0)) * math.cos(_TWO_PI * u1)


def stream_id(*key: int) -> int:
    """Fold a key of non-negative integers (each below 2**63) into a 64-bit stream id.

    Parameters
    ----------
    *key : int
        Non-negative integers, e.g. ``(seed, slot, src, dst, kind)``.

    Returns
    -------
    int
        The stream id in ``[0, 2**64)``.
    """
    return int(_stream_id_kernel(tuple(map(int, key))))


def uniform(*key: int) -> float:
    """The first uniform value in ``[0, 1)`` of the stream ``key`` (scalar path)."""
    return float(_uniform_kernel(tuple(map(int, key))))


def normal(*key: int) -> float:
    """The first standard-normal value of the stream ``key`` (scalar path, Box-Muller)."""
    return float(_normal_kernel(tuple(map(int, key))))


@njit
def _fill_uniforms_kernel(h: np.uint64, out: NDArray[np.float64]) -> None:
    z = h
    for i in range(out.shape[0]):
        z = z + np.uint64(_GOLDEN)
        out[i] = _to_unit_kernel(_mix64_kernel(z))


@njit
def _fill_normals_kernel(h: np.uint64, out: NDArray[np.float64]) -> None:
    size = out.shape[0]
    pairs = (size + 1) // 2
    u = np.empty(2 * pairs)
    _fill_uniforms_kernel(h, u)
    for m in range(pairs):
        r = math.sqrt(-2.0 * math.log1p(-u[2 * m]))
        angle = _TWO_PI * u[2 * m + 1]
        out[2 * m] = r * math.cos(angle)
        if 2 * m + 1 < size:
            out[2 * m + 1] = r * math.sin(angle)


def uniforms(key: tuple[int, ...], size: int) -> NDArray[np.float64]:
    """The first ``size`` uniform values in ``[0, 1)`` of the stream ``key`` (vector path).

    Returns
    -------
    ndarray of shape (size,)
    """
    out = np.empty(size)
    _fill_uniforms_kernel(np.uint64(_stream_id_kernel(tuple(map(int, key)))), out)
    return out


def normals(key: tuple[int, ...], size: int) -> NDArray[np.float64]:
    """The first ``size`` standard-normal values of the stream ``key`` (vector path).

    Value ``2m`` is ``r_m cos(2 pi u_{2m+1})`` and value ``2m+1`` is ``r_m sin(2 pi u_{2m+1})``
    with ``r_m = sqrt(-2 ln(1 - u_{2m}))``, so ``normals(key, 1)[0] == normal(*key)``.

    Returns
    -------
    ndarray of shape (size,)
    """
    out = np.empty(size)
    _fill_normals_kernel(np.uint64(_stream_id_kernel(tuple(map(int, key)))), out)
    return out
