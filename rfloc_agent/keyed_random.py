"""Keyed (counter-based) random numbers.

Every random draw in rfloc is a pure function of a key such as ``(seed, slot, src, dst, kind)``,
not of how many draws came before. Two processes that make the same draw get the same number,
whatever the order in which messages arrived. This is what lets a distributed run reproduce the
in-process simulator exactly (DESIGN section 7).

The generator is SplitMix64 (Steele, Lea and Flood, "Fast splittable pseudorandom number
generators", OOPSLA 2014) used in counter mode: the key is folded into a 64-bit stream id ``h``
and the ``i``-th value of the stream is ``mix64(h + (i + 1) * GOLDEN)``. A scalar path in pure
Python (fast for the handful of draws the radio makes per slot) and a vectorised numpy path
(for Monte-Carlo batches) draw the same uniforms bit for bit; their normals agree to within an
ulp or two (libm and numpy may round ``log``/``cos`` differently), so each kind of draw always
uses one path.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

_MASK = (1 << 64) - 1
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


def _mix64(z: int) -> int:
    z = ((z ^ (z >> 30)) * _M1) & _MASK
    z = ((z ^ (z >> 27)) * _M2) & _MASK
    return z ^ (z >> 31)


def stream_id(*key: int) -> int:
    """Fold a key of non-negative integers into a 64-bit stream id.

    Parameters
    ----------
    *key : int
        Non-negative integers, e.g. ``(seed, slot, src, dst, kind)``.

    Returns
    -------
    int
        The stream id in ``[0, 2**64)``.
    """
    h = 0x243F6A8885A308D3
    for position, k in enumerate(key):
        k = int(k)
        if k < 0:
            raise ValueError(f"key elements must be non-negative integers, got {k} at {position}")
        h = _mix64((h ^ (k & _MASK) ^ (k >> 64)) + _GOLDEN * (position + 1) & _MASK)
    return h


def uniform(*key: int) -> float:
    """The first uniform value in ``[0, 1)`` of the stream ``key`` (scalar path)."""
    v = _mix64((stream_id(*key) + _GOLDEN) & _MASK)
    return (v >> 11) * _INV_2_53


def normal(*key: int) -> float:
    """The first standard-normal value of the stream ``key`` (scalar path, Box-Muller)."""
    h = stream_id(*key)
    u0 = (_mix64((h + _GOLDEN) & _MASK) >> 11) * _INV_2_53
    u1 = (_mix64((h + 2 * _GOLDEN) & _MASK) >> 11) * _INV_2_53
    return math.sqrt(-2.0 * math.log1p(-u0)) * math.cos(_TWO_PI * u1)


def uniforms(key: tuple[int, ...], size: int) -> NDArray[np.float64]:
    """The first ``size`` uniform values in ``[0, 1)`` of the stream ``key`` (vector path).

    Returns
    -------
    ndarray of shape (size,)
    """
    h = np.uint64(stream_id(*key))
    counters = np.arange(1, size + 1, dtype=np.uint64) * np.uint64(_GOLDEN) + h
    z = counters
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_M1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_M2)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * _INV_2_53


def normals(key: tuple[int, ...], size: int) -> NDArray[np.float64]:
    """The first ``size`` standard-normal values of the stream ``key`` (vector path).

    Value ``2m`` is ``r_m cos(2 pi u_{2m+1})`` and value ``2m+1`` is ``r_m sin(2 pi u_{2m+1})``
    with ``r_m = sqrt(-2 ln(1 - u_{2m}))``, so ``normals(key, 1)[0] == normal(*key)``.

    Returns
    -------
    ndarray of shape (size,)
    """
    pairs = (size + 1) // 2
    u = uniforms(key, 2 * pairs).reshape(pairs, 2)
    r = np.sqrt(-2.0 * np.log1p(-u[:, 0]))
    angle = _TWO_PI * u[:, 1]
    out = np.empty((pairs, 2))
    out[:, 0] = r * np.cos(angle)
    out[:, 1] = r * np.sin(angle)
    return out.reshape(-1)[:size]
