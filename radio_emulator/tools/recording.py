"""Recordings of a team's runs as MCAP files, and their reading (``docs/design.md`` §6.1).

A recording holds every message a read-only client of the team hears during one run, as it was
on the wire: one MCAP channel per Zenoh key (the key as topic, message encoding ``msgpack``,
schema name ``rfloc.<type>`` with no schema data: the payloads are the protocol's,
``rfloc_agent/wire/protocol.py``), liveliness tokens on the channel ``<prefix>/@liveliness`` (JSON:
key and ``put``/``delete``), and the run's :class:`~rfloc_agent.wire.messages.RunInfo` as MCAP
metadata ``rfloc.run``. Each message's log time is the run's virtual time of the latest clock
heard [ns] (0 before the first), so a recording's time span is the run's virtual duration,
in lockstep as in realtime; the team's prefix and the wall clock of the first and the last
clock heard are kept as metadata ``rfloc.recording``.

Writing (:class:`RecordingWriter`) uses foxglove-sdk's MCAP writer in a context of its own,
so that the live view's scene channels can be logged to the same file; reading
(:func:`read_recording`, :func:`score_recording`) uses the independent ``mcap`` package. Both
are optional dependencies (the ``view`` extra).
"""

from __future__ import annotations

import contextlib
import json
import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from radio_emulator.evaluation.runs import RunRecorder, RunResult
from radio_emulator.world.spec import RunSpec
from radio_emulator.world.trajectory import Trajectory
from rfloc_agent.wire import protocol
from rfloc_agent.wire.messages import Estimate, MessageError, Row, RunInfo, Truth, format_run

ENCODING = "msgpack"
RUN_METADATA = "rfloc.run"
WALL_METADATA = "rfloc.recording"
"""Metadata written at the end: the team's key prefix, and the wall clock of the first and the
last clock heard [ns]."""
LIVELINESS = "@liveliness"
"""Last chunk of the channel of liveliness tokens."""


RUN_ONLY = ("versions", "trajectory", "team")
"""Entries of a :class:`RunInfo`'s config that describe the run, not the report's config."""


class RecordingError(Exception):
    """A file that is not a readable recording of a run (the message names the file)."""


_TEAM_WIDE = {"clock": "clock", "truth": "truth", "run": "run_info"}


def schema_name(key: str, prefix: str) -> str:
    """The schema name of a key's messages: ``rfloc.clock``, ``rfloc.estimate``, …"""
    rest = key[len(prefix) + 1 :].split("/")
    if len(rest) == 1 and rest[0] in _TEAM_WIDE:
        return "rfloc." + _TEAM_WIDE[rest[0]]
    if rest[:2] == ["air", "tx"]:
        return "rfloc.row"
    if rest[:2] == ["air", "rx"]:
        return "rfloc.rx_frame"
    if rest[0] == "robot" and rest[-1] == "estimate":
        return "rfloc.estimate"
    return "rfloc.unknown"


