"""The C agent (agent/c/, zenoh-pico) in a Python fleet: `cornet run --c-agents`.

- Its decoder drops what the Python agent's drops, for the same reason: the fuzz payloads
  of tests/faults/test_fuzz_agent.py (random bytes, random msgpack structures, mutated valid
  messages) and hand-written edge cases, through the C codec (cffi) against shared/wire.py.
- A mixed lockstep fleet (agent 2 in C) under a fault plan (a dropped link, bad samples
  injected on a neighbour's output key, hypothesis payloads from a rogue session) equals
  `simulate(..., c_agents={2})` bit for bit: the C agent used no bad sample, and counted them.
- Killed and restarted by a fault plan, the C agent rejoins at the planned step and the
  fleet reconverges.
- It refuses a fleet whose bundle differs from the one it was generated from.

zenoh-pico is built once from its tarball and cached (coordinator/embedded/c_build.py); the first
test to need it pays ~30 s (measured 28 s at load 1), every later one reuses it.
"""
import json
import re
import shutil
import subprocess
import sys
import time
import uuid

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings, strategies as st

pytest.importorskip("cffi")
for tool in ("cc", "cmake"):
    if shutil.which(tool) is None:
        pytest.skip(f"no {tool} on this machine: the C agent cannot be built", allow_module_level=True)

from exact import assert_run_equals_simulation
from faults.test_fuzz_agent import msgpack_values, mutated, well_formed_out
from scenario_util import ROOT, example_path
from zenoh_util import listening_peer
from shared import wire
from shared.bundle import to_bytes
from shared.design import design_fleet
from shared.faults import parse_faults
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from shared.toml_out import dumps
from coordinator.embedded import c_build
from coordinator.analysis.simulate import simulate

SCEN = str(example_path(1))
BAD = ["random", "truncated", "oversized", "bad_version", "wrong_dim", "nan", "inf", "forged_sender",
       "duplicate", "reordered", "stale"]


@pytest.fixture(scope="module")
def codec():
    mod = c_build.wire_codec()
    ffi, lib = mod.ffi, mod.lib
    doc, out, k = ffi.new("cw_doc *"), ffi.new("double[64]"), ffi.new("int64_t *")

    def decode(data: bytes, node: int, p2: int = 1) -> str:
        r = lib.cw_decode_out(doc, data, len(data), node, p2, out, k)
        return "ok" if r < 0 else ffi.string(lib.CW_REASONS[r]).decode()
    return decode


def python_reason(data: bytes, node: int, p2: int = 1) -> str:
    try:
        wire.decode_out(data, node, p2, np.zeros(p2))
        return "ok"
    except wire.Invalid as exc:
        return exc.reason


