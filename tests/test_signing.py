"""Signed control messages (shared/signing.py): a valid envelope opens to exactly the inner
message; a forged, re-targeted, re-signed-by-someone-else or replayed one is rejected with
its reason; nothing but `wire.Invalid` escapes, whatever the bytes."""
import msgpack
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import given, settings, strategies as st

from shared import signing, wire
from shared.keys import COORDINATOR_ID, FleetKeys

K = FleetKeys("f")
CO = Ed25519PrivateKey.generate()
EVIL = Ed25519PrivateKey.generate()


def _assign(step=40, graph="G1", nbrs=((0, 1.0), (2, 0.5))):
    return wire.encode(wire.ASSIGN, COORDINATOR_ID, step, graph, [[j, a] for j, a in nbrs])


def _signer(key=CO):
    t = iter(range(1000, 10**6, 10))
    return signing.Signer(key, COORDINATOR_ID, clock=lambda: next(t))


def test_valid_envelope_opens_to_the_inner_message_that_old_decoders_read():
    inner = _assign()
    env = _signer().seal(K.assign(1), inner)
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    got = v.open(K.assign(1), env)
    assert got == inner
    assert wire.decode_assign(got) == (40, "G1", ((0, 1.0), (2, 0.5)))
    assert wire.decode(env)[3] == 40            # the header repeats the inner step


def test_a_plain_message_is_rejected_as_unsigned():
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    with pytest.raises(wire.Invalid) as e:
        v.open(K.clock, wire.encode(wire.CLOCK, COORDINATOR_ID, 10, "grant", 10))
    assert e.value.reason == "unsigned"


def test_signature_of_another_key_or_for_another_receiver_is_rejected():
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    forged = _signer(EVIL).seal(K.assign(1), _assign(graph="EVIL"))
    with pytest.raises(wire.Invalid) as e:
        v.open(K.assign(1), forged)
    assert e.value.reason == "signature"
    # a genuine assignment for agent 2, replayed on agent 1's key: the key is signed
    for_2 = _signer().seal(K.assign(2), _assign())
    with pytest.raises(wire.Invalid) as e:
        v.open(K.assign(1), for_2)
    assert e.value.reason == "signature"


def test_a_tampered_inner_message_is_rejected():
    env = msgpack.unpackb(_signer().seal(K.clock, wire.encode(wire.CLOCK, COORDINATOR_ID, 10, "grant", 10)))
    env[4] = wire.encode(wire.CLOCK, COORDINATOR_ID, 10, "grant", 10**6)    # grant far ahead
    with pytest.raises(wire.Invalid) as e:
        signing.Verifier(CO.public_key(), COORDINATOR_ID).open(K.clock, msgpack.packb(env, use_bin_type=True))
    assert e.value.reason == "signature"


def test_replayed_or_reordered_envelope_is_rejected_and_a_newer_one_accepted():
    s = _signer()
    a, b = s.seal(K.clock, wire.encode(wire.CLOCK, -1, 1, "grant", 1)), s.seal(K.clock, wire.encode(wire.CLOCK, -1, 2, "grant", 2))
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    v.open(K.clock, a)
    with pytest.raises(wire.Invalid) as e:
        v.open(K.clock, a)
    assert e.value.reason == "replay"
    v.open(K.clock, b)
    with pytest.raises(wire.Invalid) as e:
        v.open(K.clock, a)                       # older than the last accepted
    assert e.value.reason == "replay"
    # each key keeps its own bound: assign(1) after clock is not a replay
    v.open(K.assign(1), s.seal(K.assign(1), _assign()))


def test_signer_sequence_is_strictly_increasing_even_with_a_stopped_clock():
    s = signing.Signer(CO, COORDINATOR_ID, clock=lambda: 5)
    seqs = [s.next_seq() for _ in range(5)]
    assert seqs == [5, 6, 7, 8, 9]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_verifier_never_raises_anything_but_invalid(data):
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    try:
        v.open(K.clock, data)
    except wire.Invalid as exc:
        assert exc.reason in wire.REASONS


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.none(), st.integers(-2**63, 2**64 - 1), st.binary(max_size=80), st.text(max_size=4)),
                min_size=3, max_size=3))
def test_structured_garbage_envelope_is_invalid_not_a_crash(body):
    data = msgpack.packb([wire.WIRE_VERSION, wire.SIGNED, COORDINATOR_ID, 1, *body], use_bin_type=True)
    with pytest.raises(wire.Invalid) as e:
        signing.Verifier(CO.public_key(), COORDINATOR_ID).open(K.clock, data)
    assert e.value.reason in ("signature", "decode", "kind")


def test_unsigned_inner_reads_an_envelope_without_trusting_it():
    inner = wire.encode(wire.CLOCK, COORDINATOR_ID, 3, "start", {"t0": 1.0, "dt": 0.01})
    assert wire.unsigned_inner(_signer(EVIL).seal(K.clock, inner)) == inner     # read, never verified
    assert wire.unsigned_inner(inner) == inner


