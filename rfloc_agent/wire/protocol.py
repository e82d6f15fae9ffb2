"""Wire protocol (docs/design.md §3): the msgpack codec of the messages
(:mod:`rfloc_agent.wire.messages`), with full validation, and the key expressions.

Every payload is a msgpack map with a schema version ``v`` and a ``type``. Units are in the field
names (metres, m^2, dBm, seconds). Decoding validates everything -- version, type, that ``src``
matches the key, unique ids, lengths, finite numbers (``+inf`` only as an unknown variance),
non-negative distances and variances, sane magnitudes -- and raises :class:`ProtocolError`,
which the runtimes count and drop; a bad message never changes state.

An estimate may carry ``link_var_m2`` (n x n, ``+inf`` for an unknown link), the symmetric link
variances its measurement used, from which a scorer computes the Cramér-Rao bound of the slot
(an addition to the original contract, docs/design.md §10). It is optional: decoders that do
not know it ignore it, and estimates without it are scored without the bound.

A row may carry its slot's own ranging exchange, ``tof_dst`` and ``tof_m`` (both or neither;
``tof_dst`` a team mate in ``ids``), to which team mates fit their windowed positions
(docs/design.md §4.11); decoders that do not know them ignore them.

This module is an adapter: the estimation core never imports it.
"""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
from numpy.typing import NDArray

from rfloc_agent.wire.messages import (
    Clock,
    Estimate,
    MessageError,
    RangeQuery,
    RangeReply,
    Row,
    RunInfo,
    RxFrame,
    Truth,
    format_run,
)

SCHEMA_VERSION = 3
"""2: every message carries its run's id (``run``), and the clock the run's length (``slots``)
and pacing (``lockstep``). 3: arrays travel as bytes (:func:`_floats`)."""
READ_VERSIONS = (2, 3)
"""Schema versions decoded: version 2's arrays, nested lists of numbers, still decode (a
recording made before version 3 replays)."""
WIRE_FLOAT = np.dtype("<f8")
"""An array entry on the wire: little-endian IEEE 754 binary64."""
MAX_PAYLOAD_BYTES = 64 * 1024
"""Payloads larger than this are dropped before they are unpacked."""
MAX_ROBOTS = 256
MAX_SLOT = 2**53
MAX_RUN = 2**64 - 1
MAX_ID = 2**31 - 1
MAX_DISTANCE_M = 1e5
MAX_VARIANCE_M2 = 1e12
MAX_POSITION_M = 1e6
RSSI_RANGE_DBM = (-200.0, 50.0)
_POSITION_BOUNDS = (-MAX_POSITION_M, MAX_POSITION_M)
_COVARIANCE_BOUNDS = (-MAX_VARIANCE_M2, MAX_VARIANCE_M2)
PROFILE_RE = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")


class ProtocolError(MessageError):
    """A payload that is not a valid message of the expected type."""


# ------------------------------------------------------------------------------------ encode
def _floats(a: NDArray[np.float64]) -> bytes:
    """An array as it travels: its entries in C order as :data:`WIRE_FLOAT`, a msgpack
    ``bin``; the shape follows from the message's ``ids``. Against nested lists of msgpack
    floats, decoding an estimate of 20 robots took a tenth of the time (``docs/design.md``
    §3)."""
    return np.ascontiguousarray(a, dtype=WIRE_FLOAT).tobytes()


