"""Wire protocol: round trips (hypothesis), validation of every field, key expressions."""

import math
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rfloc_agent.wire import protocol as p
from rfloc_agent.wire.messages import (
    Clock,
    Estimate,
    RangeQuery,
    RangeReply,
    Row,
    RunInfo,
    RxFrame,
    Truth,
)
from rfloc_agent.wire.tdma import SLOT_S

ids_st = st.lists(st.integers(0, 2**31 - 1), min_size=2, max_size=12, unique=True)
finite = st.floats(0.0, 1e4, allow_nan=False)
runs = st.integers(0, 2**64 - 1)


@st.composite
def rows(draw):
    ids = draw(ids_st)
    n = len(ids)
    d = draw(st.lists(finite, min_size=n, max_size=n))
    var = draw(st.lists(st.one_of(finite, st.just(math.inf)), min_size=n, max_size=n))
    slot = draw(st.integers(0, 2**40))
    exchange = draw(st.none() | st.tuples(st.sampled_from(ids[1:]), st.floats(-1e4, 1e4)))
    return Row(
        ids[0], slot, tuple(ids), np.array(d), np.array(var), run=draw(runs), exchange=exchange
    )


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
        run=draw(runs),
    )


@given(rows())
def test_row_round_trip(row):
    back = p.decode_row(p.encode(row), row.src)
    assert (back.src, back.slot, back.ids, back.run) == (row.src, row.slot, row.ids, row.run)
    assert back.exchange == row.exchange
    np.testing.assert_array_equal(back.d_m, row.d_m)
    np.testing.assert_array_equal(back.var_m2, row.var_m2)


RSSI = st.none() | st.floats(-97, -35)
"""A frame's or an exchange's RSSI: None when the radio measures none (recorded ToF ranges)."""


@given(rows(), RSSI)
def test_rx_frame_round_trip(row, rssi):
    back = p.decode_rx_frame(p.encode(RxFrame(row, rssi, run=row.run)))
    assert back.rssi_dbm == rssi and back.row.ids == row.ids
    assert back.row.exchange == row.exchange
    assert back.run == back.row.run == row.run
    np.testing.assert_array_equal(back.row.var_m2, row.var_m2)


@given(estimates())
def test_estimate_round_trip(est):
    back = p.decode_estimate(p.encode(est), est.src)
    assert (back.src, back.slot, back.t, back.ids, back.profile, back.run) == (
        est.src,
        est.slot,
        est.t,
        est.ids,
        est.profile,
        est.run,
    )
    np.testing.assert_array_equal(back.pos_m, est.pos_m)
    np.testing.assert_array_equal(back.cov_m2, est.cov_m2)
    if est.link_var_m2 is None:
        assert back.link_var_m2 is None
    else:
        np.testing.assert_array_equal(back.link_var_m2, est.link_var_m2)


@given(st.integers(0, 2**40), st.integers(1, 2**40), ids_st, runs, st.booleans())
def test_clock_round_trip(slot, slots, team, run, lockstep):
    slot = min(slot, slots)
    end = slot == slots
    clock = Clock(
        slot, slot * SLOT_S, team[0], tuple(team), end, slots=slots, lockstep=lockstep, run=run
    )
    assert p.decode_clock(p.encode(clock)) == clock


