"""Property-based fuzzing of live agents: a rogue Zenoh session sends more than 10,000
hypothesis-generated payloads (random bytes, random msgpack structures, mutated valid
messages) on the output keys the agents listen to, while a lockstep fleet runs. Every
agent keeps running and its results stay correct: the run equals the simulation
exactly (bit for bit), so no fuzzed payload was ever used.

The one thing no receiver can tell from a genuine sample is a well-formed OUT of a step it
still needs, forged by somebody else (samples are not authenticated, docs/faults.md); such
payloads are filtered out by a structural check written from the wire format
(`well_formed_out`, independent of the decoder under test), counted and bounded;
everything else goes out."""
import json
import subprocess
import sys
import time
import uuid

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings, strategies as st

from exact import assert_run_equals_simulation
from zenoh_util import listening_peer
from scenario_util import ROOT, example_path
from shared import wire
from shared.design import design_fleet
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from coordinator.analysis.simulate import simulate

DURATION = 300.0          # 30,000 lockstep steps: ~10 s at ~3,000 steps/s (twice this ran 31 s at load 11); sending ~1-3 s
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


def well_formed_out(data: bytes, node: int, p2: int = 1) -> int | None:
    """The step of `data` if it is a well-formed OUT of `node`, else None. Written from the
    wire format of docs/runtime.md with msgpack alone, not with the decoder under test:
    an array of six, version 1, kind OUT, sender = node, integer step >= 0 (ints, not
    bools), y_d a bin of p2 little-endian float64, yhat the same (b"" for the leader), all
    finite."""
    try:
        msg = msgpack.unpackb(data, raw=False)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError,
            RecursionError, UnicodeDecodeError):
        return None                              # not msgpack at all: cannot be a forgery
    if not isinstance(msg, list) or len(msg) != 6:
        return None
    v, kind, sender, k, yd, yh = msg
    if any(type(x) is not int for x in (v, kind, sender, k)) or (v, kind, sender) != (1, 1, node) or k < 0:
        return None
    want_yh = 0 if node == 0 else 8 * p2
    if not (isinstance(yd, bytes) and len(yd) == 8 * p2 and isinstance(yh, bytes) and len(yh) == want_yh):
        return None
    return k if np.isfinite(np.frombuffer(yd + yh, "<f8")).all() else None


def _generate_payloads() -> list[tuple[int, bytes]]:
    """1,200 hypothesis examples of nine payloads each (three random byte strings, three
    random msgpack structures, three mutated valid messages), generated before the fleet
    starts: generation is the slow part (measured 43 s at load ~30; nine payloads per
    example cost 30 % less than three), sending them takes a few seconds, so the run no
    longer races the fuzzer."""
    out = []
    three = dict(min_size=3, max_size=3)

    @settings(max_examples=1200, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(node=st.sampled_from(NODES), raws=st.lists(st.binary(max_size=256), **three),
           structures=st.lists(msgpack_values, **three), muts=st.lists(mutated(), **three))
    def fuzz(node, raws, structures, muts):
        out.extend((node, raw) for raw in raws)
        out.extend((node, msgpack.packb(x, use_bin_type=True)) for x in structures)
        out.extend(muts)

    fuzz()
    return out


@pytest.mark.slow
def test_agents_survive_ten_thousand_fuzzed_payloads_with_correct_results(tmp_path):
    t0 = time.monotonic()
    payloads = _generate_payloads()
    t_gen = time.monotonic() - t0
    # Which payloads are well-formed OUTs at all (steps 0..50 of `mutated` or a field
    # replaced by chance): sent only while their step is long passed (< now - 64, below
    # every receiver's ring), since a well-formed OUT of a step still needed cannot be told
    # from a genuine one (docs/faults.md). Counted, and the count bounded below.
    steps = [well_formed_out(data, node) for node, data in payloads]
    fleet = f"fuzz-{uuid.uuid4().hex[:8]}"
    keys = FleetKeys(fleet)
    conf, ep = listening_peer()
    npz = tmp_path / "run.npz"
    sent = {"n": 0, "filtered": 0, "well_formed_sent": 0, "decoder_disagrees": 0}
    with zenoh.open(conf) as rogue:
        now = {"k": -1}
        sub = rogue.declare_subscriber(keys.telemetry(0), lambda s: now.__setitem__(
            "k", max(now["k"], msgpack.unpackb(s.payload.to_bytes())[3])))
        pubs = {n: rogue.declare_publisher(keys.out(n)) for n in NODES}
        proc = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", str(example_path(1)),
                                 "--duration", str(DURATION), "--json", "--fleet", fleet, "--connect", ep,
                                 "--save", str(npz)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        try:
            t_end = time.monotonic() + 60
            while now["k"] < 200 and time.monotonic() < t_end:
                time.sleep(0.01)
            assert now["k"] >= 200, "the fleet did not start"
            for j, ((node, data), k) in enumerate(zip(payloads, steps)):
                # the decoder under test must reject whatever the structural check calls
                # malformed (else a payload it would use could slip through the filter)
                try:
                    wire.decode_out(data, node, 1, np.zeros(1))
                    accepted = True
                except wire.Invalid:
                    accepted = False
                sent["decoder_disagrees"] += accepted != (k is not None)
                if k is not None and k >= now["k"] - 64:
                    sent["filtered"] += 1
                    continue
                pubs[node].put(data)
                sent["n"] += 1
                sent["well_formed_sent"] += k is not None
                if j % 50 == 49:
                    time.sleep(0.005)          # ~5,000 payloads/s: the rate the agents were fuzzed at before
            assert proc.poll() is None, "the run ended before the fuzzing did: every payload must hit a live fleet"
            t_sent = time.monotonic() - t0 - t_gen
            out, err = proc.communicate(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        del sub
    print(f"\nfuzz: {sent} of {len(payloads)}; generated in {t_gen:.1f} s, fleet start + sending {t_sent:.1f} s, "
          f"run done {time.monotonic() - t0 - t_gen:.1f} s after")
    assert proc.returncode == 0, err
    assert sent["decoder_disagrees"] == 0, sent
    # Measured: 165 of the 10,800 payloads well-formed OUTs (mutations that kept a valid
    # message of steps 0..50), all of steps long passed, so all sent; 0 filtered. A filtered
    # one needs a replaced step field to land within 64 steps of the fleet's or ahead of it:
    # at most 1 % may be, so the fuzz still sends 99 % of what hypothesis generated, and
    # well-formed old samples (the receivers' old_step path) must reach the agents (50: a
    # third of the measured count, for another hypothesis version's choices).
    assert sent["filtered"] <= 0.01 * len(payloads) and sent["n"] + sent["filtered"] == len(payloads), sent
    assert sent["n"] >= 10_000 and sent["well_formed_sent"] >= 50, sent
    doc = json.loads(out)
    assert all(a["steps"] == doc["steps"] for a in doc["agents"].values()), "an agent stopped"
    assert doc["invalid"] > 1000, doc["invalid"]
    sc = load_scenario(example_path(1)).with_overrides(duration=DURATION)
    sim = simulate(design_fleet(sc))
    assert_run_equals_simulation(np.load(npz), sim, sc.agent_ids)   # the simulator's code path: exactly
