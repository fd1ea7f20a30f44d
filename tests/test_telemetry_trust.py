"""Telemetry a secure coordinator stores is its nodes' own (docs/security.md, "telemetry"):
the verify rule (coordinator/runtime/telemetry_guard.py) and a router member forging agent
1's telemetry through a secure lockstep run (tests/rogue_member.py "telemetry")."""
import json
import os
from types import SimpleNamespace

import numpy as np
import zenoh
from hypothesis import given, settings, strategies as st

from coordinator.runtime.results import summary_table
from coordinator.runtime.telemetry import TelemetryStore
from coordinator.runtime.telemetry_guard import MAC, REPEAT, TelemetryGuard, refusal
from shared import out_mac, wire
from shared.design import design_fleet
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from test_runtime_lockstep import _compare
from test_trust import ROOT, SCENARIO, run_with_rogue


def _fleet():
    return design_fleet(load_scenario(ROOT / SCENARIO))


def _batch(fd, node: int, k0: int, value: float | None = None) -> bytes:
    """Agent `node`'s telemetry batch of steps k0 .. k0 + 15 (rows of `value`, else of k)."""
    b = fd.agents[node]
    widths = wire.agent_row_widths(b.n, b.q, b.m, b.nz, b.p1, b.p2)
    sent = []
    tb = wire.TelemetryBatch(wire.TELEM_AGENT, node, widths, sent.append)
    for k in range(k0, k0 + wire.TELEMETRY_BATCH):
        v = float(k) if value is None else value
        tb.add(k, *(np.full(w, v) for w in widths[:-1]), np.ones(1))
    return sent[0]


def _sample(key: str, data: bytes, att: bytes | None):
    return SimpleNamespace(key_expr=key, payload=zenoh.ZBytes(data),
                           attachment=None if att is None else zenoh.ZBytes(att))


def test_only_a_batch_tagged_under_its_nodes_key_is_stored_a_repeat_is_refused_by_its_step():
    fd, K = _fleet(), FleetKeys("t")
    store = TelemetryStore(fd, 200)
    k1, k2 = os.urandom(32), os.urandom(32)
    keys = {0: os.urandom(32), 1: k1, 2: k2, 3: os.urandom(32)}
    tag = lambda key, data: out_mac.attach({out_mac.COORDINATOR: key}, data, out_mac.TELEMETRY)
    genuine, forged = _batch(fd, 1, 32), _batch(fd, 1, 32, value=1e3)
    ahead = _batch(fd, 1, 48, value=1e3)
    # the rule, cheapest first
    assert refusal(keys, store.have, 1, genuine, tag(k1, genuine)) is None
    assert refusal(keys, store.have, 1, forged, None) == MAC                       # untagged
    assert refusal(keys, store.have, 1, forged, tag(k2, forged)) == MAC            # another node's key
    assert refusal(keys, store.have, 1, forged, tag(k1, genuine)) == MAC           # the tag of other bytes
    assert refusal(keys, store.have, 1, genuine,
                   out_mac.attach({out_mac.COORDINATOR: k1}, genuine, out_mac.PROGRESS)) == MAC   # a PROGRESS tag
    assert refusal(keys, store.have, 1, genuine, out_mac.attach({1: k1}, genuine, out_mac.TELEMETRY)) == MAC  # not for it
    assert refusal(keys, store.have, 9, genuine, tag(k1, genuine)) == MAC          # no node of the fleet
    # through the callback: what passes is stored; a repeat of a stored step is refused unchecked
    guard = TelemetryGuard(keys, store.have)
    got = []
    cb = guard.wrap(got.append)
    for data, att in ((forged, None), (ahead, tag(k2, ahead)), (genuine, tag(k1, genuine))):
        cb(_sample(K.telemetry(1), data, att))
    assert len(got) == 1 and guard.refused == {MAC: 2}
    store.add(1, got[0].payload.to_bytes())
    assert store.X[1][32, 0] == 32.0 and store.X[1][47, 0] == 47.0
    cb(_sample(K.telemetry(1), genuine, tag(k1, genuine)))          # the same batch again (a cache, a replay)
    cb(_sample(K.telemetry(1), forged, None))                       # a forgery of steps stored: a repeat too
    assert guard.refused == {MAC: 2, REPEAT: 2} and len(got) == 1
    assert store.X[1][32, 0] == 32.0                                # nothing of the forgeries stored
    # the leader's batches, under the leader's key
    lb = []
    tl = wire.TelemetryBatch(wire.TELEM_LEADER, 0, (fd.leader.A0d.shape[0],), lb.append)
    for k in range(16):
        tl.add(k, np.zeros(fd.leader.A0d.shape[0]))
    assert refusal(keys, store.have, 0, lb[0], tag(keys[0], lb[0])) is None
    assert refusal(keys, store.have, 0, lb[0], tag(k1, lb[0])) == MAC


