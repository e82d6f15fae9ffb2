"""The messages of a team: plain frozen values, with no codec and no estimator behind them.

Every part of rfloc speaks in these types: the agent core takes :class:`Row` and gives
:class:`Row` and :class:`Estimate`; the agent session and the emulator medium exchange
:class:`Clock`, :class:`RxFrame`, :class:`RangeQuery` and :class:`RangeReply`; scoring reads
:class:`Estimate` and :class:`Truth`. :mod:`rfloc_agent.wire.protocol` encodes and decodes them
(the wire format, ``docs/design.md`` §3); nothing here imports msgpack, Zenoh or numpy beyond
arrays.

Units are in the field names: metres, m^2, dBm, seconds. Arrays are read-only copies.

Every message carries the id of the run it belongs to (``run``, 64 bits, drawn by the
emulator for each run; ``docs/design.md`` §2): a message of another run is dropped, so a
second emulator or a restarted one cannot mix its slots into a run. The in-process simulator's
runs are run 0. The estimator makes rows and estimates without a run; the agent session stamps
them as they are encoded.

Messages that must be dropped raise a :class:`MessageError`: :class:`OutOfPlaceError` (here) for a
well-formed message that the receiver's state does not admit, and
:class:`rfloc_agent.wire.protocol.ProtocolError` for a payload that does not decode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray


class MessageError(ValueError):
    """A message that is dropped and counted; it changes no state."""


class OutOfPlaceError(MessageError):
    """A well-formed message that the receiver's state does not admit (a clock that does not
    advance, a row of a robot that does not own its slot, a second estimate...)."""


def format_run(run: int) -> str:
    """A run id as written in keys and logs: 16 hex digits."""
    return f"{run:016x}"


def frozen_array(values: ArrayLike) -> NDArray[np.float64]:
    """A read-only float64 copy of ``values``."""
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Clock:
    """Start of TDMA slot ``slot`` at virtual time ``t`` [s]; ``end`` marks the final clock.

    Attributes
    ----------
    slot : int
    t : float
        ``slot * slot_s`` [s].
    owner : int
        The robot that transmits in ``slot``.
    team : tuple of int
        Every robot of the run, ascending.
    end : bool
        The final clock: it finishes slot ``slot - 1`` and starts none.
    slots : int
        The run's length in slots: its final clock is of slot ``slots``.
    lockstep : bool
        The run's pacing: lockstep (every slot's clock follows the last by one slot) or
        realtime (clocks paced by wall time).
    run : int
        The run's id.
    """

    slot: int
    t: float
    owner: int
    team: tuple[int, ...]
    end: bool = False
    slots: int = field(default=0, kw_only=True)
    lockstep: bool = field(default=True, kw_only=True)
    run: int = field(default=0, kw_only=True)


@dataclass(frozen=True, eq=False)
class Row:
    """One robot's row of ``D`` and ``V`` (Eq. 1-2), as broadcast in its slot.

    Attributes
    ----------
    src : int
        Robot that measured the row.
    slot : int
        Slot in which it was sent.
    ids : tuple of int
        Robot ids of the entries.
    d_m : ndarray of shape (len(ids),)
        Distance estimates [m]; 0 for self.
    var_m2 : ndarray of shape (len(ids),)
        Their variances [m^2]; 0 for self, ``+inf`` for links never measured.
    exchange : tuple of (int, float), optional
        The slot's own ranging exchange, ``(dst, tof_m)``: the robot ranged and the ToF
        distance measured [m] as the radio gave it (bias not removed); None when the slot's
        exchange was lost. Team mates fit their windowed positions to every exchange of the
        team (``docs/design.md`` §4.11).
    """

    src: int
    slot: int
    ids: tuple[int, ...]
    d_m: NDArray[np.float64]
    var_m2: NDArray[np.float64]
    run: int = field(default=0, kw_only=True)
    exchange: tuple[int, float] | None = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "d_m", frozen_array(self.d_m))
        object.__setattr__(self, "var_m2", frozen_array(self.var_m2))
        object.__setattr__(self, "ids", tuple(int(i) for i in self.ids))
        if self.exchange is not None:
            dst, tof = int(self.exchange[0]), float(self.exchange[1])
            if dst == self.src or not math.isfinite(tof):
                raise ValueError(f"a row's exchange names a mate and a finite ToF, got {dst, tof}")
            object.__setattr__(self, "exchange", (dst, tof))


@dataclass(frozen=True, eq=False)
class RxFrame:
    """A broadcast row as one robot received it, with the RSSI it measured [dBm] (None: the
    radio measures none)."""

    row: Row
    rssi_dbm: float | None
    run: int = field(default=0, kw_only=True)


@dataclass(frozen=True)
class RangeQuery:
    """A ranging request of slot ``slot``'s owner; source and target travel in the key."""

    slot: int
    run: int = field(default=0, kw_only=True)


