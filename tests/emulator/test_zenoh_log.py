"""The emulator's reader of Zenoh's log (``radio_emulator.emulator.zenoh_log``): decisions are taken
out of the stream and the denials counted, every other line goes on unchanged."""

from __future__ import annotations

import os

from radio_emulator.emulator.zenoh_log import MAX_KINDS, AccessDenials
from rfloc_agent.wire.protocol import Keys

KEYS = Keys("rfloc/lab")
LINE = (
    "2026-12-16T16:48:17Z TRACE rx-1 ThreadId(9) zenoh::net::routing::interceptor::"
    "access_control: ab on Interface(lo)+CertCommonName({cn})+Transport(Tls)+ab is {v} to "
    "Put (ingress) on {key}\n"
)


def test_denials_are_counted_and_other_lines_pass(tmp_path):
    out = tmp_path / "stdout"
    fd = os.open(out, os.O_WRONLY | os.O_CREAT)
    try:
        with AccessDenials(KEYS, fd=fd) as denials:
            os.write(fd, b"a line of the emulator\n")
            for _ in range(1000):  # the common case: allowed, dropped from the stream
                os.write(fd, LINE.format(cn="robot-2", v="authorized", key=KEYS.tx(2)).encode())
            for _ in range(3):
                os.write(fd, LINE.format(cn="robot-2", v="unauthorized", key=KEYS.tx(3)).encode())
            os.write(fd, b"WARN zenoh_link_tls: received fatal alert\nno newline at the end")
        assert os.write(fd, b"\nafter\n") > 0  # the descriptor is the file's again
    finally:
        os.close(fd)
    refused = f"robot-2 (interface lo) may not Put (ingress) on {KEYS.tx(3)}"
    assert denials.snapshot() == {refused: 3}
    assert out.read_text() == (
        "a line of the emulator\nWARN zenoh_link_tls: received fatal alert\n"
        "no newline at the end\nafter\n"
    )


def test_distinct_denials_are_bounded(tmp_path):
    fd = os.open(tmp_path / "stdout", os.O_WRONLY | os.O_CREAT)
    try:
        with AccessDenials(KEYS, fd=fd) as denials:
            for i in range(MAX_KINDS + 10):
                line = LINE.format(cn=f"robot-{i}", v="unauthorized", key=KEYS.tx(0))
                os.write(fd, line.encode())
    finally:
        os.close(fd)
    counts = denials.snapshot()
    assert len(counts) == MAX_KINDS + 1 and counts["(other)"] == 10
    assert denials.total == MAX_KINDS + 10
