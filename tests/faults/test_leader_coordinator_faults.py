"""No single point of failure (issue 14): the leader and the coordinator of a live fleet
(`cornet run --faults`) are killed and restarted, or paused, in lockstep and in realtime.
Each run completes with exit 0; every agent reconverges (max |e_i| over the last 10 % of the
run at the fault-free level); the recording is complete (every step of every agent in the
.rrd and in the summary); in lockstep the run equals `simulate` of the same plan.

The leader's outage is the edges from node 0 removed (announced, so exact in lockstep; its
ground truth comes from its model where its telemetry is missing); the coordinator's removes
nothing (lockstep waits for `cornet coordinator --resume`; realtime agents follow what was
announced). Lease 500 ms, as in the other fault tests, so that a 1 s pause is detected. Each run
bounds its own time (subprocess timeout); `cornet run` stops its children on every path."""
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from detection import assert_lost_at_once, assert_lost_by_lease, assert_lost_within_lease
from exact import assert_run_equals_simulation
from scenario_util import ROOT, example_path
from shared.design import design_fleet
from shared.faults import parse_faults
from shared.scenario import load_scenario
from shared.toml_out import dumps
from coordinator.analysis.simulate import simulate

SCEN = str(example_path(1))


def _run(tmp_path, faults, mode, duration, timeout):
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": faults}))
    npz, rrd = tmp_path / "run.npz", tmp_path / "run.rrd"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--faults", str(plan), "--json",
                        "--lease", "500", "--run-mode", mode, "--duration", str(duration), "--save", str(npz),
                        "--rrd", str(rrd), "--timeout", "2"], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout)
    assert r.stdout, r.stderr[-3000:]
    return r, json.loads(r.stdout), np.load(npz), rrd


def _rrd_counts(path, ids):
    """Steps of e recorded per agent in the .rrd (read back as in tests/test_recorder.py)."""
    from test_recorder import read_rrd
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = read_rrd(path)
    return {i: len(got[f"agents/{i}/e"]) for i in ids}, len(got["leader/y"])


def _tail(e, frac=0.1):
    n = len(e)
    return float(np.nanmax(np.abs(e[n - int(frac * n):])))


def _complete(doc, got, rrd, K, ids):
    """Every step of every agent: in the summary, in the trajectories, in the recording."""
    for i in ids:
        assert doc["agents"][str(i)]["steps"] == K, (i, doc["agents"][str(i)]["steps"])
        assert np.isfinite(got[f"e_{i}"]).all(), i
    per_agent, leader = _rrd_counts(rrd, ids)
    assert per_agent == {i: K for i in ids} and leader == K, (per_agent, leader)


LOCKSTEP = {
    "leader_kill": [{"kind": "kill", "node": "leader", "start": 4.0, "restart_after": 1.0}],
    "leader_pause": [{"kind": "pause", "node": "leader", "start": 4.0, "end": 5.0}],
    "coordinator_kill": [{"kind": "kill", "node": "coordinator", "start": 4.0, "restart_after": 1.0}],
}


