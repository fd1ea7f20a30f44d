"""Tokens are hints and replays are refused cheaply (docs/security.md): the coordinator's
belief in a node (coordinator/runtime/liveness.py), the fixed-place peeks that refuse a
replay before any decode or check (shared/peek.py, Verifier.stale, agent/node.py SeenSteps)."""
import os
from types import SimpleNamespace

import numpy as np
import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from hypothesis import given, settings, strategies as st

from coordinator.runtime.liveness import Liveness
from agent.node import SeenSteps
from shared import out_mac, peek, signing, wire
from shared.keys import FleetKeys


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_a_token_alone_is_not_believed_an_authenticated_report_after_it_is():
    clock = Clock()
    lv = Liveness({3: os.urandom(32)}, timeout=1.0, clock=clock)
    assert lv.silence == 2.0
    assert lv.token(3, True) is False              # a PUT: not acted on by itself
    assert lv.heard(3, {"confirmed": []}) is True   # the node's own word after it: believed
    assert lv.heard(4) is False                     # a report without a token: not alive yet
    assert lv.token(3, False) is True               # a DELETE: acted on
    assert lv.heard(3) is False                     # its token gone: a late report revives nothing
    lv.token(3, True)
    lv.heard(3)
    clock.t += 1.9
    assert lv.silent({3}, done=()) == []
    clock.t += 0.2                                  # 2.1 s without an authenticated report
    assert lv.silent({3}, done=()) == [3]
    clock.t += 0.2
    assert lv.silent({3}, done={3: {}}) == []       # a node that reported its end is not lost


def test_an_edge_is_ready_only_when_its_receiver_reports_its_token():
    lv = Liveness({1: b"k" * 32, 3: b"k" * 32}, timeout=1.0, clock=Clock())
    # source 1's report (shared/edge_slots.py): it saw the tokens of 3 and 2 on slot 0, once each
    edges = {1: (7, {(3, 0): 1, (2, 0): 1})}
    lv.heard(3, {"confirmed": [[1, 0]]})            # receiver 3 holds its token for 1 -> 3 (slot 0)
    assert lv.confirmed(edges) == {1: (7, {(3, 0): 1})}     # 2's token (a router's, say) is not enough
    plain = Liveness(None, timeout=1.0)
    assert plain.confirmed(edges) is edges and plain.token(3, True) and plain.silent({3}, ()) == []


def _sample(key: str, data: bytes, att: bytes | None):
    return SimpleNamespace(key_expr=key, payload=zenoh.ZBytes(data),
                           attachment=None if att is None else zenoh.ZBytes(att))


def test_a_report_without_its_nodes_tag_or_replayed_is_refused_in_the_callback():
    K = FleetKeys("t")
    k2 = os.urandom(32)
    lv = Liveness({2: k2, 3: os.urandom(32)}, timeout=1.0)
    got = []
    cb = lv.wrap(got.append)
    data = wire.encode(wire.PROGRESS, 2, 7, {"edges": []})
    good = out_mac.report_attachment(k2, data, 1000)
    cb(_sample(K.progress(2), data, good))
    cb(_sample(K.progress(2), data, good))                                   # replayed: refused by its number
    cb(_sample(K.progress(2), data, None))                                   # untagged
    cb(_sample(K.progress(2), data, out_mac.attach({out_mac.COORDINATOR: k2}, data)))   # an OUT-style tag
    cb(_sample(K.progress(3), data, out_mac.report_attachment(k2, data, 2000)))        # another node's key
    forged = out_mac.report_attachment(k2, data, 999)[:-8] + (5000).to_bytes(8, "big")  # a number moved
    cb(_sample(K.progress(2), data, forged))
    assert lv.refused == {"replay": 1, "mac": 4} and len(got) == 1
    cb(_sample(K.progress(2), data, out_mac.report_attachment(k2, data, 1001)))        # the next one
    assert len(got) == 2 and lv.seq[K.progress(2)] == 1001