@dataclass(frozen=True)
class RangeReply:
    """The result of a ranging exchange: ToF distance [m] and RSSI [dBm] (Eq. 18-20); RSSI
    None when the radio measures none (recorded ranges without it, ``docs/design.md`` §5.1)."""

    slot: int
    src: int
    dst: int
    tof_m: float
    rssi_dbm: float | None
    run: int = field(default=0, kw_only=True)


@dataclass(frozen=True, eq=False)
class Estimate:
    """The team's relative positions as one robot estimates them in one slot.

    Attributes
    ----------
    src : int
        Estimating robot; it is at the origin with zero covariance.
    slot : int
        Slot whose measurements the estimate uses.
    t : float
        Virtual time of the slot [s].
    ids : tuple of int
        Robots in the estimate, ascending; includes ``src``. Only ``(src,)`` while the robot
        cannot estimate yet.
    pos_m : ndarray of shape (len(ids), 2)
        Positions in ``src``'s frame [m].
    cov_m2 : ndarray of shape (len(ids), 2, 2)
        Position covariances [m^2].
    profile : str
        Estimator profile that made it.
    measured : tuple of int
        Robots that entered this slot's measurement (the rest were only predicted). Not sent
        on the wire.
    link_var_m2 : ndarray of shape (len(ids), len(ids)), optional
        The symmetric link variances ``W`` [m^2] the slot's measurement used (``+inf`` for an
        unknown link), for the Cramér-Rao bound in scoring; None if not given.
    """

    src: int
    slot: int
    t: float
    ids: tuple[int, ...]
    pos_m: NDArray[np.float64]
    cov_m2: NDArray[np.float64]
    profile: str
    measured: tuple[int, ...] = ()
    link_var_m2: NDArray[np.float64] | None = None
    run: int = field(default=0, kw_only=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_m", frozen_array(self.pos_m))
        object.__setattr__(self, "cov_m2", frozen_array(self.cov_m2))
        if self.link_var_m2 is not None:
            object.__setattr__(self, "link_var_m2", frozen_array(self.link_var_m2))

    @classmethod
    def alone(cls, src: int, slot: int, t: float, profile: str) -> Estimate:
        """The estimate of a robot that cannot estimate yet: itself alone at the origin.

        Agents publish it so that the emulator knows the slot is done (``docs/design.md`` §2).
        """
        return cls(src, slot, t, (src,), np.zeros((1, 2)), np.zeros((1, 2, 2)), profile)


@dataclass(frozen=True, eq=False)
class Truth:
    """World-frame ground truth of slot ``slot``, for scoring and viewers.

    Attributes
    ----------
    slot : int
    t : float
        [s]
    ids : tuple of int
        Robots, in the order of the trajectory.
    pos_m : ndarray of shape (len(ids), 2)
        World-frame positions [m].
    """

    slot: int
    t: float
    ids: tuple[int, ...]
    pos_m: NDArray[np.float64]
    run: int = field(default=0, kw_only=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_m", frozen_array(self.pos_m))


@dataclass(frozen=True)
class RunInfo:
    """What a run is, for recorders and viewers: the emulator publishes it before the run's
    first clock and answers it to a query on its key at any time.

    Attributes
    ----------
    scenario : str
        The scenario's name (``paper``, ``mrclam6``, a trajectory file's).
    label : str
        The run's label in tables and figures.
    seed : int
        The run's seed (channel and agents' keyed draws).
    duration_s : float
        Virtual time of the run [s].
    slot_s : float
        TDMA slot [s].
    warmup_s : float
        Time not scored at the start of the run [s].
    config : dict
        The rest of the emulator's configuration (JSON-compatible: run index, delivery, mode,
        channel parameters, the trajectory's source, the team's robot ids, versions of rfloc and
        Zenoh).
    """

    scenario: str
    label: str
    seed: int
    duration_s: float
    slot_s: float
    warmup_s: float
    config: dict
    run: int = field(default=0, kw_only=True)


Message = Clock | Row | RxFrame | RangeQuery | RangeReply | Estimate | Truth | RunInfo
"""Any message of the wire protocol."""
