"""rfloc's ROS 2 messages as CDR bytes, at the rate a live face puts them (``docs/design.md``
§6.3).

The bytes are the type store's (``rosbags``): :class:`CdrLayout` serialises a message once, finds
where the store wrote each of its numbers, and from then on writes only the numbers into a copy
of those bytes. This holds for a message whose strings and sequence lengths are fixed (a frame,
a team), which is why a layout is kept per frame and team. Each layout checks itself when it is
made: a second message, serialised by the store, must come out byte for byte the same as the
layout's copy (the tests check many more). A ``PoseWithCovarianceStamped`` then costs a few
microseconds where building the message and serialising it took about 80 (design §10).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from radio_emulator.tools.ros2_messages import (
    DIAGNOSTIC_ARRAY,
    ELLIPSE_NUMBERS,
    MARKER_ARRAY,
    POSE_ARRAY,
    POSE_WITH_COVARIANCE,
    STORE,
    TF_MESSAGE,
    Ros2Messages,
    Status,
    ellipse_numbers,
    stamp,
    yaw_quaternion,
)

LAYOUTS_KEPT = 256
"""Layouts an encoder keeps (per type, frame and team); beyond, the oldest is dropped."""
_STAMP = "iI"
"""The struct codes of a header's stamp: ``sec`` (int32) and ``nanosec`` (uint32)."""


class LayoutError(ValueError):
    """A message whose numbers the type store does not write at fixed places."""


class CdrLayout:
    """The CDR of one message type whose strings and sequence lengths are fixed, as bytes with
    holes for its numbers.

    Parameters
    ----------
    store : rosbags.typesys.store.Typestore
        The type store that serialises the message (little-endian CDR, with its encapsulation
        header).
    typename : str
        ``pkg/msg/Type``.
    make : callable
        ``make(*numbers)`` builds the message from its numbers, in the order of ``codes``; it
        must put each number in the message unchanged (once or more) and fix all else.
    codes : str
        The ``struct`` code of each number: ``d`` (float64), ``i`` (int32), ``I`` (uint32).

    Raises
    ------
    LayoutError
        When a number is not found in the bytes, or the check message differs.
    """

    def __init__(self, store, typename: str, make: Callable[..., object], codes: str) -> None:
        self.typename = typename
        self.codes = codes
        first, second = _probes(codes, 0), _probes(codes, 1)
        raw = bytes(store.serialize_cdr(make(*first), typename, little_endian=True))
        places: list[tuple[int, int]] = []  # (offset, number's index)
        for index, (code, value) in enumerate(zip(codes, first, strict=True)):
            packed = struct.pack("<" + code, value)
            offset = raw.find(packed)
            if offset < 0:
                raise LayoutError(f"{typename}: number {index} is not in the message's bytes")
            while offset >= 0:
                places.append((offset, index))
                offset = raw.find(packed, offset + 1)
        places.sort()
        self._template = raw
        self._runs = _runs(places, codes)
        check = bytes(store.serialize_cdr(make(*second), typename, little_endian=True))
        if self.pack(*second) != check:
            raise LayoutError(f"{typename}: the type store does not write its numbers in place")

    def pack(self, *numbers: float) -> bytes:
        """The message's CDR with ``numbers`` (in the order of ``codes``) written in."""
        buf = bytearray(self._template)
        for packer, offset, lo, hi in self._runs:
            packer.pack_into(buf, offset, *numbers[lo:hi])
        return bytes(buf)


