"""Lockstep `cornet run` equals `simulate` on the shipped examples, across switches.

Every process runs the same AgentStep / SimulatedPlant / LeaderStep code as the
simulator, sums the neighbour terms in the same order (leader first, then by the
schedule's order) and gets bit-exact float64 over the wire, so the trajectories are
identical: the assertion is exact array equality (README: "bit for bit"). 13 s of scenario
time covers the switches at 6 s and 12 s (the period is g1 6 s, g2 6 s, g3 6 s, g0 2 s).
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shared.design import design_fleet
from shared.scenario import load_scenario
from coordinator.analysis.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def cornet(*args, timeout=90):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _compare(scenario, npz, **over):
    sc = load_scenario(ROOT / scenario).with_overrides(**over)
    sim = simulate(design_fleet(sc))
    got = np.load(npz)
    for i in sc.agent_ids:
        for name, ref in (("e", sim.e[i]), ("x", sim.x[i]), ("u", sim.u[i]), ("z", sim.z[i])):
            assert not np.isnan(got[f"{name}_{i}"]).any(), f"agent {i}: {name} has steps without telemetry"
            d = np.max(np.abs(got[f"{name}_{i}"] - ref))
            assert np.array_equal(got[f"{name}_{i}"], ref), f"agent {i}: {name} differs from simulate by {d:.3g}"
    return sc


@pytest.mark.parametrize("example", [1, 2, 3])
def test_lockstep_run_equals_simulation(example, tmp_path):
    npz = tmp_path / "run.npz"
    r = cornet("run", f"scenarios/paper-example-{example}.toml", "--duration", "13", "--json", "--save", str(npz))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["steps"] == 1300 and doc["invalid"] == 0 and doc["stale"] == 0, doc
    assert all(a["steps"] == 1300 and a["timeouts"] == 0 for a in doc["agents"].values()), doc
    _compare(f"scenarios/paper-example-{example}.toml", npz, duration=13.0)


def test_lockstep_with_one_step_delay_and_bundles_over_zenoh(tmp_path):
    npz = tmp_path / "run.npz"
    r = cornet("run", "scenarios/paper-example-2.toml", "--duration", "7", "--delay", "1", "--bundles", "zenoh",
               "--json", "--save", str(npz))
    assert r.returncode == 0, r.stderr
    _compare("scenarios/paper-example-2.toml", npz, duration=7.0, delay=1)


def test_agent_process_imports_no_scipy_rerun_or_matplotlib():
    code = ("import sys, agent.process, agent.leader_process, agent.zenoh_io, shared.wire, shared.keys; "
            "bad = [m for m in ('scipy', 'rerun', 'matplotlib') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr


def _children(pid):
    r = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(x) for x in r.stdout.split()]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    st = Path(f"/proc/{pid}/stat")
    return not (st.exists() and st.read_text().split()[2] == "Z")


def _start_long_run(duration="2000", run_for=2.0):
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml",
                          "--duration", duration, "--timeout", "1"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 20
    kids = []
    while time.monotonic() < deadline and len(kids) < 5:
        time.sleep(0.2)
        kids = _children(p.pid)
    assert len(kids) == 5, "the fleet did not start"
    time.sleep(run_for)       # let it run
    return p, kids


def test_ctrl_c_stops_every_child_within_its_grace_period():
    """`cornet run` passes SIGINT on and SIGKILLs a child still there after a 1.5 s grace
    (coordinator/launch/supervisor.py stop_all): every child is gone when it exits. Measured at load
    11-22: 0.74-1.04 s. The bound is the grace plus 1.5 s for a loaded 2-core machine
    (scheduling `cornet run` itself, delivering SIGKILL, reaping); a child that ignored
    the signals and survived would fail the liveness check whatever the time. The time is
    printed, and bounded only loosely (grace + 6 s): the check is that the grace's SIGKILL
    path ran, not a race with a loaded machine's scheduler."""
    p, kids = _start_long_run()
    try:
        t = time.monotonic()
        p.send_signal(signal.SIGINT)
        p.wait(timeout=10)
        took = time.monotonic() - t
        assert not any(_alive(k) for k in kids), "children survive Ctrl-C"
        print(f"Ctrl-C: every child gone {took:.2f} s after the signal")
        assert took <= 1.5 + 6.0, took
        assert p.returncode == 130
    finally:
        p.kill()
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)


def test_a_dead_agent_is_reported_and_the_run_fails_without_hanging():
    """Killed once the fleet is under way (its PROGRESS past step 100, watched from a peer the
    fleet joins): a kill before step 0 would test the start barrier instead (30 s)."""
    import queue
    import zenoh
    from shared import wire
    from shared.keys import FleetKeys
    from tests.zenoh_util import listening_peer
    conf, ep = listening_peer()
    keys = FleetKeys("dead" + os.urandom(4).hex())
    steps: queue.Queue = queue.Queue()
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber(keys.progress_all, lambda smp: steps.put(smp.payload.to_bytes()))
        p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml",
                              "--duration", "20", "--timeout", "1", "--fleet", keys.fleet, "--connect", ep], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline, k = time.monotonic() + 60, -1
            while k < 100 and time.monotonic() < deadline:
                try:
                    k = max(k, wire.decode_progress(steps.get(timeout=1.0)).step)
                except queue.Empty:
                    pass
            assert k >= 100, "the fleet did not get under way"
            kids = _children(p.pid)
            assert len(kids) == 5
            # children: coordinator, leader, agents in scenario order -> the last one is an agent
            os.kill(kids[-1], signal.SIGKILL)
            sub.undeclare()
            # the survivors drop the dead node's edges (liveliness) and the fleet exits non-zero
            # instead of hanging (the 2000 steps take a few seconds; 80 s is a generous bound)
            out, err = p.communicate(timeout=80)
            assert p.returncode == 1
            assert "exited with status" in err or "DIED" in out
        finally:
            kids = _children(p.pid) if p.poll() is None else []
            p.kill()
            for c in kids:
                if _alive(c):
                    os.kill(c, signal.SIGKILL)