class RecordingWriter:
    """Writes the messages of one run to an MCAP file, thread-safely.

    Parameters
    ----------
    path : Path
        The file (overwritten).
    prefix : str
        The team's key prefix.
    """

    def __init__(self, path: Path, prefix: str) -> None:
        import foxglove
        from foxglove.mcap import MCAPWriteOptions

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.prefix = prefix
        self.context = foxglove.Context()
        self._foxglove = foxglove
        # no compression threads of its own on a 2-core robot computer
        options = MCAPWriteOptions(compression=None)
        self._writer = foxglove.open_mcap(
            self.path, allow_overwrite=True, context=self.context, writer_options=options
        )
        self._channels: dict[str, object] = {}
        self._lock = threading.Lock()
        self.log_time_ns = 0
        self._wall_ns: list[int] = []
        """Wall clock of the first and of the latest clock heard [ns]."""
        self.counts: Counter[str] = Counter()
        self.closed = False

    def _channel(self, key: str, schema: str | None, encoding: str):
        """The channel of ``key``, made on its first message (schema name: ``schema``, or the
        key's own)."""
        channel = self._channels.get(key)
        if channel is None:
            fg = self._foxglove
            name = schema or schema_name(key, self.prefix)
            channel = fg.Channel(
                key,
                schema=fg.Schema(name=name, encoding="", data=b""),
                message_encoding=encoding,
                context=self.context,
            )
            self._channels[key] = channel
        return channel

    def write(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """Record one message on ``key`` (at the latest clock's time, or ``log_time_ns``)."""
        with self._lock:
            if self.closed:
                return
            channel = self._channel(key, None, ENCODING)
            when = self.log_time_ns if log_time_ns is None else log_time_ns
            channel.log(payload, log_time=when)
            self.counts[key] += 1

    def write_token(self, key: str, alive: bool) -> None:
        """Record a liveliness token appearing (``alive``) or going."""
        body = json.dumps({"key": key, "kind": "put" if alive else "delete"}).encode()
        with self._lock:
            if self.closed:
                return
            topic = f"{self.prefix}/{LIVELINESS}"
            self._channel(topic, "rfloc.liveliness", "json").log(body, log_time=self.log_time_ns)
            self.counts[topic] += 1

    def write_run_info(self, info: RunInfo) -> None:
        """Store the run's description as the file's ``rfloc.run`` metadata."""
        meta = {
            "run": format_run(info.run),
            "scenario": info.scenario,
            "label": info.label,
            "seed": str(info.seed),
            "duration_s": repr(info.duration_s),
            "slot_s": repr(info.slot_s),
            "warmup_s": repr(info.warmup_s),
            "config": json.dumps(info.config, sort_keys=True),
        }
        with self._lock:
            if not self.closed:
                self._writer.write_metadata(RUN_METADATA, meta)

    def advance(self, virtual_s: float) -> None:
        """The run's virtual time of the latest clock [s]: the log time of what follows."""
        wall = time.time_ns()
        with self._lock:
            self.log_time_ns = max(self.log_time_ns, round(virtual_s * 1e9))
            self._wall_ns[1:] = [wall]
            if len(self._wall_ns) == 1:
                self._wall_ns.append(wall)

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                meta = {"prefix": self.prefix}
                if self._wall_ns:
                    meta["first_clock_unix_ns"] = str(self._wall_ns[0])
                    meta["last_clock_unix_ns"] = str(self._wall_ns[-1])
                self._writer.write_metadata(WALL_METADATA, meta)
                self._writer.close()


# -------------------------------------------------------------------------------- reading
@dataclass
class Recording:
    """What a recording holds, decoded where the analysis needs it.

    Attributes
    ----------
    path : Path
    info : RunInfo
    estimates : list of Estimate
        In the order they were recorded.
    truth : dict of int to Truth
        By slot.
    rows : list of Row
        The rows broadcast, in the order they were recorded (none with the viewer's
        certificate).
    counts : Counter of str to int
        Messages per channel (topic).
    start_ns, end_ns : int
        First and last log time [ns].
    """

    path: Path
    info: RunInfo
    estimates: list[Estimate] = field(default_factory=list)
    truth: dict[int, Truth] = field(default_factory=dict)
    rows: list[Row] = field(default_factory=list)
    counts: Counter = field(default_factory=Counter)
    start_ns: int = 0
    end_ns: int = 0
    undecodable: int = 0
    wall_s: float = 0.0
    """Wall-clock time from the first to the last clock heard [s]."""
    prefix: str = ""
    """The team's key prefix when it was recorded."""


def read_recording(path: Path) -> Recording:
    """Read a recording with the ``mcap`` package (independently of the writer).

    Raises
    ------
    RecordingError
        The file is missing, is not MCAP, or holds no ``rfloc.run`` metadata.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            if RUN_METADATA not in meta:
                raise RecordingError(
                    f"{path}: no {RUN_METADATA} metadata: not a recording of a run"
                )
            out = Recording(path, _run_info(path, meta[RUN_METADATA]))
            wall = meta.get(WALL_METADATA, {})
            out.prefix = wall.get("prefix", "")
            with contextlib.suppress(KeyError, ValueError):
                first, last = int(wall["first_clock_unix_ns"]), int(wall["last_clock_unix_ns"])
                out.wall_s = (last - first) / 1e9
            first = None
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                topic = channel.topic
                out.counts[topic] += 1
                first = message.log_time if first is None else min(first, message.log_time)
                out.end_ns = max(out.end_ns, message.log_time)
                kind = schema.name if schema is not None else ""
                try:
                    if kind == "rfloc.estimate":
                        out.estimates.append(protocol.decode_estimate(message.data))
                    elif kind == "rfloc.truth":
                        t = protocol.decode_truth(message.data)
                        out.truth[t.slot] = t
                    elif kind == "rfloc.row":
                        out.rows.append(protocol.decode_row(message.data))
                except MessageError:
                    out.undecodable += 1
            out.start_ns = first or 0
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (McapError, ValueError, EOFError, struct.error) as exc:
        raise RecordingError(f"{path}: not a readable MCAP file: {exc}") from None
    return out


def _run_info(path: Path, meta: dict[str, str]) -> RunInfo:
    try:
        return RunInfo(
            meta["scenario"],
            meta["label"],
            int(meta["seed"]),
            float(meta["duration_s"]),
            float(meta["slot_s"]),
            float(meta["warmup_s"]),
            json.loads(meta["config"]),
            run=protocol.parse_run(meta["run"]),
        )
    except (KeyError, ValueError, MessageError) as exc:
        raise RecordingError(f"{path}: bad {RUN_METADATA} metadata: {exc}") from None


def score_recording(rec: Recording) -> tuple[RunResult, dict]:
    """The run's result scored from a recording alone, and the report's parameters
    (``scenario``, ``profile``, ``warmup_s``, ``config``) as the emulator gave them.

    Raises
    ------
    RecordingError
        The recording lacks the truth of a slot or holds estimates of another run.
    """
    info = rec.info
    slots = round(info.duration_s / info.slot_s)
    missing = [k for k in range(slots) if k not in rec.truth]
    if missing:
        raise RecordingError(
            f"{rec.path}: no truth for {len(missing)} of {slots} slots (first: {missing[0]})"
        )
    ids = rec.truth[0].ids
    truth_m = np.stack([rec.truth[k].pos_m for k in range(slots)])
    t = np.array([rec.truth[k].t for k in range(slots)])
    source = info.config.get("trajectory") or f"{rec.path} (recorded truth)"
    trajectory = Trajectory(tuple(ids), t, truth_m, source=str(source))
    spec = RunSpec(trajectory, info.seed, info.duration_s, label=info.label, slot_s=info.slot_s)
    recorder = RunRecorder(spec, truth_m)
    for row in rec.rows:
        if row.run == info.run:
            recorder.add_row(row)
    for est in rec.estimates:
        if est.run != info.run:
            continue
        try:
            recorder.add(est)
        except MessageError:
            continue  # what the emulator refused too (a second estimate, out of place)
    result = recorder.result(slots, wall_s=rec.wall_s)
    params = {
        "scenario": info.scenario,
        "profile": recorder.profiles.most_common(1)[0][0] if recorder.profiles else "unknown",
        "warmup_s": info.warmup_s,
        "config": {k: v for k, v in info.config.items() if k not in RUN_ONLY},
    }
    return result, params