def encode(
    message: Clock | RangeQuery | RangeReply | Row | RxFrame | Estimate | Truth | RunInfo,
    run: int | None = None,
) -> bytes:
    """The msgpack payload of a message, of run ``run`` (default: the message's own)."""
    v = SCHEMA_VERSION
    run = message.run if run is None else run
    if isinstance(message, Clock):
        body: dict[str, Any] = {
            "v": v,
            "type": "clock",
            "run": run,
            "slot": message.slot,
            "t": message.t,
            "owner": message.owner,
            "team": list(message.team),
            "end": message.end,
            "slots": message.slots,
            "lockstep": message.lockstep,
        }
    elif isinstance(message, RangeQuery):
        body = {"v": v, "type": "range_query", "run": run, "slot": message.slot}
    elif isinstance(message, RangeReply):
        body = {
            "v": v,
            "type": "range",
            "run": run,
            "slot": message.slot,
            "src": message.src,
            "dst": message.dst,
            "tof_m": message.tof_m,
            "rssi_dbm": message.rssi_dbm,
        }
    elif isinstance(message, Row):
        body = _row_body(message, run)
    elif isinstance(message, RxFrame):
        body = {**_row_body(message.row, run), "rssi_dbm": message.rssi_dbm}
    elif isinstance(message, Estimate):
        body = {
            "v": v,
            "type": "estimate",
            "run": run,
            "src": message.src,
            "slot": message.slot,
            "t": message.t,
            "ids": list(message.ids),
            "pos_m": _floats(message.pos_m),
            "cov_m2": _floats(message.cov_m2),
            "profile": message.profile,
        }
        if message.link_var_m2 is not None:
            body["link_var_m2"] = _floats(message.link_var_m2)
    elif isinstance(message, Truth):
        body = {
            "v": v,
            "type": "truth",
            "run": run,
            "slot": message.slot,
            "t": message.t,
            "ids": list(message.ids),
            "pos_m": _floats(message.pos_m),
        }
    elif isinstance(message, RunInfo):
        body = {
            "v": v,
            "type": "run_info",
            "run": run,
            "scenario": message.scenario,
            "label": message.label,
            "seed": message.seed,
            "duration_s": message.duration_s,
            "slot_s": message.slot_s,
            "warmup_s": message.warmup_s,
            "config": json.dumps(message.config, sort_keys=True),
        }
    else:
        raise TypeError(f"not a protocol message: {type(message).__name__}")
    return msgpack.packb(body, use_bin_type=True)


class RxFrameEncoder:
    """Encodes one row of run ``run`` (default: the row's own) for many receivers, each with
    its own RSSI (the row is converted once)."""

    def __init__(self, row: Row, run: int | None = None) -> None:
        self._body = _row_body(row, row.run if run is None else run)

    def encode(self, rssi_dbm: float | None) -> bytes:
        """The payload of ``RxFrame(row, rssi_dbm)``."""
        return msgpack.packb({**self._body, "rssi_dbm": rssi_dbm}, use_bin_type=True)


def _row_body(row: Row, run: int) -> dict[str, Any]:
    body = {
        "v": SCHEMA_VERSION,
        "type": "row",
        "run": run,
        "src": row.src,
        "slot": row.slot,
        "ids": list(row.ids),
        "d_m": _floats(row.d_m),
        "var_m2": _floats(row.var_m2),
    }
    if row.exchange is not None:
        body["tof_dst"], body["tof_m"] = row.exchange
    return body


# ------------------------------------------------------------------------------------ decode
def _unpack(payload: bytes, expected_type: str, max_str_len: int = 256) -> dict[str, Any]:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise ProtocolError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        body = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            use_list=True,
            max_array_len=MAX_ROBOTS * 4,
            max_map_len=32,
            max_str_len=max_str_len,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_ext_len=0,
        )
    except Exception as exc:  # msgpack raises several types for malformed input
        raise ProtocolError(f"not msgpack: {type(exc).__name__}: {exc}") from None
    if not isinstance(body, dict):
        raise ProtocolError(f"payload must be a map, got {type(body).__name__}")
    version = body.get("v")
    if type(version) is not int or version not in READ_VERSIONS:
        raise ProtocolError(
            f"unsupported schema version {version!r} (expected one of {READ_VERSIONS})"
        )
    if body.get("type") != expected_type:
        raise ProtocolError(f"expected type {expected_type!r}, got {body.get('type')!r}")
    return body


def _field(body: dict, name: str) -> Any:
    if name not in body:
        raise ProtocolError(f"missing field {name!r}")
    return body[name]