@settings(max_examples=400, deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(node=st.sampled_from((0, 1, 2, 3)), raw=st.binary(max_size=256), structure=msgpack_values, mut=mutated())
def test_c_decoder_drops_what_python_drops_for_the_same_reason(codec, node, raw, structure, mut):
    for n, data in ((node, raw), (node, msgpack.packb(structure, use_bin_type=True)), mut):
        assert codec(data, n) == python_reason(data, n), (n, data)


Y = np.array([0.5]).tobytes()
EDGE_CASES = [
    msgpack.packb([1, 1, 2, 7, Y, Y]),                                   # valid
    msgpack.packb([1, 1, 0, 7, Y, b""]),                                 # valid, leader
    msgpack.packb([1, 1, 2, 7, Y, Y]) + b"\x00",                         # trailing byte
    msgpack.packb([True, 1, 2, 7, Y, Y]), msgpack.packb([1.0, 1, 2, 7, Y, Y]),   # version not an int
    msgpack.packb([1, 1, 2, 2 ** 64 - 1, Y, Y]), msgpack.packb([1, 1, 2, 2 ** 62 + 1, Y, Y]),   # step
    msgpack.packb([1, 1, 2, -1, Y, Y]), msgpack.packb([1, 1, 2, 7.0, Y, Y]),
    msgpack.packb([1, 1, 2 ** 64 - 1, 7, Y, Y]), msgpack.packb([1, 1, False, 7, Y, Y]),     # sender
    msgpack.packb([1, 4, 2, 7, Y, Y]), msgpack.packb([1, 1, 2, 7, Y]),   # kind, field count
    msgpack.packb([1, 1, 2, 7, "x", Y]), msgpack.packb([1, 1, 2, 7, Y, np.array([np.nan]).tobytes()]),
    msgpack.packb([1, 1, 0, 7, Y, ""]),                                  # leader yhat a str
    b"\x96\x01\x01\x02\x07\xa2\xff\xfe" + b"\xc4\x08" + Y,               # invalid UTF-8 in a str
    b"\x96\x01\x01\x02\x07\x81\x91\x01\x01" + b"\xc4\x08" + Y,           # a list as a map key
    b"\xc1", b"", b"\x96\x01\x01\x02\x07\xc4\x08" + Y[:4],               # reserved byte, empty, cut
    b"\x96\x01\x01\x02\x07\xd6\xff\x00\x00\x00\x01\xc4\x08" + Y,         # a timestamp ext as y_d
    b"\x96\x01\x01\x02\x07\xc7\x05\xff\x00\x00\x00\x00\x00\xc4\x08" + Y,  # a timestamp of a bad length
    b"\x91" * 40 + b"\x01",                                              # nested deeper than the codec's bound
]


@pytest.mark.parametrize("data", EDGE_CASES)
def test_c_decoder_edge_cases_as_python(codec, data):
    assert codec(data, 2) == python_reason(data, 2)


# --------------------------------------------------------------------------- live fleets
def _run(tmp_path, faults, *extra, timeout=150, peer=()):
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": faults}))
    npz = tmp_path / "run.npz"
    argv = [sys.executable, "-m", "coordinator.cli", "run", SCEN, "--faults", str(plan), "--json", "--lease", "500",
            "--save", str(npz), "--logs", str(tmp_path / "logs"), "--c-agents", "2", *extra]
    for ep in peer:
        argv += ["--connect", ep]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), npz


