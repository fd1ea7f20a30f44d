"""Property-based fuzzing of live agents: a rogue Zenoh session sends more than 10,000
hypothesis-generated payloads (random bytes, random msgpack structures, mutated valid
messages) on the output keys the agents listen to, while a lockstep fleet runs. Every
agent keeps running and its results stay correct: the run equals the simulation
exactly (bit for bit), so no fuzzed payload was ever used.

The one thing no receiver can tell from a genuine sample is a well-formed OUT of a step it
still needs, forged by somebody else (samples are not authenticated, docs/faults.md); the
generator never sends such a payload (`_harmless` filters the rare hit), everything else
goes out."""
import json
import subprocess
import sys
import time

import msgpack
import numpy as np
import zenoh
from hypothesis import HealthCheck, given, settings, strategies as st

from zenoh_util import listening_peer
from scenario_util import ROOT, example_path
from shared import wire
from shared.design import design_fleet
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from coordinator.simulate import simulate

DURATION = 1200.0         # 120,000 lockstep steps: ~40 s at ~3,000 steps/s; the fuzzing (~15-25 s) runs inside it
NODES = (0, 1, 2, 3)


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.binary(max_size=64)
    | st.text(max_size=16),
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=4), children, max_size=4),
    max_leaves=20)


def _valid(node, k, p2=1):
    y = np.ones(p2) * 0.5
    return [wire.WIRE_VERSION, wire.OUT, node, k, y.tobytes(), b"" if node == 0 else y.tobytes()]


@st.composite
def mutated(draw):
    """A valid OUT message of an old step (long passed) with one field replaced or its bytes
    flipped / cut."""
    node = draw(st.sampled_from(NODES))
    msg = _valid(node, draw(st.integers(0, 50)))
    how = draw(st.sampled_from(["field", "flip", "cut", "extend"]))
    if how == "field":
        i = draw(st.integers(0, len(msg) - 1))
        msg[i] = draw(msgpack_values)
        return node, msgpack.packb(msg, use_bin_type=True)
    b = bytearray(msgpack.packb(msg, use_bin_type=True))
    if how == "flip":
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << draw(st.integers(0, 7))
    elif how == "cut":
        b = b[:draw(st.integers(0, len(b) - 1))]
    else:
        b += draw(st.binary(min_size=1, max_size=16))
    return node, bytes(b)


def _harmless(data: bytes, node: int, now: int) -> bool:
    """False for a well-formed OUT of a step the receivers may still need (a forgery)."""
    try:
        k = wire.decode_out(data, node, 1, np.zeros(1))
    except wire.Invalid:
        return True
    return k < now - 64


def test_agents_survive_ten_thousand_fuzzed_payloads_with_correct_results(tmp_path):
    fleet = "fuzz-test"
    keys = FleetKeys(fleet)
    conf, ep = listening_peer()
    npz = tmp_path / "run.npz"
    sent = {"n": 0, "skipped": 0}
    with zenoh.open(conf) as rogue:
        now = {"k": -1}
        sub = rogue.declare_subscriber(keys.telemetry(0), lambda s: now.__setitem__(
            "k", max(now["k"], msgpack.unpackb(s.payload.to_bytes())[3])))
        pubs = {n: rogue.declare_publisher(keys.out(n)) for n in NODES}
        proc = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", str(example_path(1)),
                                 "--duration", str(DURATION), "--json", "--fleet", fleet, "--peer", ep,
                                 "--save", str(npz)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            t_end = time.monotonic() + 60
            while now["k"] < 200 and time.monotonic() < t_end:
                time.sleep(0.01)
            assert now["k"] >= 200, "the fleet did not start"

            def send(node, data):
                if _harmless(data, node, now["k"]):
                    pubs[node].put(data)
                    sent["n"] += 1
                else:
                    sent["skipped"] += 1

            @settings(max_examples=3500, deadline=None, database=None, derandomize=True,
                      suppress_health_check=list(HealthCheck))
            @given(node=st.sampled_from(NODES), raw=st.binary(max_size=256), structure=msgpack_values,
                   mut=mutated())
            def fuzz(node, raw, structure, mut):
                send(node, raw)
                send(node, msgpack.packb(structure, use_bin_type=True))
                send(*mut)

            fuzz()
            assert proc.poll() is None, "the run ended before the fuzzing did: every payload must hit a live fleet"
            out, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        del sub
    assert proc.returncode == 0, err
    assert sent["n"] >= 10_000, sent
    doc = json.loads(out)
    assert all(a["steps"] == doc["steps"] for a in doc["agents"].values()), "an agent stopped"
    assert doc["invalid"] > 1000, doc["invalid"]
    sc = load_scenario(example_path(1)).with_overrides(duration=DURATION)
    sim = simulate(design_fleet(sc), keep_states=False)
    got = np.load(npz)
    for i in sc.agent_ids:       # bit-exact code path: exactly equal, as in test_runtime_lockstep
        assert np.array_equal(got[f"e_{i}"], sim.e[i]), (i, np.max(np.abs(got[f"e_{i}"] - sim.e[i])))