def _int(body: dict, name: str, low: int, high: int) -> int:
    value = _field(body, name)
    if type(value) is not int or not low <= value <= high:
        raise ProtocolError(f"field {name!r} must be an integer in [{low}, {high}], got {value!r}")
    return value


def _float(body: dict, name: str, low: float, high: float) -> float:
    value = _field(body, name)
    if type(value) not in (int, float) or not (math.isfinite(value) and low <= value <= high):
        raise ProtocolError(
            f"field {name!r} must be a finite number in [{low}, {high}], got {value!r}"
        )
    return float(value)


def _rssi(body: dict) -> float | None:
    """``rssi_dbm``: a number in :data:`RSSI_RANGE_DBM`, or nil when the radio measures none."""
    if "rssi_dbm" in body and body["rssi_dbm"] is None:
        return None
    return _float(body, "rssi_dbm", *RSSI_RANGE_DBM)


def _ids(body: dict, name: str = "ids") -> tuple[int, ...]:
    ids = _field(body, name)
    if not isinstance(ids, list) or not 1 <= len(ids) <= MAX_ROBOTS:
        raise ProtocolError(f"field {name!r} must be a list of 1..{MAX_ROBOTS} ids")
    for i in ids:
        if type(i) is not int or not 0 <= i <= MAX_ID:
            raise ProtocolError(f"field {name!r}: bad robot id {i!r}")
    if len(set(ids)) != len(ids):
        raise ProtocolError(f"field {name!r}: ids are not unique")
    return tuple(ids)


def _numbers(
    body: dict,
    name: str,
    shape: tuple[int, ...],
    bounds: tuple[float, float],
    what: str,
    allow_posinf: bool = False,
) -> list:
    """The entries of field ``name``, nested lists of exactly ``shape``, as one flat list of
    numbers, every entry in ``bounds`` (and finite unless ``allow_posinf``), checked in one pass.

    Strings, booleans and ragged lists are refused; ``what`` names the entries in the error
    ("finite distances in [0, 1e5] m").
    """
    flat = _field(body, name)
    if not isinstance(flat, list):
        raise ProtocolError(f"field {name!r} must have shape {shape}")
    if len(flat) != shape[0]:
        raise ProtocolError(f"field {name!r} must have shape {shape}, got {len(flat)} entries")
    # flatten one level at a time, every entry a list of ``size`` (plain loops: on these short
    # lists, twice as fast as all() and any() over generators)
    for size in shape[1:]:
        inner: list = []
        extend = inner.extend
        for x in flat:
            if type(x) is not list or len(x) != size:
                raise ProtocolError(f"field {name!r} must have shape {shape}")
            extend(x)
        flat = inner
    low, high = bounds
    for x in flat:
        t = type(x)
        if t is not float and t is not int:
            if t is bool:
                raise ProtocolError(f"field {name!r} must hold numbers, not booleans")
            if t is list:
                raise ProtocolError(f"field {name!r} must have shape {shape}")
            raise ProtocolError(f"field {name!r} must hold numbers, got {t.__name__}")
        if not low <= x <= high and not (allow_posinf and x == math.inf):
            raise ProtocolError(f"field {name!r} must be {what}, got {x!r}")
    return flat