def _payloads(n_examples: int) -> list[tuple[int, bytes]]:
    """Hypothesis fuzz payloads of tests/faults/test_fuzz_agent.py on the output keys agent 2
    hears (leader, 1, 3), well-formed OUTs left out (a forged sample of a step still
    needed cannot be told from a genuine one, docs/faults.md)."""
    out = []

    @settings(max_examples=n_examples, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(node=st.sampled_from((0, 1, 3)), raw=st.binary(max_size=256), structure=msgpack_values, mut=mutated())
    def gen(node, raw, structure, mut):
        for n, data in ((node, raw), (node, msgpack.packb(structure, use_bin_type=True)), mut):
            if n in (0, 1, 3) and well_formed_out(data, n) is None:
                out.append((n, data))
    gen()
    return out


# Was an expected failure: zenoh-pico closed the C agent's session on a sample for a key
# expression id it had just undeclared (a switch unsubscribing a neighbour) and its teardown
# raced the main thread's put (SIGSEGV); both patched in the cached build (docs/embedded.md,
# Known limits). After the patches 30 of 30 runs passed, and 6 of 6 of the debug-log build
# (CORNET_ZENOH_PICO_LOG=debug), which had failed 4 of 8 before.
def test_mixed_fleet_with_a_c_agent_under_faults_equals_the_simulation_bit_for_bit(tmp_path):
    faults = [{"kind": "drop_link", "from": 3, "to": 2, "start": 7.0, "end": 9.0},
              # every kind of bad sample but "oversized" (200 kB), which a zenoh-pico client behind
              # its router does not sink at these rates: the router's back-pressure stalls a
              # lockstep fleet (docs/embedded.md, "Known limits"); it ends 6 s before the run does,
              # so that the router has drained its queues when the last telemetry is due
              {"kind": "inject", "agent": 1, "start": 1.0, "end": 6.0, "rate": 100,
               "payloads": [p for p in BAD if p != "oversized"]}]
    payloads = _payloads(150)
    fleet = f"cfuzz-{uuid.uuid4().hex[:8]}"
    keys = FleetKeys(fleet)
    conf, ep = listening_peer()
    with zenoh.open(conf) as rogue:
        now = {"k": -1}
        sub = rogue.declare_subscriber(keys.telemetry(0), lambda s: now.__setitem__(
            "k", max(now["k"], msgpack.unpackb(s.payload.to_bytes())[3])))
        pubs = {n: rogue.declare_publisher(keys.out(n)) for n in (0, 1, 3)}
        proc, npz = _run(tmp_path, faults, "--duration", "12", "--fleet", fleet, peer=[ep])
        try:
            t_end = time.monotonic() + 90
            while now["k"] < 100 and time.monotonic() < t_end and proc.poll() is None:
                time.sleep(0.01)
            assert now["k"] >= 100, "the fleet did not start"
            for j, (node, data) in enumerate(payloads):
                pubs[node].put(data)
                if j % 50 == 49:
                    time.sleep(0.005)
            assert proc.poll() is None, "the run ended before the fuzzing did"
            hwm = c_agent_peak_rss_kb(fleet)       # after the fuzz: the inbox and buffers have been used
            out, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        del sub
    assert proc.returncode == 0, err
    doc = json.loads(out)
    a2 = doc["agents"]["2"]
    assert a2["steps"] == doc["steps"] == 1200, {k: v for k, v in a2.items() if k in ("steps", "stale", "timeouts", "received")}
    sc = load_scenario(example_path(1)).with_overrides(duration=12.0)
    sim = simulate(design_fleet(sc), faults=parse_faults(faults, sc.agent_ids, sc.dt), c_agents={2})
    assert_run_equals_simulation(np.load(npz), sim, sc.agent_ids)
    a2 = doc["agents"]["2"]
    reasons = a2["invalid_by_reason"]
    print(f"\nC agent 2: {len(payloads)} fuzz payloads sent, counted {a2['invalid']} invalid: {reasons}; "
          f"peak RSS {hwm} kB")
    # the injector's kinds on agent 1's key (heard by agent 2 throughout) and the fuzz on
    # the leader's, 1's and 3's: every reason a receiver can give shows up in the C agent's count
    for reason in ("decode", "version", "kind", "dims", "nonfinite", "sender", "old_step"):
        assert reasons.get(reason, 0) > 0, reasons
    assert a2["invalid"] == sum(reasons.values()) >= len(payloads) // 3, a2
    # the footprint goal: a C agent process <= 2 MB resident (statically linked:
    # measured 1.09-1.12 MB; linked against the shared glibc it was 2.1-2.2 MB)
    assert hwm is not None and hwm <= 2048, f"C agent 2 peak RSS {hwm} kB (VmHWM), the goal is <= 2048 kB"


def c_agent_peak_rss_kb(fleet: str) -> int | None:
    """VmHWM (kB) of the running C agent of `fleet` (its command line names the program and
    the fleet), None if there is none."""
    from pathlib import Path
    for d in Path("/proc").iterdir():
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
            if argv[0].endswith(b"cornet_c_agent") and fleet.encode() in argv:
                for line in (d / "status").read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1])
        except OSError:           # a process that ended meanwhile, or not ours to read
            continue
    return None


