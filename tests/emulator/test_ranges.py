"""Measured ranges as the radio (``radio_emulator/world/ranges.py``): a range file read and
checked row by row, unusable rows dropped and counted, and each query answered by the pair's
nearest unused exchange within the tolerance."""

from __future__ import annotations

import pytest

from radio_emulator.world.ranges import MAX_RANGE_M, RangeFileError, RangePlayback, read_ranges

ROBOTS = (1, 2, 3)
SPAN = (0.0, 10.0)


def write(tmp_path, text: str):
    path = tmp_path / "ranges.csv"
    path.write_text(text)
    return path


def test_a_query_takes_the_pairs_nearest_unused_exchange_within_the_tolerance(tmp_path):
    path = write(tmp_path, "t,i,j,range_m\n1.00,1,2,3.10\n1.04,2,1,3.20\n1.50,1,3,5.00\n")
    ranges = read_ranges(path, ROBOTS, SPAN)
    assert ranges.exchanges == 3 and not ranges.has_rssi and not ranges.dropped
    radio = RangePlayback(ranges, tolerance_s=0.1)
    assert radio.take(2, 1, 1.03) == (3.20, None)  # either order; the nearest
    assert radio.take(1, 2, 1.03) == (3.10, None)  # used once: the next nearest
    assert radio.take(1, 2, 1.03) is None  # both used: the exchange is lost
    assert radio.take(1, 3, 1.30) is None  # 0.2 s away
    assert radio.take(3, 1, 1.45) == (5.00, None)
    assert radio.take(2, 3, 1.0) is None  # a pair never ranged
    assert (radio.answered, radio.lost) == (3, 3)
    assert radio.offset_sum_s == pytest.approx(0.01 + 0.03 + 0.05)
    # another run's playback starts afresh: the file's data are not used up
    assert RangePlayback(ranges, 0.1).take(1, 2, 1.03) == (3.20, None)


@pytest.mark.parametrize("rate_hz", [1.0, 7.4, 25.0])
def test_pairs_ranged_from_1_to_25_hz_answer_every_query_of_their_rate(tmp_path, rate_hz):
    n = int(8 * rate_hz)
    rows = "".join(f"{k / rate_hz:.6f},1,2,{2 + k * 0.01:.3f}\n" for k in range(n))
    ranges = read_ranges(write(tmp_path, "t,i,j,range_m\n" + rows), ROBOTS, SPAN)
    tolerance = 0.5 / rate_hz
    radio = RangePlayback(ranges, tolerance)
    got = [radio.take(1, 2, k / rate_hz + 0.3 * tolerance) for k in range(n)]
    assert [g[0] for g in got] == pytest.approx([2 + k * 0.01 for k in range(n)])


def test_rssi_is_read_when_the_file_has_it(tmp_path):
    path = write(tmp_path, "t,i,j,range_m,rssi_dbm\n2.0,1,3,4.5,-61.5\n")
    ranges = read_ranges(path, ROBOTS, SPAN)
    assert ranges.has_rssi and RangePlayback(ranges).take(1, 3, 2.0) == (4.5, -61.5)
    assert ranges.measurements == "ToF + RSSI"


def test_unusable_rows_are_dropped_and_counted_by_reason(tmp_path):
    text = (
        "t,i,j,range_m\n"
        "1.0,1,2,3.0\n"
        "1.0,2,1,3.5\n"  # the same pair at the same time: a repeat
        "2.0,1,9,3.0\n"  # robot 9 is not in the truth
        "11.0,1,2,3.0\n"  # after the truth's span
        "-0.5,1,2,3.0\n"  # before it
    )
    ranges = read_ranges(write(tmp_path, text), ROBOTS, SPAN)
    assert ranges.exchanges == 1
    assert ranges.dropped == {
        "a pair's exchange repeated at one time": 1,
        "robot not in the truth": 1,
        "outside the truth's time span": 2,
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t,i,range_m\n1,1,2\n", ":1: header must have t, i, j, range_m"),
        ("t,i,j,range_m\n1.0,1,2,abc\n", ":2: field 'range_m': not a number: 'abc'"),
        ("t,i,j,range_m\n1.0,1,2,3\n1.0,x,2,3\n", ":3: field 'i': not an integer: 'x'"),
        ("t,i,j,range_m\nnan,1,2,3\n", ":2: field 't': not finite"),
        ("t,i,j,range_m\n1.0,2,2,3\n", ":2: field 'j': a robot ranges another"),
        ("t,i,j,range_m\n1.0,1,2,-0.2\n", ":2: field 'range_m': must be in [0,"),
        (f"t,i,j,range_m\n1.0,1,2,{MAX_RANGE_M + 1}\n", ":2: field 'range_m': must be in"),
        ("t,i,j,range_m\n", "no usable exchange"),
        (
            "t,i,j,range_m\n1.0,7,8,3\n",
            "no usable exchange (dropped: {'robot not in the truth': 1})",
        ),
    ],
)
def test_a_bad_file_names_the_file_line_and_field(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(RangeFileError) as error:
        read_ranges(path, ROBOTS, SPAN)
    assert str(error.value).startswith(str(path)) and message in str(error.value)


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(RangeFileError, match="cannot open"):
        read_ranges(tmp_path / "none.csv", ROBOTS, SPAN)
