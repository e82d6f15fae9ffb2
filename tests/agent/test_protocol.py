"""Wire protocol: round trips (hypothesis), validation of every field, key expressions."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent import protocol as p
from rfloc_agent.messages import Clock, Estimate, RangeQuery, RangeReply, Row, RxFrame, Truth
from rfloc_agent.tdma import SLOT_S

ids_st = st.lists(st.integers(0, 2**31 - 1), min_size=2, max_size=12, unique=True)
finite = st.floats(0.0, 1e4, allow_nan=False)


@st.composite
def rows(draw):
    ids = draw(ids_st)
    n = len(ids)
    d = draw(st.lists(finite, min_size=n, max_size=n))
    var = draw(st.lists(st.one_of(finite, st.just(math.inf)), min_size=n, max_size=n))
    return Row(ids[0], draw(st.integers(0, 2**40)), tuple(ids), np.array(d), np.array(var))


@st.composite
def estimates(draw):
    ids = draw(ids_st)
    n = len(ids)
    pos = draw(st.lists(st.floats(-1e5, 1e5), min_size=2 * n, max_size=2 * n))
    cov = draw(st.lists(st.floats(0, 1e3), min_size=4 * n, max_size=4 * n))
    link_var = draw(
        st.one_of(
            st.none(),
            st.lists(
                st.one_of(st.floats(0, 1e3), st.just(math.inf)), min_size=n * n, max_size=n * n
            ),
        )
    )
    return Estimate(
        ids[-1],
        draw(st.integers(0, 2**40)),
        draw(st.floats(0, 1e6)),
        tuple(ids),
        np.array(pos).reshape(n, 2),
        np.array(cov).reshape(n, 2, 2),
        draw(st.sampled_from(["paper", "improved"])),
        link_var_m2=None if link_var is None else np.array(link_var).reshape(n, n),
    )


@given(rows())
def test_row_round_trip(row):
    back = p.decode_row(p.encode(row), row.src)
    assert (back.src, back.slot, back.ids) == (row.src, row.slot, row.ids)
    np.testing.assert_array_equal(back.d_m, row.d_m)
    np.testing.assert_array_equal(back.var_m2, row.var_m2)


@given(rows(), st.floats(-97, -35))
def test_rx_frame_round_trip(row, rssi):
    back = p.decode_rx_frame(p.encode(RxFrame(row, rssi)))
    assert back.rssi_dbm == rssi and back.row.ids == row.ids
    np.testing.assert_array_equal(back.row.var_m2, row.var_m2)


@given(estimates())
def test_estimate_round_trip(est):
    back = p.decode_estimate(p.encode(est), est.src)
    assert (back.src, back.slot, back.t, back.ids, back.profile) == (
        est.src,
        est.slot,
        est.t,
        est.ids,
        est.profile,
    )
    np.testing.assert_array_equal(back.pos_m, est.pos_m)
    np.testing.assert_array_equal(back.cov_m2, est.cov_m2)
    if est.link_var_m2 is None:
        assert back.link_var_m2 is None
    else:
        np.testing.assert_array_equal(back.link_var_m2, est.link_var_m2)


@given(st.integers(0, 2**40), ids_st, st.booleans())
def test_clock_round_trip(slot, team, end):
    clock = Clock(slot, slot * SLOT_S, team[0], tuple(team), end)
    assert p.decode_clock(p.encode(clock)) == clock


def test_range_and_truth_round_trip():
    reply = RangeReply(7, 1, 2, 3.5, -61.0)
    assert p.decode_range_reply(p.encode(reply), 1, 2) == reply
    assert p.decode_range_query(p.encode(RangeQuery(9))) == RangeQuery(9)
    truth = Truth(3, 0.15, (1, 2), np.array([[0.0, 1.0], [2.0, 3.0]]))
    back = p.decode_truth(p.encode(truth))
    np.testing.assert_array_equal(back.pos_m, truth.pos_m)


def _row_body(**changes):
    body = {
        "v": 1,
        "type": "row",
        "src": 1,
        "slot": 4,
        "ids": [1, 2, 3],
        "d_m": [0.0, 2.0, 3.0],
        "var_m2": [0.0, 0.5, math.inf],
    }
    body.update(changes)
    return msgpack.packb({k: v for k, v in body.items() if v is not ...})


@pytest.mark.parametrize(
    "payload, message",
    [
        (b"\xc1\x00garbage", "not msgpack"),
        (msgpack.packb([1, 2, 3]), "must be a map"),
        (_row_body(v=2), "unsupported schema version"),
        (_row_body(v=True), "unsupported schema version"),
        (_row_body(type="estimate"), "expected type 'row'"),
        (_row_body(src=2), "does not match the key"),
        (_row_body(src=...), "missing field 'src'"),
        (_row_body(slot=-1), "'slot' must be an integer"),
        (_row_body(slot=1.5), "'slot' must be an integer"),
        (_row_body(ids=[1, 1, 3]), "not unique"),
        (_row_body(ids=[1, "2", 3]), "bad robot id"),
        (_row_body(d_m=[0.0, 2.0]), "must have shape"),
        (_row_body(d_m=[0.0, math.nan, 3.0]), "finite distances"),
        (_row_body(d_m=[0.0, math.inf, 3.0]), "finite distances"),
        (_row_body(d_m=[0.0, -2.0, 3.0]), "finite distances"),
        (_row_body(d_m=[0.0, 2e6, 3.0]), "finite distances"),
        (_row_body(d_m=[0.0, "2", 3.0]), "must hold numbers"),
        (_row_body(d_m=[0.0, True, 3.0]), "not booleans"),
        (_row_body(d_m=[[0.0], [1.0], [2.0]]), "must have shape"),
        (_row_body(var_m2=[0.0, -0.5, 1.0]), "variances"),
        (_row_body(var_m2=[0.0, math.nan, 1.0]), "variances"),
        (_row_body(var_m2=[0.0, -math.inf, 1.0]), "variances"),
        (_row_body(ids=[2, 3, 4]), "does not list it"),
        (b"\x00" * (p.MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
)
def test_bad_rows_are_rejected_with_a_reason(payload, message):
    with pytest.raises(p.ProtocolError, match=message):
        p.decode_row(payload, 1)


def test_bad_estimates_are_rejected():
    est = Estimate(1, 5, 0.25, (1, 2), np.zeros((2, 2)), np.zeros((2, 2, 2)), "paper")
    body = msgpack.unpackb(p.encode(est))
    for field, value, message in [
        ("pos_m", [[0.0, math.inf], [1.0, 1.0]], "finite positions"),
        ("cov_m2", [[[-1.0, 0], [0, 1.0]], [[1.0, 0], [0, 1.0]]], "negative variances"),
        ("profile", "Bad Profile!", "short lower-case"),
        ("t", math.nan, "finite number"),
        ("link_var_m2", [[0.0, -1.0], [1.0, 0.0]], "variances"),
        ("link_var_m2", [[0.0, math.nan], [1.0, 0.0]], "variances"),
        ("link_var_m2", [0.0, 1.0], "must have shape"),
        ("pos_m", [[0.0, 0.0], [1.0]], "must have shape"),  # ragged
        ("pos_m", [[0.0, 0.0], 1.0], "must have shape"),  # an entry not a list
        ("pos_m", [[0.0, 0.0], [1.0, [2.0]]], "must have shape"),  # too deep
        ("pos_m", [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "must have shape"),  # too many
        ("pos_m", [[0.0, 0.0], "ab"], "must have shape"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [[1.0, 0], [0]]], "must have shape"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [1.0, 0.0]], "must have shape"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [[1.0, 0], [0, True]]], "not booleans"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [[1.0, 0], [0, "1"]]], "got str"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [[1.0, 0], [0, None]]], "got NoneType"),
        ("cov_m2", [[[0.0, 0], [0, 0]], [[1.0, math.nan], [0, 1.0]]], "finite covariances"),
    ]:
        bad = dict(body, **{field: value})
        with pytest.raises(p.ProtocolError, match=message):
            p.decode_estimate(msgpack.packb(bad), 1)


def test_unknown_link_variances_may_be_infinite_and_nothing_else():
    est = Estimate(1, 5, 0.25, (1, 2), np.zeros((2, 2)), np.zeros((2, 2, 2)), "paper")
    body = dict(msgpack.unpackb(p.encode(est)), link_var_m2=[[0.0, math.inf], [math.inf, 0.0]])
    back = p.decode_estimate(msgpack.packb(body), 1)
    assert back.link_var_m2[0, 1] == math.inf
    body["pos_m"] = [[0.0, 0.0], [math.inf, 0.0]]
    with pytest.raises(p.ProtocolError, match="finite positions"):
        p.decode_estimate(msgpack.packb(body), 1)


def test_integer_entries_decode_as_float_arrays():
    est = Estimate(1, 5, 0.25, (1, 2), np.zeros((2, 2)), np.zeros((2, 2, 2)), "paper")
    body = dict(msgpack.unpackb(p.encode(est)), pos_m=[[0, 0], [3, 4]])
    body["cov_m2"] = [[[0, 0], [0, 0]], [[2, 1], [1, 5]]]
    back = p.decode_estimate(msgpack.packb(body), 1)
    assert back.pos_m.dtype == back.cov_m2.dtype == np.float64
    np.testing.assert_array_equal(back.cov_m2[1], [[2.0, 1.0], [1.0, 5.0]])
    row = p.decode_row(_row_body(d_m=[0, 2, 3]), 1)
    assert row.d_m.dtype == np.float64 and row.d_m.tolist() == [0.0, 2.0, 3.0]


def test_bad_clock_and_reply():
    clock = msgpack.unpackb(p.encode(Clock(3, 0.15, 1, (1, 2, 3))))
    with pytest.raises(p.ProtocolError, match="owner 9 is not in the team"):
        p.decode_clock(msgpack.packb(dict(clock, owner=9)))
    with pytest.raises(p.ProtocolError, match="'end' must be a boolean"):
        p.decode_clock(msgpack.packb(dict(clock, end=1)))
    reply = p.encode(RangeReply(7, 1, 2, 3.5, -61.0))
    with pytest.raises(p.ProtocolError, match="dst 2 does not match"):
        p.decode_range_reply(reply, 1, 3)
    with pytest.raises(p.ProtocolError, match="rssi_dbm"):
        p.decode_range_reply(msgpack.packb(dict(msgpack.unpackb(reply), rssi_dbm=1e6)), 1, 2)


@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_but_protocol_errors(data):
    for decode in (
        p.decode_clock,
        p.decode_row,
        p.decode_rx_frame,
        p.decode_estimate,
        p.decode_truth,
        p.decode_range_query,
    ):
        try:
            decode(data)
        except p.ProtocolError:
            pass


def test_keys():
    k = p.Keys.for_team("blue")
    assert k.prefix == "rfloc/blue"
    assert k.tx(3) == "rfloc/blue/air/tx/3"
    assert k.range(1, 2) == "rfloc/blue/air/range/1/2"
    assert k.estimate(4) == "rfloc/blue/robot/4/estimate"
    assert k.alive("agent", 5) == "rfloc/blue/alive/agent/5"
    assert k.robot_in("rfloc/blue/air/range/1/2", k.range("*", "*")) == [1, 2]
    assert p.Keys.for_team("x", prefix="lab/run7").clock == "lab/run7/clock"
    with pytest.raises(p.ProtocolError, match="not a robot id"):
        k.robot_in("rfloc/blue/air/tx/abc", k.tx("*"))
    with pytest.raises(p.ProtocolError, match="unexpected key"):
        k.robot_in("rfloc/red/air/tx/1", k.tx("*"))
    for bad in ("", "a//b", "/a", "a/*", "a/**/b", "a/$b"):
        with pytest.raises(ValueError, match="bad key prefix"):
            p.Keys(bad)


@given(rows(), st.floats(-97, -35))
def test_rx_frame_encoder_equals_encode(row, rssi):
    assert p.RxFrameEncoder(row).encode(rssi) == p.encode(RxFrame(row, rssi))