def _array(
    body: dict,
    name: str,
    shape: tuple[int, ...],
    bounds: tuple[float, float],
    what: str,
    allow_posinf: bool = False,
) -> NDArray[np.float64]:
    """Field ``name`` as a float array of ``shape``, every entry in ``bounds`` (and finite
    unless ``allow_posinf``): bytes of :data:`WIRE_FLOAT` (version 3), or nested lists
    (version 2, :func:`_numbers`)."""
    raw = _field(body, name)
    if type(raw) is not bytes:
        flat = _numbers(body, name, shape, bounds, what, allow_posinf)
        return np.array(flat, dtype=np.float64).reshape(shape)
    size = math.prod(shape)
    if len(raw) != size * WIRE_FLOAT.itemsize:
        raise ProtocolError(
            f"field {name!r} must hold {size} entries of {WIRE_FLOAT.itemsize} bytes (shape"
            f" {shape}), got {len(raw)} bytes"
        )
    low, high = bounds
    if size <= _CHECKED_ONE_BY_ONE:
        values = struct.unpack(f"<{size}d", raw)
        for x in values:
            if not low <= x <= high and not (allow_posinf and x == math.inf):  # NaN fails
                raise ProtocolError(f"field {name!r} must be {what}, got {x!r}")
        return np.array(values).reshape(shape)
    a = np.frombuffer(raw, dtype=WIRE_FLOAT).reshape(shape)
    if not (a.min() >= low and a.max() <= high):  # NaN fails both: the entries, one by one
        ok = (a >= low) & (a <= high)
        if allow_posinf:
            ok |= a == math.inf
        if not ok.all():
            raise ProtocolError(f"field {name!r} must be {what}, got {a[~ok].flat[0]!r}")
    return a  # a read-only view of the payload; the message's constructor copies it


_CHECKED_ONE_BY_ONE = 64
"""Arrays of up to this many entries are checked in a Python loop, larger ones by numpy: one
numpy call costs about as much as 30 entries checked one by one."""


def _run(body: dict) -> int:
    return _int(body, "run", 0, MAX_RUN)


def _src(body: dict, key_src: int | None) -> int:
    src = _int(body, "src", 0, MAX_ID)
    if key_src is not None and src != key_src:
        raise ProtocolError(f"src {src} does not match the key's robot {key_src}")
    return src


def _decode_row(body: dict, key_src: int | None) -> Row:
    src = _src(body, key_src)
    slot = _int(body, "slot", 0, MAX_SLOT)
    ids = _ids(body)
    n = len(ids)
    d = _array(
        body, "d_m", (n,), (0.0, MAX_DISTANCE_M), f"finite distances in [0, {MAX_DISTANCE_M}] m"
    )
    var = _array(
        body,
        "var_m2",
        (n,),
        (0.0, MAX_VARIANCE_M2),
        f"variances in [0, {MAX_VARIANCE_M2}] m^2 or +inf",
        allow_posinf=True,
    )
    if src not in ids:
        raise ProtocolError(f"row of robot {src} does not list it in 'ids'")
    exchange = None
    if "tof_dst" in body or "tof_m" in body:
        dst = _int(body, "tof_dst", 0, MAX_ID)
        if dst == src or dst not in ids:
            raise ProtocolError(f"row of robot {src}: tof_dst {dst} is not a team mate in 'ids'")
        exchange = (dst, _float(body, "tof_m", -MAX_DISTANCE_M, MAX_DISTANCE_M))
    return Row(src, slot, ids, d, var, run=_run(body), exchange=exchange)


def decode_clock(payload: bytes) -> Clock:
    body = _unpack(payload, "clock")
    team = _ids(body, "team")
    owner = _int(body, "owner", 0, MAX_ID)
    if owner not in team:
        raise ProtocolError(f"owner {owner} is not in the team")
    end = _field(body, "end")
    if type(end) is not bool:
        raise ProtocolError(f"field 'end' must be a boolean, got {end!r}")
    if len(team) < 2:
        raise ProtocolError("a team needs at least 2 robots")
    slot = _int(body, "slot", 0, MAX_SLOT)
    slots = _int(body, "slots", 1, MAX_SLOT)
    if slot > slots or end != (slot == slots):
        raise ProtocolError(
            f"clock {slot} of a run of {slots} slots: only the final clock, of slot {slots}, "
            f"ends the run (end={end})"
        )
    t = _float(body, "t", 0.0, 1e12)
    lockstep = _field(body, "lockstep")
    if type(lockstep) is not bool:
        raise ProtocolError(f"field 'lockstep' must be a boolean, got {lockstep!r}")
    return Clock(slot, t, owner, team, end, slots=slots, lockstep=lockstep, run=_run(body))


