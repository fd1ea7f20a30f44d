"""The wire decoder: every byte string either decodes to exactly what was sent or raises
`wire.Invalid` with one of `wire.REASONS`; nothing else escapes (a crash would let one
rogue sample stop an agent)."""
import math

import msgpack
import numpy as np
from hypothesis import given, settings, strategies as st

import pytest

from shared import wire

P2 = 2
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _decode_out(data, sender=3):
    out = np.zeros(P2)
    return wire.decode_out(data, sender, P2, out), out


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_decoder_never_raises_anything_but_invalid(data):
    for fn in (lambda d: _decode_out(d), lambda d: _decode_out(d, 0), wire.decode, wire.decode_assign):
        try:
            fn(data)
        except wire.Invalid as exc:
            assert exc.reason in wire.REASONS


msg_values = st.recursive(st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=5)
                          | st.binary(max_size=24), lambda c: st.lists(c, max_size=7), max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(st.lists(msg_values, max_size=8))
def test_structured_garbage_is_invalid_not_a_crash(items):
    data = msgpack.packb(items, use_bin_type=True)
    try:
        _decode_out(data)
    except wire.Invalid as exc:
        assert exc.reason in wire.REASONS


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**40), st.lists(finite, min_size=P2, max_size=P2), st.lists(finite, min_size=P2, max_size=P2))
def test_out_round_trip_is_bit_exact(k, yd, yh):
    yd, yh = np.array(yd), np.array(yh)
    kk, r = _decode_out(wire.encode_out(3, k, yd, yh))
    assert kk == k
    with np.errstate(over="ignore", invalid="ignore"):
        expect = yd - yh           # the receiver computes r_j = y_dj - yhat_j exactly as AgentStep does
    np.testing.assert_array_equal(r, expect)


def _reason(data, sender=3):
    try:
        _decode_out(data, sender)
    except wire.Invalid as exc:
        return exc.reason
    return None


def test_each_defect_has_its_reason():
    y = np.array([1.0, 2.0])
    good = [wire.WIRE_VERSION, wire.OUT, 3, 7, y.tobytes(), y.tobytes()]
    pk = lambda m: msgpack.packb(m, use_bin_type=True)
    assert _reason(pk(good)) is None
    assert _reason(pk([2] + good[1:])) == "version"
    assert _reason(pk([True] + good[1:])) == "version"
    assert _reason(pk(good[:4] + [np.zeros(3).tobytes(), y.tobytes()])) == "dims"
    assert _reason(pk(good[:4] + [np.array([math.nan, 0.0]).tobytes(), y.tobytes()])) == "nonfinite"
    assert _reason(pk(good[:4] + [y.tobytes(), np.array([math.inf, 0.0]).tobytes()])) == "nonfinite"
    assert _reason(pk(good), sender=2) == "sender"
    assert _reason(pk(good[:3] + [-1] + good[4:])) == "step"
    assert _reason(pk(good[:3] + [1.5] + good[4:])) == "step"
    assert _reason(pk(good[:1] + [wire.PROGRESS, 3, 7, {}])) == "kind"
    assert _reason(pk(good + [b""])) == "kind"
    assert _reason(b"\xc1") == "decode"
    assert _reason(pk({"v": 1})) == "decode"


def test_leader_output_has_no_yhat():
    y = np.array([0.5, -0.5])
    k, r = _decode_out(wire.encode_out(0, 4, y, None), sender=0)
    assert k == 4 and np.array_equal(r, y)
    assert _reason(wire.encode_out(0, 4, y, y), sender=0) == "dims"


def test_assignment_round_trip_and_rejects_bad_weights():
    nb = ((0, 1.0), (2, 0.5))
    data = wire.encode(wire.ASSIGN, -1, 600, "g2", [[j, a] for j, a in nb])
    assert wire.decode_assign(data) == (600, "g2", nb)
    for bad in ([[1, -1.0]], [[1, math.nan]], [["a", 1.0]], [[1]]):
        with pytest.raises(wire.Invalid) as exc:
            wire.decode_assign(wire.encode(wire.ASSIGN, -1, 0, "g", bad))
        assert exc.value.reason == "decode", bad
    with pytest.raises(wire.Invalid) as exc:
        wire.decode_assign(wire.encode(wire.ASSIGN, 5, 0, "g", []))   # not signed by the coordinator
    assert exc.value.reason == "sender"


def test_telemetry_batch_round_trip_and_refusals():
    import msgpack
    sent = []
    tb = wire.TelemetryBatch(wire.TELEM_AGENT, 3, (2, 1), sent.append, size=4)
    for k in range(6):
        tb.add(k, np.array([k, 2.0 * k]), np.array([-k]))
    assert len(sent) == 1                                   # one message per 4 rows
    tb.flush()
    assert len(sent) == 2                                   # the partial batch on flush
    steps, rows = wire.decode_telemetry(sent[0], wire.TELEM_AGENT, 3, 3)
    assert steps.tolist() == [0, 1, 2, 3]
    assert rows.tolist() == [[0, 0, 0], [1, 2, -1], [2, 4, -2], [3, 6, -3]]
    steps, rows = wire.decode_telemetry(sent[1], wire.TELEM_AGENT, 3, 3)
    assert steps.tolist() == [4, 5]
    with pytest.raises(wire.Invalid) as e:                  # a forged sender
        wire.decode_telemetry(sent[0], wire.TELEM_AGENT, 2, 3)
    assert e.value.reason == "sender"
    with pytest.raises(wire.Invalid) as e:                  # rows of the wrong width
        wire.decode_telemetry(sent[0], wire.TELEM_AGENT, 3, 4)
    assert e.value.reason == "dims"
    bad = msgpack.packb([wire.WIRE_VERSION, wire.TELEM_AGENT, 3, 1, np.array([1, 0], "<i8").tobytes(),
                         np.zeros(6).tobytes()], use_bin_type=True)
    with pytest.raises(wire.Invalid) as e:                  # steps out of order
        wire.decode_telemetry(bad, wire.TELEM_AGENT, 3, 3)
    assert e.value.reason == "step"
    nan = msgpack.packb([wire.WIRE_VERSION, wire.TELEM_AGENT, 3, 0, np.array([0], "<i8").tobytes(),
                         np.array([1.0, np.nan, 0.0]).tobytes()], use_bin_type=True)
    with pytest.raises(wire.Invalid) as e:
        wire.decode_telemetry(nan, wire.TELEM_AGENT, 3, 3)
    assert e.value.reason == "nonfinite"
