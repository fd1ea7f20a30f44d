"""Bad samples injected by a rogue Zenoh session while a lockstep fleet runs: each kind
(bad version, wrong dimension, NaN, forged sender, old step) is counted under its reason
and dropped, and the run goes on unharmed: its trajectories still equal the simulation
exactly (tests/exact.py; so no bad sample was ever used)."""
import json
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from shared import wire
from exact import assert_run_equals_simulation
from zenoh_util import listening_peer
from shared.design import design_fleet
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from coordinator.analysis.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SCEN = "scenarios/paper-example-1.toml"


def test_bad_samples_are_counted_and_dropped_while_the_run_goes_on(tmp_path):
    fleet = f"rogue-{uuid.uuid4().hex[:8]}"     # unique: no other run on this machine shares its keys
    keys = FleetKeys(fleet)
    conf, ep = listening_peer()
    npz = tmp_path / "run.npz"
    with zenoh.open(conf) as rogue:
        progress = {"k": -1}
        sub = rogue.declare_subscriber(keys.telemetry(0), lambda s: progress.__setitem__(
            "k", max(progress["k"], msgpack.unpackb(s.payload.to_bytes())[3])))
        pubs = {n: rogue.declare_publisher(keys.out(n)) for n in (0, 1, 2, 3)}
        stop = threading.Event()
        sent = {"n": 0}

        def inject():
            y, bad = np.array([0.25]), np.array([np.nan])
            while not stop.is_set():
                k = progress["k"]
                if k < 200:
                    time.sleep(0.005)
                    continue
                for n, pub in pubs.items():
                    yh = None if n == 0 else y
                    pub.put(msgpack.packb([99, wire.OUT, n, k + 1, y.tobytes(), b"" if n == 0 else y.tobytes()]))
                    pub.put(wire.encode_out(n, k + 1, np.zeros(2), None if n == 0 else np.zeros(2)))   # dims
                    pub.put(wire.encode_out(n, k + 1, bad, yh))                                   # NaN
                    pub.put(wire.encode_out(n + 7, k + 1, y, yh))                                # forged
                    pub.put(wire.encode_out(n, 3, y, yh))                                        # old step
                    pub.put(b"\x93garbage")
                sent["n"] += 1
                time.sleep(0.01)

        th = threading.Thread(target=inject, daemon=True)
        th.start()
        try:
            r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--duration", "40", "--json",
                                "--fleet", fleet, "--connect", ep, "--save", str(npz)],
                               cwd=ROOT, capture_output=True, text=True, timeout=90)
        finally:
            stop.set()
            th.join(2)
    assert r.returncode == 0, r.stderr
    assert sent["n"] > 5, "the rogue never injected (run too short?)"
    doc = json.loads(r.stdout)
    reasons = {}
    for a in doc["agents"].values():
        for k, v in a["invalid_by_reason"].items():
            reasons[k] = reasons.get(k, 0) + v
    for reason in ("version", "dims", "nonfinite", "sender", "old_step", "decode"):
        assert reasons.get(reason, 0) > 0, (reason, reasons)
    assert doc["invalid"] == sum(reasons.values()) and doc["stale"] == 0
    sc = load_scenario(ROOT / SCEN).with_overrides(duration=40.0)
    sim = simulate(design_fleet(sc))
    assert_run_equals_simulation(np.load(npz), sim, sc.agent_ids)   # the simulator's code path: exactly