def test_a_stale_sequence_number_is_refused_before_the_signature_is_checked():
    """Cheap rejection (issue 21): a replay is refused on its sequence number alone, so its
    (expensive) signature is never checked: an old envelope with a corrupted signature is
    a "replay", not a "signature" failure. A forged envelope with a newer number still goes
    to the signature check and is refused there, and it does not move the bound: the genuine
    next message is accepted."""
    s = _signer()
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID)
    first = s.seal(K.clock, wire.encode(wire.CLOCK, -1, 1, "grant", 1))
    v.open(K.clock, first)
    env = msgpack.unpackb(first)
    env[6] = bytes(64)                                  # garbage signature, old seq
    with pytest.raises(wire.Invalid) as e:
        v.open(K.clock, msgpack.packb(env, use_bin_type=True))
    assert e.value.reason == "replay"
    forged = msgpack.unpackb(s.seal(K.clock, wire.encode(wire.CLOCK, -1, 2, "grant", 2)))
    forged[5] += 10 ** 9                               # a newer number, not signed as such
    with pytest.raises(wire.Invalid) as e:
        v.open(K.clock, msgpack.packb(forged, use_bin_type=True))
    assert e.value.reason == "signature"
    v.open(K.clock, s.seal(K.clock, wire.encode(wire.CLOCK, -1, 3, "grant", 3)))   # the bound did not move


def test_an_envelope_of_another_run_does_not_verify():
    """The run id is part of what a signature covers: the same coordinator key, key
    expression and a fresh sequence number, but sealed in run "r1", is refused in run "r2"."""
    t = iter(range(1000, 10**6, 10))
    old = signing.Signer(CO, COORDINATOR_ID, clock=lambda: next(t), run="r1").seal(K.assign(1), _assign())
    assert signing.Verifier(CO.public_key(), COORDINATOR_ID, run="r1").open(K.assign(1), old) == _assign()
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID, run="r2")
    with pytest.raises(wire.Invalid) as e:
        v.open(K.assign(1), old)
    assert e.value.reason == "signature"
    assert v.last == {}                     # a refused envelope moves no bound


def test_a_signed_bundle_opens_only_for_its_node_run_and_signer():
    """A bundle's signature covers its hash bound to the fleet and node (the key) and the run."""
    data = b"bundle bytes" * 50
    env = signing.seal_bundle(CO, K.bundle(3), data, COORDINATOR_ID, run="r1")
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID, run="r1")
    assert v.open_bundle(K.bundle(3), env) == data
    for verifier, key, got, reason in (
            (v, K.bundle(2), env, "signature"),                                            # another node's
            (signing.Verifier(CO.public_key(), COORDINATOR_ID, run="r2"), K.bundle(3), env, "signature"),
            (v, FleetKeys("g").bundle(3), env, "signature"),                               # another fleet's
            (v, K.bundle(3), signing.seal_bundle(EVIL, K.bundle(3), data, COORDINATOR_ID, run="r1"), "signature"),
            (v, K.bundle(3), data, "unsigned")):                                           # a plain bundle
        with pytest.raises(wire.Invalid) as e:
            verifier.open_bundle(key, got)
        assert e.value.reason == reason, (key, reason)
    # a bundle signature is no ASSIGN signature (own domain tag), even on the same key and bytes
    with pytest.raises(wire.Invalid) as e:
        v.open(K.bundle(3), wire.encode(wire.SIGNED, COORDINATOR_ID, 0, data, 1, wire.decode(env)[6]))
    assert e.value.reason == "signature"


def test_verifications_are_rate_limited_per_key_before_the_signature_check():
    """Forged envelopes with fresh numbers cost a verification each, up to the per-key
    budget; beyond it they are refused ("rate") unverified; the budget refills with time,
    and another key has its own."""
    now = [0.0]
    v = signing.Verifier(CO.public_key(), COORDINATOR_ID, rate=100.0, burst=5.0, clock=lambda: now[0])
    evil = _signer(EVIL)
    reasons = []
    for _ in range(8):
        with pytest.raises(wire.Invalid) as e:
            v.open(K.clock, evil.seal(K.clock, _assign()))
        reasons.append(e.value.reason)
    assert reasons == ["signature"] * 5 + ["rate"] * 3
    good = _signer()
    with pytest.raises(wire.Invalid) as e:            # the budget is spent: the genuine one waits too
        v.open(K.clock, good.seal(K.clock, _assign()))
    assert e.value.reason == "rate"
    assert v.open(K.assign(1), good.seal(K.assign(1), _assign())) == _assign()     # its own budget
    now[0] += 0.05                                    # 5 tokens back at 100/s
    assert v.open(K.clock, good.seal(K.clock, _assign())) == _assign()