class Ros2Encoder:
    """rfloc's ROS 2 messages (:mod:`radio_emulator.tools.ros2_messages`) as CDR bytes, through
    a :class:`CdrLayout` per type, frame and team.

    Parameters
    ----------
    store : str
        A ``rosbags.typesys.Stores`` member's name.
    """

    def __init__(self, store: str = STORE) -> None:
        self.messages = Ros2Messages(store)
        self.store = self.messages.store
        self._layouts: dict[tuple, CdrLayout] = {}

    def pose_array(self, t_s: float, frame: str, pos_m: NDArray[np.float64]) -> bytes:
        """``PoseArray`` stamped ``t_s`` [s] in ``frame`` of the positions ``pos_m`` (n, 2)
        [m]."""
        xy = np.asarray(pos_m, dtype=float).ravel().tolist()
        build = self.messages.pose_array
        layout = self._layout(
            (POSE_ARRAY, frame, len(xy)),
            lambda sec, ns, *v: build(sec, ns, frame, v),
            _STAMP + "d" * len(xy),
        )
        return layout.pack(*stamp(t_s), *xy)

    def pose_with_covariance(
        self, t_s: float, frame: str, pos_m: Sequence[float], cov_m2: NDArray[np.float64]
    ) -> bytes:
        """``PoseWithCovarianceStamped`` of one position (2,) [m] and its covariance (2, 2)
        [m²]."""
        x, y = (float(v) for v in pos_m)
        cov = np.asarray(cov_m2, dtype=float).ravel().tolist()
        build = self.messages.pose_with_covariance
        layout = self._layout(
            (POSE_WITH_COVARIANCE, frame),
            lambda sec, ns, *v: build(sec, ns, frame, *v),
            _STAMP + "d" * 6,
        )
        return layout.pack(*stamp(t_s), x, y, *cov)

    def ellipses(
        self,
        t_s: float,
        frame: str,
        ids: Iterable[int],
        pos_m: NDArray[np.float64],
        cov_m2: NDArray[np.float64],
        skip: int | None = None,
        clear: bool = True,
        gone: Iterable[int] = (),
    ) -> bytes:
        """``MarkerArray`` of the 1/2/3-sigma ellipses of the robots ``ids`` but ``skip``
        (positions (n, 2) [m], covariances (n, 2, 2) [m²]), after a ``DELETEALL`` if
        ``clear`` and the ``DELETE`` of the robots ``gone``
        (:meth:`Ros2Messages.ellipses`)."""
        drawn, numbers = ellipse_numbers(ids, pos_m, cov_m2, skip)
        gone = tuple(gone)
        build = self.messages.ellipses
        if not (drawn or clear or gone):  # no marker, so no stamp: nothing to write in
            return self.messages.cdr(build(0, 0, frame, (), (), False, ()), MARKER_ARRAY)
        layout = self._layout(
            (MARKER_ARRAY, frame, drawn, clear, gone),
            lambda sec, ns, *v: build(sec, ns, frame, drawn, v, clear, gone),
            _STAMP + "d" * (ELLIPSE_NUMBERS * len(drawn)),
        )
        return layout.pack(*stamp(t_s), *numbers)

    def transform(
        self, t_s: float, child: str, translation_m: Sequence[float], yaw_rad: float
    ) -> bytes:
        """``TFMessage`` of one transform ``world`` → ``child``: translated by
        ``translation_m`` (2,) [m], turned by ``yaw_rad`` about z."""
        x, y = (float(v) for v in translation_m)
        build = self.messages.transform
        layout = self._layout(
            (TF_MESSAGE, child),
            lambda sec, ns, *v: build(sec, ns, child, *v),
            _STAMP + "d" * 4,
        )
        return layout.pack(*stamp(t_s), x, y, *yaw_quaternion(yaw_rad))

    def diagnostics(self, t_s: float, statuses: Iterable[Status]) -> bytes:
        """``DiagnosticArray`` of ``statuses`` stamped ``t_s`` [s] (its strings vary: the
        store serialises each)."""
        message = self.messages.diagnostics(*stamp(t_s), statuses)
        return self.messages.cdr(message, DIAGNOSTIC_ARRAY)

    def _layout(self, key: tuple, make: Callable[..., object], codes: str) -> CdrLayout:
        layout = self._layouts.get(key)
        if layout is None:
            if len(self._layouts) >= LAYOUTS_KEPT:
                del self._layouts[next(iter(self._layouts))]
            layout = self._layouts[key] = CdrLayout(self.store, key[0], make, codes)
        return layout


# ------------------------------------------------------------------------------- internals
def _probes(codes: str, variant: int) -> list[float | int]:
    """Numbers for ``codes`` that no message holds by chance: distinct per index and per
    ``variant``, with no zero byte and not a round value."""
    out: list[float | int] = []
    for index, code in enumerate(codes):
        if code == "d":
            out.append(math.pi * 1e3 * (1 + 0.0371 * index) + 0.5 * variant + 1e-7)
        elif code == "i":
            out.append(0x3A5C_7E11 + 0x0101 * index + 0x10_0000 * variant)
        elif code == "I":
            out.append(917_351_113 + 257 * index + 65_537 * variant)
        else:
            raise LayoutError(f"struct code {code!r} is not one of d, i, I")
    return out


def _runs(places: list[tuple[int, int]], codes: str) -> list[tuple[struct.Struct, int, int, int]]:
    """The places (offset, number's index; sorted by offset) merged into runs of consecutive
    numbers written back to back: ``(packer, offset, first index, end index)``."""
    runs: list[list[int]] = []  # [offset, end offset, lo, hi]
    for offset, index in places:
        size = struct.calcsize("<" + codes[index])
        last = runs[-1] if runs else None
        if last is not None and offset < last[1]:
            raise LayoutError("two numbers overlap in the message's bytes")
        if last is not None and offset == last[1] and index == last[3]:
            last[1], last[3] = offset + size, index + 1
        else:
            runs.append([offset, offset + size, index, index + 1])
    return [(struct.Struct("<" + codes[lo:hi]), offset, lo, hi) for offset, _, lo, hi in runs]
