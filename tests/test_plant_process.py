"""Plants outside the agent, end to end: `cornet run --plants process` in lockstep equals
`cornet simulate` bit for bit (Example 1, and with a one-step delay), also with seeded
measurement noise; a plant process killed in realtime triggers the agent's safe action and
is reported while the rest of the fleet goes on; a user's adapter loaded by MODULE:FACTORY
runs a fleet, without ground truth, and the summary says e_i is not available.

Every run bounds its own time (subprocess timeouts) and `cornet run` stops its children.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from proc_util import child_with
from scenario_util import ROOT, modified, write
from shared.design import design_fleet
from shared.scenario import load_scenario
from coordinator.analysis.simulate import simulate

TESTS = Path(__file__).resolve().parent


def cornet(*args, timeout=120, env=None):
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(TESTS), e.get("PYTHONPATH", "")])
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=e)


def _equal_to_simulation(path, npz, **over):
    sc = load_scenario(path).with_overrides(**over)
    sim = simulate(design_fleet(sc))
    got = np.load(npz)
    for i in sc.agent_ids:
        for name, ref in (("e", sim.e[i]), ("x", sim.x[i]), ("u", sim.u[i]), ("z", sim.z[i])):
            assert not np.isnan(got[f"{name}_{i}"]).any(), f"agent {i}: {name} has steps without telemetry"
            # bit for bit: the same float64 operations in the same order, exact over the wire
            assert np.array_equal(got[f"{name}_{i}"], ref), f"agent {i}: {name} differs"


def test_plant_processes_in_lockstep_equal_the_simulation(tmp_path):
    """Example 1 over 7 s (a switch at 6 s), plant processes on both sides of the boundary."""
    npz = tmp_path / "run.npz"
    r = cornet("run", "scenarios/paper-example-1.toml", "--plants", "process", "--duration", "7", "--json",
               "--save", npz)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    assert doc["invalid"] == 0 and doc["stale"] == 0, doc
    assert all(a["plant_lost"] == 0 for a in doc["agents"].values()), doc
    assert set(doc["plants"]) == {"1", "2", "3"} and all(p["commands"] == 700 for p in doc["plants"].values()), doc
    _equal_to_simulation(ROOT / "scenarios/paper-example-1.toml", npz, duration=7.0)


def test_plant_processes_with_delay_and_seeded_noise_equal_the_simulation(tmp_path):
    """delay 1 and noise_std 1e-3 (seed 11): the same noise in simulate and in the run."""
    def f(d):
        d["plant"] = {"noise_std": 1e-3, "seed": 11}
        d["time"]["delay"] = 1
    path = write(tmp_path, modified(1, f))
    npz = tmp_path / "run.npz"
    r = cornet("run", path, "--plants", "process", "--duration", "4", "--json", "--save", npz)
    assert r.returncode == 0, r.stderr[-3000:]
    _equal_to_simulation(path, npz, duration=4.0)
    # and the in-agent plant draws the very same noise
    npz2 = tmp_path / "run2.npz"
    r = cornet("run", path, "--duration", "2", "--json", "--save", npz2)
    assert r.returncode == 0, r.stderr[-3000:]
    _equal_to_simulation(path, npz2, duration=2.0)


def test_user_adapter_runs_a_fleet_without_ground_truth(tmp_path):
    """test_plant_adapters:no_truth is the exact plant reporting no (x, w): the fleet runs,
    the summary says e_i is not available and reports the measured residual instead."""
    def f(d):
        d["agent"][1]["plant"] = {"adapter": "plant_adapters_for_tests:no_truth"}
    path = write(tmp_path, modified(1, f))
    r = cornet("run", path, "--duration", "3", "--json")
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    a2, a1 = doc["agents"]["2"], doc["agents"]["1"]
    assert a2["e_available"] is False and a2["max_abs_e_tail"] is None, a2
    assert a2["max_abs_residual_tail"] is not None and a2["steps"] == 300, a2
    assert a1["e_available"] is True and a1["max_abs_e_tail"] is not None
    from coordinator.runtime.results import summary_table
    assert "agent 2: e: n/a (no ground truth from its plant)" in summary_table(doc)


def test_killed_plant_process_in_realtime_triggers_the_safe_action(tmp_path):
    """Realtime, 100 Hz, 6 s: agent 3's plant process is killed once it has published step
    250 (seen by this test's own session in the mesh). Agent 3 applies on_plant_loss = "zero"
    for every step after it (counted, reported), publishes nothing for them, and agents 1 and
    2 keep running every step."""
    import zenoh
    from zenoh_util import listening_peer
    from shared import wire

    def f(d):
        d["agent"][2]["plant"] = {"on_plant_loss": "zero"}
    path = write(tmp_path, modified(1, f))
    conf, ep = listening_peer()
    seen = []
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber("cornet/*/agent/3/plant/meas",
                                   lambda smp: seen.append(wire.decode(smp.payload.to_bytes())[3]))
        p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", str(path), "--run-mode", "realtime",
                              "--plants", "process", "--duration", "6", "--json", "--connect", ep,
                              "--meas-stale", "10"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 90
            while (not seen or seen[-1] < 250) and time.monotonic() < deadline and p.poll() is None:
                time.sleep(0.01)
            assert seen and seen[-1] >= 250, "agent 3's plant never reached step 250"
            pid = child_with(p.pid, ["plant", "--id", "3"])
            os.kill(pid, signal.SIGKILL)
            out, err = p.communicate(timeout=120)
            # the run reports the dead plant as a failed child (exit 1) and still its result
            assert p.returncode == 1 and "plant-3 exited" in err, err[-2000:]
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
            sub.undeclare()
    doc = json.loads(out)
    a3, a1, a2 = doc["agents"]["3"], doc["agents"]["1"], doc["agents"]["2"]
    # killed at step ~250 of 600: ~350 steps without a plant, fewer by the periods agent 3
    # overran (skipped, not executed: up to ~100 under heavy load), more by the kill's latency
    assert 200 <= a3["plant_lost"] <= 400, a3
    assert a3["on_plant_loss"] == "zero"
    assert doc["plants"]["3"]["lost"] is True, doc["plants"]
    # its neighbour window moves with the clock while the plant is lost: the neighbours'
    # samples are stored as what they are, not counted invalid "ahead" (measured 1,295 of
    # them before, 0 now)
    assert a3["invalid_by_reason"].get("ahead", 0) == 0 and a3["received"] > 300, a3
    # the others' plants are alive: they keep running. On a loaded machine a measurement can
    # reach its agent late (with meas_stale = 2: 1 step in 400 at load 16, 3 in 100 at load
    # 18), hence --meas-stale 10 (100 ms) here; what is still lost is load, not the kill: at
    # most a tenth of the steps, where the kill costs agent 3 more than half of them
    for a in (a1, a2):
        assert a["plant_lost"] <= max(10, 0.1 * a["steps"]) and a["steps"] >= 300, a