def test_without_the_guard_a_forged_batch_that_comes_first_is_what_the_store_keeps():
    """Why telemetry is tagged: the store keeps the first row of a step (a cache or a journal
    repeats batches), so a forgery that arrives before the genuine batch wins."""
    fd = _fleet()
    store = TelemetryStore(fd, 200)
    store.add(1, _batch(fd, 1, 32, value=1e3))
    store.add(1, _batch(fd, 1, 32))
    assert store.X[1][40, 0] == 1e3


def test_a_plain_coordinator_takes_telemetry_as_it_comes():
    cb = print
    assert TelemetryGuard(None, {}).wrap(cb) is cb and TelemetryGuard({}, {}).wrap(cb) is cb


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.one_of(st.none(), st.binary(max_size=60)), st.integers(-1, 5))
def test_the_rule_refuses_any_bytes_and_never_raises(data, att, nid):
    have = {n: np.zeros(100, dtype=bool) for n in range(4)}
    assert refusal({n: b"k" * 32 for n in range(4)}, have, nid, data, att) == MAC


def test_a_router_forging_agent_1s_telemetry_stores_nothing_of_it(tmp_path):
    """A router member (its policy lets it put on every telemetry key) puts agent 1's
    telemetry batches with every value 1e3, for every step of a secure lockstep run, 500 a
    second, untagged or with a made-up tag, and replays agent 1's genuine batches: the
    coordinator refuses every forgery it hears ("telemetry_mac", before storing) and every
    repeat of a stored step ("telemetry_repeats"), so what the run stored and reports equals
    cornet simulate exactly; the forgeries are refused control and fail the run (exit 1)."""
    duration = 3.0
    steps = int(round(duration / 0.01))
    run, rogue, out, logs = run_with_rogue(tmp_path, ["telemetry"], duration=duration,
                                           tel_rate=500.0, tel_steps=steps)
    assert run.returncode == 1 and "the fleet was attacked" in run.stderr, run.stderr
    assert rogue["tel_puts"] >= 500 and rogue.get("tel_replays", 0) > 0, rogue
    doc = json.loads(run.stdout)
    rc, co = doc["rejected_control"], doc["coordinator_invalid_by_reason"]
    # refused by its tag, or before it by its step alone once agent 1's own batch of that
    # step is stored (the rogue cycles over the run's steps: only those ahead reach the tag)
    assert rc["by_reason"].get("telemetry_mac", 0) > 50 and set(rc["by_reason"]) == {"telemetry_mac"}, rc
    assert rc["by_node"] == {"coordinator": rc["total"]}, rc
    assert co.get("telemetry_repeats", 0) > 0, co
    assert "telemetry_mac" in run.stderr, run.stderr                      # the verdict names them
    assert f"REFUSED CONTROL: {rc['total']} (telemetry_mac {rc['total']}; coordinator" in summary_table(doc)
    assert doc["agents"]["1"]["steps"] == steps, doc["agents"]["1"]
    _compare(SCENARIO, out / "trajectories.npz", duration=duration)