@given(runs, RSSI)
def test_range_and_truth_round_trip(run, rssi):
    reply = RangeReply(7, 1, 2, 3.5, rssi, run=run)
    assert p.decode_range_reply(p.encode(reply), 1, 2) == reply
    assert p.decode_range_query(p.encode(RangeQuery(9, run=run))) == RangeQuery(9, run=run)
    truth = Truth(3, 0.15, (1, 2), np.array([[0.0, 1.0], [2.0, 3.0]]), run=run)
    back = p.decode_truth(p.encode(truth))
    np.testing.assert_array_equal(back.pos_m, truth.pos_m)
    assert back.run == run


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**53), 2**53)
    | st.text(max_size=20)
    | st.floats(allow_nan=False, allow_infinity=False),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@given(
    st.text(max_size=40),
    st.text(max_size=40),
    st.integers(0, 2**64 - 1),
    st.floats(0, 1e6),
    st.dictionaries(st.text(max_size=10), json_values, max_size=8),
    runs,
)
def test_run_info_round_trips(scenario, label, seed, duration, config, run):
    info = RunInfo(scenario, label, seed, duration, SLOT_S, 10.0, config, run=run)
    assert p.decode_run_info(p.encode(info)) == info


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"config": "[1, 2]"}, "must be a JSON object"),
        ({"config": "{not json"}, "is not JSON"),
        ({"scenario": 3}, "'scenario' must be a string"),
        ({"label": "x" * 300}, "'label' must be a string"),
        ({"slot_s": 0.0}, "'slot_s'"),
        ({"seed": -1}, "'seed'"),
    ],
)
def test_a_bad_run_info_is_refused(change, message):
    body = msgpack.unpackb(p.encode(RunInfo("paper", "run 1", 1, 60.0, SLOT_S, 10.0, {})))
    with pytest.raises(p.ProtocolError, match=message):
        p.decode_run_info(msgpack.packb({**body, **change}))


def test_the_run_given_to_encode_replaces_the_messages_own():
    row = Row(1, 4, (1, 2), [0.0, 2.0], [0.0, 0.5])  # made by the estimator: run 0
    assert row.run == 0 and p.decode_row(p.encode(row, 2**64 - 1)).run == 2**64 - 1
    assert p.decode_rx_frame(p.RxFrameEncoder(row, 7).encode(-50.0)).run == 7