# The leader pause was an intermittent failure (issue 22, about one run in six): the fault
# plan puts the leader's edges back at step 500, announced while the leader was lost and so
# confirmed at once; the rejoin at J = 500 did not confirm it again, so the woken leader
# published step 500 before agent 1's new subscription had reached it. Fixed in
# coordinator/runtime/announce.py `rejoin` (tests/test_edge_slots.py); strict since.
@pytest.mark.parametrize("case", list(LOCKSTEP))
def test_lockstep_leader_or_coordinator_fault_equals_the_simulation_complete_and_reconverged(tmp_path, case):
    faults, duration = LOCKSTEP[case], 30.0
    r, doc, got, rrd = _run(tmp_path, faults, "lockstep", duration, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert doc["failed"] == {} and doc["died"] == [] and doc["lost_by_fault"] == []
    sc = load_scenario(example_path(1)).with_overrides(duration=duration)
    fd = design_fleet(sc)
    K, ids = int(round(duration / sc.dt)), sc.agent_ids
    sim = simulate(fd, faults=parse_faults(faults, ids, sc.dt))
    free = simulate(fd, keep_states=False)
    # the same code path on the same inputs, the leader's outage announced as the edges from
    # node 0 removed over exactly [start, end): bit for bit (tests/exact.py)
    assert_run_equals_simulation(got, sim, ids)
    _complete(doc, got, rrd, K, ids)
    # reconverged: a 1 s outage of node 0's edges holds agent 1's leader estimate error
    # (the exact design propagates it with the model, it does not grow), so convergence is
    # delayed by about the outage: e^(1.0 * 1 s) = 2.7x at the design's certified -1.0 /s,
    # measured 4.1x where both tails are near rounding (1.4e-11 fault-free, 5.8e-11);
    # a coordinator outage removes nothing (equal to the fault-free run). The bound: within
    # 10x of the fault-free tail (the delay of ~2.3 s of decay), or at rounding (1e-9)
    assert fd.certificate.decay_rate <= -0.9, fd.certificate          # the rate the argument uses
    for i in ids:
        assert _tail(sim.e[i]) <= max(10.0 * _tail(free.e[i]), 1e-9), (i, _tail(sim.e[i]), _tail(free.e[i]))
    f = doc["faults"][0]
    assert f["detected_at"] is not None and f["recovered_at"] is not None, f
    if case == "leader_kill":       # the socket closes: liveliness within milliseconds
        assert_lost_at_once(f)
        assert doc["leader"]["computed_steps"] > 0
    elif case == "leader_pause":    # the lease
        assert_lost_by_lease(f)
    else:
        assert doc["resumed"] and doc["leader"]["computed_steps"] == 0


def test_realtime_leader_kill_pause_and_coordinator_kill_complete_and_reconverge(tmp_path):
    # one run, the three faults apart from each other, the coordinator's outage (its restart
    # and start-up: ~2.5 s) clear of the switches at 6 s and 12 s; every fault over by 10 s
    faults = [{"kind": "kill", "node": "leader", "start": 1.0, "restart_after": 1.0},
              {"kind": "pause", "node": "leader", "start": 3.0, "end": 4.0},
              {"kind": "kill", "node": "coordinator", "start": 7.0, "restart_after": 1.0}]
    duration = 24.0
    r, doc, got, rrd = _run(tmp_path, faults, "realtime", duration, timeout=duration + 90)
    assert r.returncode == 0, r.stderr[-3000:]
    assert doc["failed"] == {} and doc["died"] == [] and doc["lost_by_fault"] == []
    kill, pause, co = doc["faults"]
    assert_lost_at_once(kill)
    assert_lost_by_lease(pause)
    # the coordinator's sockets close at once; its loss is timed by the injector's own
    # session and thread (a process of its own, slower to be scheduled on a loaded machine)
    assert_lost_within_lease(co)
    for f in (kill, pause, co):
        assert f["recovered_at"] is not None, f
    assert doc["resumed"] and doc["leader"]["computed_steps"] > 0
    sc = load_scenario(example_path(1)).with_overrides(duration=duration)
    K, ids = int(round(duration / sc.dt)), sc.agent_ids
    _complete(doc, got, rrd, K, ids)
    # reconverged: the last 10 % (21.6-24 s) far below the level just after the faults
    # (10-15 s). The executed design decays at 1.0 /s; realtime outages last longer than
    # planned (detection, restart) and vary with the machine's load, so the fault-free run
    # and the plan's simulation are no reference (measured 16x and 470x the plan's
    # simulation in two runs); the decay is: measured 1e-5 .. 2.5e-4 of the level after the
    # faults; bound 1e-2. A level after the faults that is small already meets realtime's own
    # floor (late and stale samples at load: max |e| over the last 6 s of a fault-free 60 s
    # realtime run 2e-4 .. 1e-3, README): a tail at or below 1e-3 has reconverged too (agent 3
    # once at load ~6: tail 7.8e-5, 1.02e-2 of a level of 7.6e-3). Not reconverging is ~1 (7.74)
    for i in ids:
        e = np.abs(got[f"e_{i}"])
        tail, peak = _tail(e), float(np.nanmax(e[1000:1500]))     # 10 - 15 s: just after the faults
        print(f"agent {i}: tail {tail:.3g}, {tail / peak:.3g} of the level after the faults")
        # on failure: what the agents counted and what the coordinator said, to diagnose by
        assert tail <= max(1e-2 * peak, 1e-3), (i, tail, peak, {a: doc["agents"][str(a)] for a in ids},
                                     doc["faults"], r.stderr[-4000:])
    # the coordinator's outage outlasted the announced horizon: the agents held the assignment
    # in force (no switch in the outage: the same graph), and counted it
    assert all(doc["agents"][str(i)]["held"] > 0 for i in ids)