def decode_range_query(payload: bytes) -> RangeQuery:
    body = _unpack(payload, "range_query")
    return RangeQuery(_int(body, "slot", 0, MAX_SLOT), run=_run(body))


def decode_range_reply(payload: bytes, src: int, dst: int) -> RangeReply:
    body = _unpack(payload, "range")
    reply = RangeReply(
        _int(body, "slot", 0, MAX_SLOT),
        _src(body, src),
        _int(body, "dst", 0, MAX_ID),
        _float(body, "tof_m", -MAX_DISTANCE_M, MAX_DISTANCE_M),
        _rssi(body),
        run=_run(body),
    )
    if reply.dst != dst:
        raise ProtocolError(f"dst {reply.dst} does not match the key's robot {dst}")
    return reply


def decode_row(payload: bytes, key_src: int | None = None) -> Row:
    return _decode_row(_unpack(payload, "row"), key_src)


def decode_rx_frame(payload: bytes) -> RxFrame:
    body = _unpack(payload, "row")
    row = _decode_row(body, None)
    return RxFrame(row, _rssi(body), run=row.run)


def decode_estimate(payload: bytes, key_src: int | None = None) -> Estimate:
    body = _unpack(payload, "estimate")
    src = _src(body, key_src)
    ids = _ids(body)
    n = len(ids)
    pos = _array(body, "pos_m", (n, 2), _POSITION_BOUNDS, "finite positions within 1e6 m")
    cov = _array(body, "cov_m2", (n, 2, 2), _COVARIANCE_BOUNDS, "finite covariances")
    if cov[:, 0, 0].min() < 0 or cov[:, 1, 1].min() < 0:  # the diagonals of the 2x2 blocks
        raise ProtocolError("field 'cov_m2' has negative variances")
    if src not in ids:
        raise ProtocolError(f"estimate of robot {src} does not list it in 'ids'")
    profile = _field(body, "profile")
    if not isinstance(profile, str) or not PROFILE_RE.match(profile):
        raise ProtocolError(f"field 'profile' must be a short lower-case name, got {profile!r}")
    link_var = None
    if "link_var_m2" in body:
        link_var = _array(
            body,
            "link_var_m2",
            (n, n),
            (0.0, MAX_VARIANCE_M2),
            f"variances in [0, {MAX_VARIANCE_M2}] m^2 or +inf",
            allow_posinf=True,
        )
    return Estimate(
        src,
        _int(body, "slot", 0, MAX_SLOT),
        _float(body, "t", 0.0, 1e12),
        ids,
        pos,
        cov,
        profile,
        link_var_m2=link_var,
        run=_run(body),
    )


def decode_truth(payload: bytes) -> Truth:
    body = _unpack(payload, "truth")
    ids = _ids(body)
    pos = _array(body, "pos_m", (len(ids), 2), _POSITION_BOUNDS, "finite positions within 1e6 m")
    slot = _int(body, "slot", 0, MAX_SLOT)
    return Truth(slot, _float(body, "t", 0.0, 1e12), ids, pos, run=_run(body))


MAX_CONFIG_CHARS = 8192
"""Longest JSON text of a run's configuration (:class:`RunInfo`)."""


def decode_run_info(payload: bytes) -> RunInfo:
    body = _unpack(payload, "run_info", max_str_len=MAX_CONFIG_CHARS)
    text = {}
    for name in ("scenario", "label", "config"):
        value = _field(body, name)
        if not isinstance(value, str) or (name != "config" and len(value) > 256):
            raise ProtocolError(f"field {name!r} must be a string, got {value!r:.80}")
        text[name] = value
    try:
        config = json.loads(text["config"])
    except ValueError as exc:
        raise ProtocolError(f"field 'config' is not JSON: {exc}") from None
    if not isinstance(config, dict):
        raise ProtocolError("field 'config' must be a JSON object")
    return RunInfo(
        text["scenario"],
        text["label"],
        _int(body, "seed", 0, 2**64 - 1),
        _float(body, "duration_s", 0.0, 1e9),
        _float(body, "slot_s", 1e-6, 3600.0),
        _float(body, "warmup_s", 0.0, 1e9),
        config,
        run=_run(body),
    )