def _row_body(**changes):
    """A row's payload in schema version 2 (arrays as nested lists, as recordings made before
    version 3 hold them), with ``changes``; ``...`` removes a field."""
    body = {
        "v": 2,
        "type": "row",
        "run": 1,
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
        (_row_body(v=1), "unsupported schema version"),
        (_row_body(v=4), "unsupported schema version"),
        (_row_body(run=...), "missing field 'run'"),
        (_row_body(run=-1), "'run' must be an integer"),
        (_row_body(run="0a"), "'run' must be an integer"),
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
    clock = msgpack.unpackb(p.encode(Clock(3, 0.15, 1, (1, 2, 3), slots=10, run=5)))
    with pytest.raises(p.ProtocolError, match="owner 9 is not in the team"):
        p.decode_clock(msgpack.packb(dict(clock, owner=9)))
    with pytest.raises(p.ProtocolError, match="'end' must be a boolean"):
        p.decode_clock(msgpack.packb(dict(clock, end=1)))
    # only the final clock, of slot `slots`, ends a run; no clock lies beyond it
    with pytest.raises(p.ProtocolError, match="only the final clock, of slot 10, ends the run"):
        p.decode_clock(msgpack.packb(dict(clock, end=True)))
    with pytest.raises(p.ProtocolError, match="only the final clock"):
        p.decode_clock(msgpack.packb(dict(clock, slot=10)))  # the last slot, not marked end
    with pytest.raises(p.ProtocolError, match="only the final clock"):
        p.decode_clock(msgpack.packb(dict(clock, slot=11)))
    with pytest.raises(p.ProtocolError, match="'slots' must be an integer"):
        p.decode_clock(msgpack.packb(dict(clock, slots=0)))
    with pytest.raises(p.ProtocolError, match="'lockstep' must be a boolean"):
        p.decode_clock(msgpack.packb(dict(clock, lockstep=1)))
    final = p.decode_clock(msgpack.packb(dict(clock, slot=10, end=True)))
    assert final.end and final.slot == final.slots == 10
    reply = p.encode(RangeReply(7, 1, 2, 3.5, -61.0, run=5))
    with pytest.raises(p.ProtocolError, match="dst 2 does not match"):
        p.decode_range_reply(reply, 1, 3)
    with pytest.raises(p.ProtocolError, match="rssi_dbm"):
        p.decode_range_reply(msgpack.packb(dict(msgpack.unpackb(reply), rssi_dbm=1e6)), 1, 2)
    without = {k: v for k, v in msgpack.unpackb(reply).items() if k != "rssi_dbm"}
    with pytest.raises(p.ProtocolError, match="rssi_dbm"):  # nil, not left out
        p.decode_range_reply(msgpack.packb(without), 1, 2)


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
    assert k.agent_token(5, "a1b2") == "rfloc/blue/alive/agent/5/a1b2"
    assert k.agent_token(5) == "rfloc/blue/alive/agent/5/*"
    assert k.agent_of_token("rfloc/blue/alive/agent/5/a1b2") == (5, "a1b2")
    assert k.emulator_token(0xABC) == "rfloc/blue/alive/emulator/0000000000000abc"
    assert k.emulator_token() == "rfloc/blue/alive/emulator/*"
    assert k.run_of_token(k.emulator_token(2**64 - 1)) == 2**64 - 1
    for bad in ("rfloc/blue/alive/agent/5", "rfloc/blue/alive/agent/x/a1", "rfloc/blue/a/5/a1"):
        with pytest.raises(p.ProtocolError):
            k.agent_of_token(bad)
    for bad in ("rfloc/blue/alive/emulator/0", "rfloc/red/alive/emulator/0000000000000abc"):
        with pytest.raises(p.ProtocolError):
            k.run_of_token(bad)
    assert k.robot_in("rfloc/blue/air/range/1/2", k.range("*", "*")) == [1, 2]
    assert p.Keys.for_team("x", prefix="lab/run7").clock == "lab/run7/clock"
    with pytest.raises(p.ProtocolError, match="not a robot id"):
        k.robot_in("rfloc/blue/air/tx/abc", k.tx("*"))
    with pytest.raises(p.ProtocolError, match="unexpected key"):
        k.robot_in("rfloc/red/air/tx/1", k.tx("*"))
    for bad in ("", "a//b", "/a", "a/*", "a/**/b", "a/$b"):
        with pytest.raises(ValueError, match="bad key prefix"):
            p.Keys(bad)


@given(rows(), RSSI)
def test_rx_frame_encoder_equals_encode(row, rssi):
    frame = RxFrame(row, rssi, run=row.run)
    assert p.RxFrameEncoder(row).encode(rssi) == p.encode(frame)
    assert p.RxFrameEncoder(row, 9).encode(rssi) == p.encode(frame, 9)


def _wire(values) -> bytes:
    """Entries as version 3 sends them: little-endian float64 bytes."""
    return np.asarray(values, dtype="<f8").tobytes()


def test_arrays_travel_as_little_endian_float64_bytes():
    row = Row(1, 4, (1, 2, 3), [0.0, 2.0, 3.0], [0.0, 0.5, math.inf], run=1)
    body = msgpack.unpackb(p.encode(row))
    assert body["v"] == p.SCHEMA_VERSION == 3
    assert body["d_m"] == struct.pack("<3d", 0.0, 2.0, 3.0)
    assert body["var_m2"] == struct.pack("<3d", 0.0, 0.5, math.inf)


@given(estimates())
def test_version_2_payloads_decode_as_version_3(est):
    """A recording made before version 3 (arrays as nested lists) decodes to the same
    message."""
    body = msgpack.unpackb(p.encode(est))
    shapes = {"pos_m": est.pos_m.shape, "cov_m2": est.cov_m2.shape}
    if est.link_var_m2 is not None:
        shapes["link_var_m2"] = est.link_var_m2.shape
    old = dict(body, v=2)
    for name, shape in shapes.items():
        old[name] = np.frombuffer(body[name], dtype="<f8").reshape(shape).tolist()
    back, back_old = p.decode_estimate(p.encode(est)), p.decode_estimate(msgpack.packb(old))
    for name in shapes:
        np.testing.assert_array_equal(getattr(back_old, name), getattr(back, name))
        np.testing.assert_array_equal(getattr(back, name), getattr(est, name))


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"d_m": _wire([0.0, 2.0])}, "must hold 3 entries of 8 bytes"),
        ({"d_m": _wire([0.0, 2.0, 3.0])[:-1]}, "must hold 3 entries"),
        ({"d_m": b""}, "must hold 3 entries"),
        ({"d_m": _wire([0.0, math.nan, 3.0])}, "finite distances"),
        ({"d_m": _wire([0.0, math.inf, 3.0])}, "finite distances"),
        ({"d_m": _wire([0.0, -2.0, 3.0])}, "finite distances"),
        ({"d_m": _wire([0.0, 2e6, 3.0])}, "finite distances"),
        ({"var_m2": _wire([0.0, -0.5, 1.0])}, "variances"),
        ({"var_m2": _wire([0.0, math.nan, 1.0])}, "variances"),
        ({"var_m2": _wire([0.0, -math.inf, 1.0])}, "variances"),
        ({"d_m": "abc"}, "must have shape"),
    ],
)
def test_bad_arrays_in_bytes_are_rejected_with_a_reason(changes, message):
    good = {"v": 3, "d_m": _wire([0.0, 2.0, 3.0]), "var_m2": _wire([0.0, 0.5, math.inf])}
    assert p.decode_row(_row_body(**good), 1).var_m2[2] == math.inf
    with pytest.raises(p.ProtocolError, match=message):
        p.decode_row(_row_body(**{**good, **changes}), 1)


