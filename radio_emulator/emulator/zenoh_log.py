"""What the router's access control refuses, made visible (``docs/design.md`` §8).

Zenoh reports each access-control decision only in its own log (Rust ``tracing``, written to
the process's standard output, at trace level, authorized ones too). Under access control the
emulator enables that log and reads its own standard output through a pipe
(:class:`AccessDenials`): decisions that allow are discarded, each denial is counted by peer
(certificate name), action and key, the first of each kind is logged as a warning naming the
peer, and every other line goes on to the original standard output.

The pipe's write end is non-blocking and large (1 MiB): if this reader falls behind (a flood of
denied messages), Zenoh's log drops lines -- the counts are then lower bounds -- rather than
stalling the router's threads on a full pipe.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import threading
import time
from collections import Counter

from rfloc_agent.net.security import AccessDecisions, Denial, team_key_expressions
from rfloc_agent.wire.protocol import Keys

log = logging.getLogger("rfloc.emulator")

PIPE_BYTES = 1 << 20
"""Size asked for the pipe that carries Zenoh's log [bytes] (Linux ``F_SETPIPE_SZ``)."""
MAX_KINDS = 256
"""Distinct (peer, action, key) counted one by one; more are counted as ``(other)``."""
JOIN_TIMEOUT_S = 2.0
READ_BYTES = 1 << 16
BATCH_S = 0.02
"""Pause after a short read [s]: Zenoh writes its log line by line, and waking the reader
(and taking the GIL from the emulator's loop) for each line cost 14 % of a lockstep run's speed
under access control."""
_ACL = b"access_control"
_ALLOWED = b" is authorized to "
_DENIED = b" is unauthorized to "
_CACHING = b"caching permissions for"


class AccessDenials:
    """Reads the process's standard output (fd 1) while active; counts the router's denials.

    Use as a context manager around the router's session, after setting Zenoh's log filter to
    include :data:`rfloc_agent.net.security.ACL_TRACE`.

    Parameters
    ----------
    keys : rfloc_agent.wire.protocol.Keys
        The team's keys (:class:`rfloc_agent.net.security.AccessDecisions` needs them).
    fd : int
        The descriptor Zenoh's log is written to.

    Attributes
    ----------
    counts : collections.Counter of str to int
        Denials by ``"<peer> may not <action> on <key>"`` (one per message) and
        ``"<peer> declared <key> but may not use it"`` (one per declaration).
    """

    def __init__(self, keys: Keys, fd: int = 1) -> None:
        self.counts: Counter[str] = Counter()
        self._decisions = AccessDecisions(team_key_expressions(keys))
        self._fd = fd
        self._saved: int | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)

    def __enter__(self) -> AccessDenials:
        read, write = os.pipe()
        with contextlib.suppress(OSError):  # not on every kernel; the default 64 KiB then
            fcntl.fcntl(write, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        os.set_blocking(write, False)
        self._saved = os.dup(self._fd)
        os.dup2(write, self._fd)
        os.close(write)
        self._thread = threading.Thread(
            target=self._read, args=(read, self._saved), name="zenoh-log", daemon=True
        )
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is None:
            return
        os.dup2(self._saved, self._fd)  # closes the pipe's write end: the reader sees its end
        if self._thread is not None:
            self._thread.join(JOIN_TIMEOUT_S)
        os.close(self._saved)
        self._saved = None

    def _read(self, read: int, out: int) -> None:
        rest = b""
        with open(read, "rb", buffering=0) as pipe:  # closes the descriptor in every path
            while chunk := pipe.read(READ_BYTES):
                if len(chunk) < READ_BYTES:
                    time.sleep(BATCH_S)  # let lines gather: one wake-up (and GIL) for many
                lines = (rest + chunk).split(b"\n")
                rest = lines.pop()
                passed = [line for line in lines if not self._decided(line)]
                if passed:
                    _write_all(out, b"\n".join(passed) + b"\n")
            if rest and not self._decided(rest):
                _write_all(out, rest)

    def _decided(self, line: bytes) -> bool:
        """True for Zenoh's lines of access-control decisions (the denials counted), False
        for every other line."""
        if _ACL not in line:
            return False
        allowed = _ALLOWED in line
        if allowed and not self._decisions.caching:
            return True  # the common line: fast
        if not (allowed or _DENIED in line or _CACHING in line):
            return False
        denial = self._decisions.feed(line.decode("utf-8", "replace"))
        if denial is not None:
            self._count(denial)
        return True

    def _count(self, denial: Denial) -> None:
        kind = str(denial)
        with self._lock:
            if kind not in self.counts and len(self.counts) >= MAX_KINDS:
                kind = "(other)"
            self.counts[kind] += 1
            first = self.counts[kind] == 1
        if first:
            log.warning("access control denied: %s", kind)


def _write_all(fd: int, data: bytes) -> None:
    with contextlib.suppress(OSError):  # a closed or full standard output loses the line
        while data:
            data = data[os.write(fd, data) :]