# -------------------------------------------------------------------------------------- keys
_PREFIX_RE = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")
_SESSION_RE = re.compile(r"^[0-9a-f]{1,32}$")
_RUN_RE = re.compile(r"^[0-9a-f]{16}$")


def parse_run(text: str) -> int:
    """The run id of :func:`~rfloc_agent.wire.messages.format_run`'s text; raises
    :class:`ProtocolError`."""
    if not _RUN_RE.match(text):
        raise ProtocolError(f"{text!r} is not a run id (16 hex digits)")
    return int(text, 16)


@dataclass(frozen=True)
class Keys:
    """Key expressions of one team under a prefix (default ``rfloc/<team>``)."""

    prefix: str = "rfloc/default"

    def __post_init__(self) -> None:
        if not _PREFIX_RE.match(self.prefix):
            raise ValueError(
                f"bad key prefix {self.prefix!r}: use letters, digits, '_', '-', '.' and '/' "
                "(no wildcards, no leading or trailing '/')"
            )

    @classmethod
    def for_team(cls, team: str = "default", prefix: str | None = None) -> Keys:
        return cls(prefix if prefix is not None else f"rfloc/{team}")

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def tx(self, robot: int | str) -> str:
        return f"{self.prefix}/air/tx/{robot}"

    def rx(self, robot: int | str) -> str:
        return f"{self.prefix}/air/rx/{robot}"

    def range(self, src: int | str, dst: int | str) -> str:
        return f"{self.prefix}/air/range/{src}/{dst}"

    def estimate(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/estimate"

    @property
    def truth(self) -> str:
        return f"{self.prefix}/truth"

    @property
    def run_info(self) -> str:
        """The current run's :class:`~rfloc_agent.wire.messages.RunInfo` (put and queryable)."""
        return f"{self.prefix}/run"

    def agent_token(self, robot: int | str, session: str = "*") -> str:
        """Liveliness token of robot ``robot``'s agent, one per Zenoh session (``*``: any);
        two live sessions under one robot are two agents claiming it."""
        return f"{self.prefix}/alive/agent/{robot}/{session}"

    def emulator_token(self, run: int | str = "*") -> str:
        """Liveliness token of the emulator of run ``run`` (``*``: any run)."""
        chunk = run if isinstance(run, str) else format_run(run)
        return f"{self.prefix}/alive/emulator/{chunk}"

    def agent_of_token(self, key: str) -> tuple[int, str]:
        """The robot id and the session of an agent's liveliness token key."""
        head, _, session = str(key).rpartition("/")
        if not _SESSION_RE.match(session):
            raise ProtocolError(f"key {key!r}: {session!r} is not a session id")
        (robot,) = self.robot_in(head, f"{self.prefix}/alive/agent/*")
        return robot, session

    def run_of_token(self, key: str) -> int:
        """The run id of an emulator's liveliness token key."""
        head, _, chunk = str(key).rpartition("/")
        if head != f"{self.prefix}/alive/emulator":
            raise ProtocolError(f"unexpected key {key!r}")
        return parse_run(chunk)

    def robot_in(self, key: str, template: str) -> list[int]:
        """The robot ids that ``key`` holds where ``template`` (e.g. ``self.range('*', '*')``)
        has ``*``; raises :class:`ProtocolError` if the key does not fit."""
        parts, pattern = str(key).split("/"), template.split("/")
        if len(parts) != len(pattern):
            raise ProtocolError(f"unexpected key {key!r}")
        out = []
        for p, t in zip(parts, pattern, strict=True):
            if t == "*":
                if not p.isdigit() or len(p) > 10 or int(p) > MAX_ID:
                    raise ProtocolError(f"key {key!r}: {p!r} is not a robot id")
                out.append(int(p))
            elif p != t:
                raise ProtocolError(f"unexpected key {key!r}")
        return out