@pytest.mark.parametrize("n", [3, 8, 9, 20])
def test_large_and_small_arrays_are_checked_alike(n):
    """Arrays of more than 64 entries are checked by numpy, smaller ones one by one: both
    refuse the same entries and keep +inf only as an unknown variance."""
    ids = tuple(range(1, n + 1))
    link_var = np.ones((n, n))
    link_var[0, 1] = math.inf
    est = Estimate(
        1, 5, 0.25, ids, np.zeros((n, 2)), np.zeros((n, 2, 2)), "improved", link_var_m2=link_var
    )
    body = msgpack.unpackb(p.encode(est))
    assert p.decode_estimate(msgpack.packb(body), 1).link_var_m2[0, 1] == math.inf
    for bad in (math.nan, -1.0, -math.inf, 2 * p.MAX_VARIANCE_M2):
        values = link_var.copy()
        values[-1, -2] = bad
        with pytest.raises(p.ProtocolError, match="variances in"):
            p.decode_estimate(msgpack.packb(dict(body, link_var_m2=_wire(values))), 1)
    for bad in (math.inf, math.nan, 2 * p.MAX_POSITION_M):
        pos = np.zeros((n, 2))
        pos[-1, 1] = bad
        with pytest.raises(p.ProtocolError, match="finite positions"):
            p.decode_estimate(msgpack.packb(dict(body, pos_m=_wire(pos))), 1)
    cov = np.zeros((n, 2, 2))
    cov[-1, 1, 1] = -1.0
    with pytest.raises(p.ProtocolError, match="negative variances"):
        p.decode_estimate(msgpack.packb(dict(body, cov_m2=_wire(cov))), 1)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"tof_dst": 1}, "tof_dst 1 is not a team mate"),  # the sender itself
        ({"tof_dst": 99, "tof_m": 3.0}, "tof_dst 99 is not a team mate"),
        ({"tof_dst": 2}, "missing field 'tof_m'"),
        ({"tof_m": 3.0}, "missing field 'tof_dst'"),
        ({"tof_dst": 2, "tof_m": math.inf}, "field 'tof_m' must be a finite number"),
        ({"tof_dst": 2, "tof_m": "3"}, "field 'tof_m' must be a finite number"),
        ({"tof_dst": 2, "tof_m": 1e9}, "field 'tof_m' must be a finite number"),
        ({"tof_dst": None, "tof_m": 3.0}, "field 'tof_dst' must be an integer"),
        ({"tof_dst": True, "tof_m": 3.0}, "field 'tof_dst' must be an integer"),
    ],
)
def test_row_exchange_is_validated(fields, message):
    """A row's exchange names a team mate of the sender and a finite ToF, or is absent."""
    body = msgpack.unpackb(p.encode(Row(1, 5, (1, 2, 3), [0.0, 3.0, 4.0], [0.0, 0.1, 0.1])))
    with pytest.raises(p.ProtocolError, match=message):
        p.decode_row(msgpack.packb({**body, **fields}, use_bin_type=True), 1)


@pytest.mark.parametrize("exchange", [(1, 3.0), (2, math.nan), (2, math.inf)])
def test_a_row_is_made_with_a_mates_finite_exchange_only(exchange):
    with pytest.raises(ValueError, match="exchange names a mate and a finite ToF"):
        Row(1, 5, (1, 2, 3), [0.0, 3.0, 4.0], [0.0, 0.1, 0.1], exchange=exchange)
