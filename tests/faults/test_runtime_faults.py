"""Faults injected into a live fleet (`cornet run --faults`), in lockstep and in realtime:
every process survives, bad samples are counted by reason and dropped, absent edges are
counted, dead and paused agents are detected by liveliness within the lease and rejoin,
and the measured convergence agrees with the certificate of the experienced signal.

The lease is 500 ms (`--lease 500`, Zenoh's transport/link/tx/lease) so that a paused
agent is lost in about half a second. Each run bounds its own time (subprocess timeout);
`cornet run` kills its children on every exit path."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from detection import assert_lost_at_once, assert_lost_by_lease
from exact import assert_run_equals_simulation
from scenario_util import ROOT, example_path
from shared.design import design_fleet
from shared.faults import parse_faults
from shared.scenario import load_scenario
from shared.toml_out import dumps
from coordinator.analysis.simulate import simulate

SCEN = str(example_path(1))


def _run(tmp_path, faults, *extra, timeout=150):
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": faults}))
    npz = tmp_path / "run.npz"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--faults", str(plan), "--json",
                        "--lease", "500", "--save", str(npz), "--logs", str(tmp_path / "logs"), *extra], cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout)
    assert r.stdout, r.stderr
    return r, json.loads(r.stdout), np.load(npz)


def _log(tmp_path, name):
    p = tmp_path / "logs" / f"{name}.err"
    return p.read_text(errors="replace") if p.exists() else ""


def _fault_free_tail(duration, last_steps=None):
    """max |e_i| of the simulation without faults: over the last 10 % of the run (the run
    document's max_abs_e_tail), or over the last `last_steps` steps."""
    sc = load_scenario(example_path(1)).with_overrides(duration=duration)
    sim = simulate(design_fleet(sc))
    n = last_steps or max(1, int(round(duration / sc.dt)) // 10)
    return {str(i): float(np.abs(sim.e[i][-n:]).max()) for i in sc.agent_ids}


def _assert_detection_times(kill, pause):
    """A killed agent is lost at once, a paused one by its lease (tests/detection.py)."""
    assert_lost_at_once(kill)
    assert_lost_by_lease(pause)


def _reasons(doc):
    out = {}
    for a in doc["agents"].values():
        for k, v in a["invalid_by_reason"].items():
            out[k] = out.get(k, 0) + v
    return out


ALL_BAD = ["random", "truncated", "oversized", "bad_version", "wrong_dim", "nan", "inf", "forged_sender",
           "duplicate", "reordered", "stale"]


def test_lockstep_drop_link_and_inject_equal_the_simulation_of_the_experienced_signal(tmp_path):
    faults = [{"kind": "drop_link", "from": 2, "to": 1, "start": 3.0, "end": 6.0},
              {"kind": "drop_link", "from": 0, "to": 1, "start": 8.0, "end": 9.0, "every": 4.0},
              # rate is per wall-clock second; a lockstep run covers the 34 s window in ~1-1.5 s
              {"kind": "inject", "agent": 2, "start": 1.0, "end": 35.0, "rate": 600, "payloads": ALL_BAD}]
    r, doc, got = _run(tmp_path, faults, "--duration", "40")
    assert r.returncode == 0, r.stderr
    sc = load_scenario(example_path(1)).with_overrides(duration=40.0)
    fd = design_fleet(sc)
    sim = simulate(fd, faults=parse_faults(faults, sc.agent_ids, sc.dt))
    # bit-exact code path and the drop announced as an assignment: exactly equal, as in
    # test_runtime_lockstep (a used bad sample or a drop a step off would show at once)
    assert_run_equals_simulation(got, sim, sc.agent_ids)
    reasons = _reasons(doc)
    for reason in ("decode", "version", "dims", "nonfinite", "sender", "old_step"):
        assert reasons.get(reason, 0) > 0, reasons
    assert doc["invalid"] == sum(reasons.values()) and doc["stale"] == 0
    assert [f["kind"] for f in doc["faults"]] == ["drop_link", "drop_link", "inject"]
    assert doc["injector"]["bad_samples_sent"] > 100


def test_lockstep_kill_restart_and_pause_are_detected_and_the_agents_rejoin_and_reconverge(tmp_path):
    faults = [{"kind": "kill", "agent": 2, "start": 5.0, "restart_after": 1.0},
              {"kind": "pause", "agent": 3, "start": 12.0, "end": 13.0}]
    r, doc, got = _run(tmp_path, faults, "--duration", "25", "--timeout", "2")
    assert r.returncode == 0, r.stderr
    assert doc["failed"] == {} and doc["died"] == [] and doc["lost_by_fault"] == []
    kill, pause = doc["faults"]
    # docs/faults.md: lockstep holds the fleet so that kills and pauses happen at their
    # planned steps (kill at 5 s = step 500, pause at 12 s = step 1200), and the agent
    # rejoins at the step after the fault's end (600 -> 601, 1300 -> 1301)
    assert kill["enacted_step"] == 500 and pause["enacted_step"] == 1200, (kill, pause)
    assert "rejoined at step 601;" in kill["effect"] and "rejoined at step 1301;" in pause["effect"], (kill, pause)
    _assert_detection_times(kill, pause)
    assert kill["recovered_at"] is not None and pause["recovered_at"] is not None
    assert doc["agents"]["2"]["rejoins"] >= 1 and doc["agents"]["3"]["rejoins"] >= 1
    assert sum(a["absent_dead"] for a in doc["agents"].values()) > 0       # absent edges, counted
    # the restarted agent restored plant and observer from its checkpoint (written every 25
    # steps: the last one at most 25 steps before the kill) and predicted them to step 601
    m = re.search(r"rejoins at step (\d+): plant and observer from the checkpoint of step (\d+)",
                  _log(tmp_path, "agent-2-restart1"))
    assert m and int(m.group(1)) == 601 and 475 <= int(m.group(2)) <= 500, _log(tmp_path, "agent-2-restart1")
    # docs/faults.md: reconverged. What a fault leaves is a new error: the restarted agent's
    # plant carried from a checkpoint up to 25 steps old with u held, the paused agent's plant
    # run 1 s with u held (agent 3's plant is unstable). It decays at the design's rate (1.0
    # /s): the last 10 % (22.5-25 s) is far below the level just after the pause (13-15 s):
    # measured 7.5e-5 (agents 1, 2) and 2.5e-4 .. 4e-4 (agent 3, whose outage varies with
    # which steps its neighbours saw it dead); bound 1e-2, a hundredfold decay. The fault-free
    # run is no reference at this rate: it is ~1e-9 by then, the faults' own transients are not.
    K = doc["steps"]
    for aid, a in doc["agents"].items():
        e = np.abs(got[f"e_{aid}"])
        peak = float(np.nanmax(e[1300:1500]))
        print(f"agent {aid}: tail {a['max_abs_e_tail']:.3g}, {a['max_abs_e_tail'] / peak:.3g} of the level after the pause")
        assert a["max_abs_e_tail"] <= 1e-2 * peak and K == 2500, (aid, a["max_abs_e_tail"], peak)
    th = doc["theory"]
    assert th["predicted_converges"] and th["measured_converges"] and th["agree"]


def test_lockstep_follower_cut_off_for_good_is_predicted_and_seen_not_to_converge(tmp_path):
    # agent 3 hears only agent 2 on Example 1: dropping 2 -> 3 for good breaks the
    # frequently-connected condition; the run must say so and nothing crash. At 3 s, while
    # the errors are O(1) (the design decays at 1.0 /s: by 20 s they are ~1e-8)
    faults = [{"kind": "drop_link", "from": 2, "to": 3, "start": 3.0}]
    r, doc, got = _run(tmp_path, faults, "--duration", "80")
    assert r.returncode == 0, r.stderr
    th = doc["theory"]
    assert th["predicted_converges"] is False and not th["certificate"]["asymptotic_signal_has_spanning_tree"]
    assert th["measured_converges"] is False and th["agree"] is True
    assert not th["per_agent"]["3"]["converging"]
    assert "does not converge" in subprocess.run(
        [sys.executable, "-c", "import json,sys; from coordinator.runtime.results import summary_table; "
         "print(summary_table(json.load(sys.stdin)))"], input=r.stdout, cwd=ROOT, capture_output=True,
        text=True, timeout=30).stdout


@pytest.mark.slow
def test_realtime_fault_of_every_kind_survived_counted_detected_and_reconverged(tmp_path):
    # agent 1 is killed (its plant is marginally stable: held u for the ~1.5 s outage keeps it
    # bounded; agent 2's unstable plant would need a longer run to reconverge)
    faults = [{"kind": "kill", "agent": 1, "start": 2.0, "restart_after": 1.0},
              {"kind": "pause", "agent": 3, "start": 5.0, "end": 6.0},
              {"kind": "inject", "agent": 2, "start": 1.0, "end": 9.0, "rate": 200, "payloads": ALL_BAD},
              {"kind": "drop_link", "from": 2, "to": 1, "start": 7.0, "end": 8.0}]
    r, doc, got = _run(tmp_path, faults, "--run-mode", "realtime", "--duration", "25")
    assert r.returncode == 0, r.stderr
    assert doc["failed"] == {} and doc["died"] == []
    kill, pause, inject, drop = doc["faults"]
    # realtime: the injector acts once the run's clock (epoch) reaches the planned step
    for f, k in ((kill, 200), (pause, 500), (inject, 100)):
        assert f["enacted_step"] is not None and f["enacted_step"] >= k, (f, _log(tmp_path, "coordinator"))
    _assert_detection_times(kill, pause)
    assert kill["recovered_at"] is not None and pause["recovered_at"] is not None
    reasons = _reasons(doc)
    for reason in ("decode", "version", "dims", "nonfinite", "sender"):
        assert reasons.get(reason, 0) > 0, reasons
    assert reasons.get("old_step", 0) + reasons.get("duplicate", 0) > 0, reasons   # replays dropped
    assert sum(a["absent_dead"] for a in doc["agents"].values()) > 0
    # Reconverging, not "back at the fault-free level": realtime is not deterministic, and
    # on this loaded machine the last 2.5 s were measured at 1.1-1.9x the fault-free level
    # (simulation: 1.7e-3 / 7.2e-3 / 1.3e-2) with ~100 overruns, 2-3.4x with ~1,000 and up
    # to 33x once. What holds in every run: the last 2.5 s are well below the level just
    # after the faults (10-15 s); the fault-free ratio is 0.009-0.07, with faults measured
    # 0.02-0.06, so 0.2 leaves a margin of 3 and still fails a fleet that stopped converging.
    for aid in ("1", "2", "3"):
        e = np.abs(got[f"e_{aid}"])
        peak, tail = np.nanmax(e[1000:1500]), np.nanmax(e[-250:])
        assert tail <= 0.2 * peak, (aid, tail, peak)
    assert doc["theory"]["agree"] is True