def test_c_agent_program_is_static_under_1_mb_and_refuses_a_host_name():
    """The program is one static file of at most 1 MB (no interpreter: nothing of libc.so or
    ld.so mapped at run time); it takes IP addresses only and says so for a name, once."""
    import struct
    exe = c_build.c_agent(design_fleet(load_scenario(example_path(1))).agents[2])
    data = exe.read_bytes()
    assert len(data) <= 1_000_000, f"{exe}: {len(data):,} B, the goal is <= 1 MB"
    phoff, = struct.unpack_from("<Q", data, 0x20)
    phentsize, phnum = struct.unpack_from("<HH", data, 0x36)
    types = [struct.unpack_from("<I", data, phoff + i * phentsize)[0] for i in range(phnum)]
    assert 3 not in types, "the program has a PT_INTERP header: it is dynamically linked"
    r = subprocess.run([str(exe), "--id", "2", "-m", "client", "-e", "tcp/no-such-host.invalid:7447", "--wait", "0.5"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2, r
    assert r.stderr.count("endpoint host 'no-such-host.invalid' is not an IP address") == 1, r.stderr


def test_cornet_run_gives_a_c_agent_ip_addresses():
    from coordinator.embedded.c_fleet import numeric_endpoint
    from shared.errors import ScenarioError
    assert numeric_endpoint("tcp/localhost:7447") == "tcp/127.0.0.1:7447"
    assert numeric_endpoint("tcp/localhost:7447#iface=lo") == "tcp/127.0.0.1:7447#iface=lo"
    for ep in ("tcp/127.0.0.1:7447", "tcp/[::1]:7447"):
        assert numeric_endpoint(ep) == ep
    with pytest.raises(ScenarioError, match="cannot resolve the host of endpoint tcp/no-such-host.invalid:1"):
        numeric_endpoint("tcp/no-such-host.invalid:1")


def test_c_agent_killed_and_restarted_rejoins_and_the_fleet_reconverges(tmp_path):
    faults = [{"kind": "kill", "agent": 2, "start": 3.0, "restart_after": 1.0}]
    proc, npz = _run(tmp_path, faults, "--duration", "15", "--timeout", "2")
    try:
        out, err = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:      # cornet run stops its children on every exit path
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    doc = json.loads(out)
    got = np.load(npz)
    assert doc["failed"] == {} and doc["died"] == [], doc
    (kill,) = doc["faults"]
    assert kill["enacted_step"] == 300 and "rejoined at step 401;" in kill["effect"], kill
    assert doc["agents"]["2"]["rejoins"] >= 1
    log = (tmp_path / "logs" / "agent-2-restart1.err").read_text()
    assert re.search(r"rejoins at step 401: no checkpoint: plant from x_init", log), log
    # the restarted C agent's plant restarts from x_init (no checkpoint in the C program),
    # a new error that decays at the design's rate (1.0 /s): the last 10 % (13.5-15 s) far
    # below the level just after the restart (4-6 s); measured 1.5e-2 of it at 12 s, bound 1e-2
    # at 15 s (a run of 12 s is too short for it)
    for aid, a in doc["agents"].items():
        peak = float(np.nanmax(np.abs(got[f"e_{aid}"][400:600])))
        assert a["max_abs_e_tail"] <= 1e-2 * peak, (aid, a["max_abs_e_tail"], peak)



def test_realtime_a_live_neighbour_silent_for_a_second_is_subscribed_to_anew_by_c_and_python(tmp_path):
    """shared/neighbour_rules.py resubscribe_due in both languages: under Zenoh's default lease
    (10 s) a 1.6 s pause leaves the paused node's token in place, so its readers believe it
    alive and hear nothing; after QUIET_S (1 s) each declares its subscription again.
    Agent 1 paused in g1 (0-6 s): the C agent 2 hears it; the C agent 2 paused in g2 (6-12 s):
    the Python agent 3 hears it. Both readers count it (resubscribed), and the fleet completes.
    (A leader outage is not this case: the plan cuts the leader's edges while it is down.)"""
    faults = [{"kind": "pause", "agent": 1, "start": 2.0, "end": 3.6},
              {"kind": "pause", "agent": 2, "start": 7.0, "end": 8.6}]
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": faults}))
    argv = [sys.executable, "-m", "coordinator.cli", "run", SCEN, "--faults", str(plan), "--json",
            "--run-mode", "realtime", "--duration", "11", "--logs", str(tmp_path / "logs"), "--c-agents", "2"]
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(proc.stdout)
    assert doc["failed"] == {} and doc["died"] == [], doc
    ag = doc["agents"]
    assert ag["2"]["resubscribed"] >= 1, (ag["2"], proc.stderr[-2000:])      # the C agent, of agent 1
    assert ag["3"]["resubscribed"] >= 1, (ag["3"], proc.stderr[-2000:])      # Python agent 3, of agent 2

def test_c_agent_refuses_a_fleet_whose_bundle_differs():
    sc = load_scenario(example_path(1))
    fd = design_fleet(sc)
    other = design_fleet(sc.with_overrides(dt=0.02)).agents[2]
    exe = c_build.c_agent(fd.agents[2])
    conf, ep = listening_peer()
    keys = FleetKeys(f"cb-{uuid.uuid4().hex[:8]}")
    with zenoh.open(conf) as s:
        q = s.declare_queryable(keys.bundle(2), lambda query: query.reply(keys.bundle(2), to_bytes(other)))
        r = subprocess.run([str(exe), "--id", "2", "--fleet", keys.fleet, "-m", "client", "-e", ep, "--wait", "10"],
                           capture_output=True, text=True, timeout=30)
        del q
    from shared.codegen import bundle_sha256
    assert r.returncode == 2, r.stderr
    assert f"has SHA-256 {bundle_sha256(other)}, this program was generated from {bundle_sha256(fd.agents[2])}" \
        in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1          # one message, no trace
