"""Faults injected into a live fleet (`cornet run --faults`), in lockstep and in realtime:
every process survives, bad samples are counted by reason and dropped, absent edges are
counted, dead and paused agents are detected by liveliness within the lease and rejoin,
and the measured convergence agrees with the certificate of the experienced signal.

The lease is 500 ms (`--lease 500`, Zenoh's transport/link/tx/lease) so that a paused
agent is lost in about half a second. Each run bounds its own time (subprocess timeout);
`cornet run` kills its children on every exit path."""
import json
import subprocess
import sys

import numpy as np

from scenario_util import ROOT, example_path
from shared.design import design_fleet
from shared.faults import parse_faults
from shared.scenario import load_scenario
from shared.toml_out import dumps
from coordinator.simulate import simulate

SCEN = str(example_path(1))
LEASE = 0.5


def _run(tmp_path, faults, *extra, timeout=150):
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": faults}))
    npz = tmp_path / "run.npz"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--faults", str(plan), "--json",
                        "--lease", "500", "--save", str(npz), *extra], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout)
    assert r.stdout, r.stderr
    return r, json.loads(r.stdout), np.load(npz)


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
    # bit-exact code path and the drop announced as an assignment: 1e-12 as in test_runtime_lockstep
    for i in sc.agent_ids:
        assert np.max(np.abs(got[f"e_{i}"] - sim.e[i])) <= 1e-12, i
    reasons = _reasons(doc)
    for reason in ("decode", "version", "dims", "nonfinite", "sender", "old_step"):
        assert reasons.get(reason, 0) > 0, reasons
    assert doc["invalid"] == sum(reasons.values()) and doc["stale"] == 0
    assert [f["kind"] for f in doc["faults"]] == ["drop_link", "drop_link", "inject"]
    assert doc["injector"]["bad_samples_sent"] > 100


def test_lockstep_kill_restart_and_pause_are_detected_and_the_agents_rejoin_and_reconverge(tmp_path):
    faults = [{"kind": "kill", "agent": 2, "start": 5.0, "restart_after": 1.0},
              {"kind": "pause", "agent": 3, "start": 12.0, "end": 13.0}]
    r, doc, got = _run(tmp_path, faults, "--duration", "60", "--timeout", "2")
    assert r.returncode == 0, r.stderr
    assert doc["failed"] == {} and doc["died"] == [] and doc["lost_by_fault"] == []
    kill, pause = doc["faults"]
    assert kill["detected_at"] is not None and kill["detected_at"] < LEASE      # socket closed: at once
    assert pause["detected_at"] is not None and pause["detected_at"] < LEASE + 0.3   # the lease
    assert kill["recovered_at"] is not None and pause["recovered_at"] is not None
    assert doc["agents"]["2"]["rejoins"] >= 1 and doc["agents"]["3"]["rejoins"] >= 1
    assert sum(a["absent_dead"] for a in doc["agents"].values()) > 0       # absent edges, counted
    # reconverged: the restarted observer starts afresh, 45 s later |e| is back near 0
    # (fault-free tail over the same window: ~1e-5 to 1e-4)
    for aid, a in doc["agents"].items():
        assert a["max_abs_e_tail"] < 1e-2, (aid, a["max_abs_e_tail"])
    th = doc["theory"]
    assert th["predicted_converges"] and th["measured_converges"] and th["agree"]


def test_lockstep_follower_cut_off_for_good_is_predicted_and_seen_not_to_converge(tmp_path):
    # agent 3 hears only agent 2 on Example 1: dropping 2 -> 3 for good breaks the
    # frequently-connected condition; the run must say so and nothing crash
    faults = [{"kind": "drop_link", "from": 2, "to": 3, "start": 20.0}]
    r, doc, got = _run(tmp_path, faults, "--duration", "80")
    assert r.returncode == 0, r.stderr
    th = doc["theory"]
    assert th["predicted_converges"] is False and not th["certificate"]["asymptotic_signal_has_spanning_tree"]
    assert th["measured_converges"] is False and th["agree"] is True
    assert not th["per_agent"]["3"]["converging"]
    assert "does not converge" in subprocess.run(
        [sys.executable, "-c", "import json,sys; from coordinator.results import summary_table; "
         "print(summary_table(json.load(sys.stdin)))"], input=r.stdout, cwd=ROOT, capture_output=True,
        text=True, timeout=30).stdout


def test_realtime_fault_of_every_kind_survived_counted_detected_and_reconverged(tmp_path):
    # agent 1 is killed (its plant is marginally stable: held u for the ~1.5 s outage keeps it
    # bounded; agent 2's unstable plant would need a longer run to reconverge)
    faults = [{"kind": "kill", "agent": 1, "start": 2.0, "restart_after": 1.0},
              {"kind": "pause", "agent": 3, "start": 5.0, "end": 6.0},
              {"kind": "inject", "agent": 2, "start": 1.0, "end": 9.0, "rate": 200, "payloads": ALL_BAD},
              {"kind": "drop_link", "from": 2, "to": 1, "start": 7.0, "end": 8.0}]
    r, doc, got = _run(tmp_path, faults, "--mode", "realtime", "--duration", "25")
    assert r.returncode == 0, r.stderr
    assert doc["failed"] == {} and doc["died"] == []
    kill, pause, inject, drop = doc["faults"]
    assert kill["detected_at"] < LEASE and pause["detected_at"] < LEASE + 0.3
    assert kill["recovered_at"] is not None and pause["recovered_at"] is not None
    reasons = _reasons(doc)
    for reason in ("decode", "version", "dims", "nonfinite", "sender"):
        assert reasons.get(reason, 0) > 0, reasons
    assert reasons.get("old_step", 0) + reasons.get("duplicate", 0) > 0, reasons   # replays dropped
    assert sum(a["absent_dead"] for a in doc["agents"].values()) > 0
    for aid in ("1", "2", "3"):
        e = np.abs(got[f"e_{aid}"])
        after = e[1000:]           # from 10 s, after every fault
        peak = np.nanmax(after[:500])
        # the fleet decays |e| ~10x per 10 s on this example: 15 s after the faults the
        # last 2.5 s must be well below the level just after them
        assert np.nanmax(e[-250:]) <= 0.2 * peak, (aid, np.nanmax(e[-250:]), peak)
    assert doc["theory"]["agree"] is True