@settings(max_examples=300, deadline=None)
@given(st.integers(-2**31, 2**31 - 1), st.integers(-1, 2**62), st.sampled_from(["out", "meas", "cmd", "ctl"]))
def test_peek_step_reads_the_step_of_every_message_cornet_writes(sender, k, kind):
    v = np.zeros(2)
    data = {"out": lambda: wire.encode_out(sender, k, v, v),
            "meas": lambda: wire.encode_plant_meas(sender, k, v, v, None),
            "cmd": lambda: wire.encode_plant_cmd(sender, k, v),
            "ctl": lambda: wire.encode(wire.CLOCK, sender, k, "grant", 5)}[kind]()
    assert peek.peek_step(data) == k


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=200))
def test_peeks_never_raise_on_any_bytes(data):
    k = peek.peek_step(data)
    assert k is None or isinstance(k, int)
    s = peek.peek_seq(data)
    assert s is None or 0 <= s < 2**64


def test_a_replayed_envelope_is_stale_a_fresh_one_is_not():
    sk = Ed25519PrivateKey.generate()
    sig = signing.Signer(sk, -1, run="r")
    ver = signing.Verifier(sk.public_key(), -1, run="r")
    inner = wire.encode(wire.CLOCK, -1, 3, "grant", 3)
    e1, e2 = sig.seal("c", inner), sig.seal("c", inner)
    assert peek.peek_seq(e1) is not None and not ver.stale("c", e1)
    ver.open("c", e1)
    assert ver.stale("c", e1)                       # the same envelope again: refused unread
    assert not ver.stale("c", e2) and not ver.stale("other", e1)
    forged = e2[:-64] + bytes(64)                   # a fresh number with a bad signature
    assert not ver.stale("c", forged)               # goes the full way (and fails there)


def test_seen_steps_refuse_a_step_taken_and_the_steps_below_the_ring():
    v = np.zeros(1)
    s = SeenSteps(size=8)
    m = [peek.peek_step(wire.encode_out(1, k, v, v)) for k in range(20)]
    assert s.refuse(m[3]) is None
    s.took(m[3])
    assert s.refuse(m[3]) == "replay" and s.refuse(m[4]) is None
    s.took(m[19])
    assert s.refuse(m[11]) == "replay" and s.refuse(m[12]) is None
    assert s.refuse(peek.peek_step(b"\x00junk")) is None   # does not peek: the full path judges it


def test_a_silent_node_is_lost_before_its_neighbours_give_up_on_the_grant():
    from agent.loop import GRANT_TIMEOUTS
    from agent.node import PROGRESS_EVERY
    from coordinator.runtime.liveness import MIN_SILENCE, SILENCE_TIMEOUTS
    for timeout in (1.0, 2.0, 5.0):        # --timeout >= 1 s (below, the 2 s floor comes first)
        silence = Liveness({3: b"k" * 32}, timeout=timeout).silence
        assert silence == max(MIN_SILENCE, SILENCE_TIMEOUTS * timeout)
        assert silence <= GRANT_TIMEOUTS * timeout - 1.0     # a second of margin at least
        assert PROGRESS_EVERY < silence / 2       # a live node waiting for a grant is heard meanwhile


def test_a_plain_fleet_believes_a_lost_node_back_by_its_progress_a_secure_one_by_its_rule():
    # plain: a PROGRESS after the loss came over a new transport (the old one's close gave
    # the DELETE, after everything it carried), so the node runs again, token or not
    plain = Liveness(None, timeout=1.0)
    assert plain.reported_back(0, lost=[0]) and plain.reported_back(3, lost=[1, 3])
    assert not plain.reported_back(2, lost=[0])          # not lost: nothing to do
    # secure: a report alone never brings a node back (a token must be present: `heard`)
    secure = Liveness({0: b"k" * 32}, timeout=1.0)
    assert not secure.reported_back(0, lost=[0])
