"""Non-periodic switching in the Zenoh runtime: a lockstep run of a random signal equals
the simulation bit for bit and writes the signal it experienced, which replays to the same
run; live switching (`cornet switch` / puts on cornet/<fleet>/switch) in lockstep and in
realtime defers early commands to the dwell time, refuses unknown graphs and announces
every switch ahead (no late switch), and a live lockstep run equals the simulation of the
signal it recorded."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zenoh

from coordinator.analysis.simulate import simulate
from coordinator.runtime.switch_cmd import send_switches
from shared.design import design_fleet, design_for_replay
from shared.keys import FleetKeys
from shared.scenario import load_scenario
from shared.trace import format_trace
from tests.exact import assert_run_equals_simulation
from tests.scenario_util import example_doc, write
from tests.zenoh_util import listening_peer

ROOT = Path(__file__).resolve().parents[1]


def _scenario(tmp_path, switching: dict, duration: float) -> Path:
    d = example_doc(1)
    d["switching"] = switching
    d["time"]["duration"] = duration
    return write(tmp_path, d)


def _assert_equal_to(sim, npz: Path, ids):
    assert_run_equals_simulation(np.load(npz), sim, ids)    # exact: the same arithmetic in the same order


def _run(*args, timeout=150, **kw):
    return subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _finish(proc, timeout=150):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"cornet run did not finish in {timeout} s\n{err[-2000:]}")
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out)


def test_lockstep_random_run_equals_simulation_and_its_trace_replays_it(tmp_path):
    sw = {"kind": "random", "graphs": ["g1", "g2", "g3", "g0"], "dwell": [0.5, 1.5], "seed": 11}
    path = _scenario(tmp_path, sw, 8.0)
    out = tmp_path / "out"
    doc = _finish(_run(path, "--json", "--out", out))
    sc = load_scenario(path)
    fd = design_fleet(sc)
    sim = simulate(fd)
    _assert_equal_to(sim, out / "trajectories.npz", sc.agent_ids)
    # the run wrote exactly the signal simulate generated from the same seed
    assert (out / "switching.csv").read_text() == format_trace(fd.schedule.switch_steps(800), sc.dt)
    assert len(doc["switching"]["switches"]) > 4
    # ... and replaying it reproduces the run
    replay = simulate(design_for_replay(sc, sc.with_overrides(switching=_trace_of(out / "switching.csv", sc))))
    _assert_equal_to(replay, out / "trajectories.npz", sc.agent_ids)
    assert doc["certificate"]["agree"] is not False


def _trace_of(csv: Path, sc):
    from shared.scenario import Switching
    from shared.trace import read_trace
    return Switching(kind="trace", trace=read_trace(csv, sc.graphs), file=str(csv))


def _live_run(tmp_path, mode: str, duration: float, dwell_min: float):
    path = _scenario(tmp_path, {"kind": "live", "initial": "g1", "dwell_min": dwell_min}, duration)
    conf, ep = listening_peer()
    fleet = "live" + os.urandom(4).hex()
    out = tmp_path / "out"
    with zenoh.open(conf) as s:
        proc = _run(path, "--run-mode", mode, "--fleet", fleet, "--connect", ep, "--json", "--out", out)
        try:
            keys = FleetKeys(fleet)
            # back to back: g3 reaches the coordinator long before g2's dwell has passed
            # then an unknown graph, an empty name and one with a NUL: refused, and answered
            decisions = send_switches(s, keys, ["g2", "g3", "gX", "", "g\x001"], 60.0)
        finally:
            doc = _finish(proc)
    return path, out, doc, decisions


def _check_live(decisions, doc, out, dwell_steps: int):
    g2, g3, gx, empty, nul = decisions
    assert all(decisions), decisions                     # every command answered
    for d in (empty, nul):                               # refused with the reason, not dropped
        assert not d["accepted"] and "names no graph" in d["message"], d
    assert g2["accepted"] and g2["step"] >= dwell_steps  # never sooner than dwell_min after the start
    # g3 came right after g2: deferred to exactly g2's dwell time
    assert g3["accepted"] and g3["deferred"] and g3["step"] == g2["step"] + dwell_steps
    assert not gx["accepted"] and "unknown graph 'gX'" in gx["message"]
    assert doc["late_switches"] == 0                     # announced ahead: the barrier held
    assert doc["switching"]["refused"] == 3
    # strict JSON (no NaN / Infinity), as every document cornet writes
    json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    rows = (out / "switching.csv").read_text().splitlines()
    assert rows == ["time,graph", "0.0,g1", f"{g2['step'] / 100:.1f},g2", f"{g3['step'] / 100:.1f},g3"], rows


def test_live_switching_in_lockstep_defers_refuses_and_equals_the_simulation_of_its_trace(tmp_path):
    path, out, doc, dec = _live_run(tmp_path, "lockstep", 40.0, 2.0)
    _check_live(dec, doc, out, 200)
    sc = load_scenario(path)
    sim = simulate(design_for_replay(sc, sc.with_overrides(switching=_trace_of(out / "switching.csv", sc))))
    _assert_equal_to(sim, out / "trajectories.npz", sc.agent_ids)


def test_live_switching_in_realtime_defers_refuses_and_announces_ahead(tmp_path):
    _, out, doc, dec = _live_run(tmp_path, "realtime", 7.0, 2.0)
    _check_live(dec, doc, out, 200)


def test_cornet_switch_without_a_coordinator_says_so_and_exits_1():
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "switch", "g2", "--fleet", "nobody" + os.urandom(3).hex(),
                        "--no-multicast-scouting", "--timeout", "0.5"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and "no coordinator answered on cornet/nobody" in r.stderr, r.stderr


def test_a_switch_a_stalled_realtime_coordinator_passed_comes_into_force_later_for_all_and_is_reported(tmp_path):
    """The coordinator paused (SIGSTOP) from 10 s to 14 s of a realtime run: the switch to g3
    planned at 12 s is announced when it is back, for one step ahead of the clock and for
    every agent alike (coordinator/runtime/announce.py until(floor)), and switching.csv says that step.
    Checked against what the agents did, step by step: every telemetry row an agent flagged
    exact (tests/test_runtime_realtime.py) is the lockstep computation under the signal of
    switching.csv; under the planned signal, the steps from 12 s to the real switch are not.
    Zenoh's default lease (10 s) outlasts the pause: the links stay up (a pause past the lease
    is docs/faults.md, Known problems)."""
    from shared.toml_out import dumps
    from test_runtime_realtime import replay_steps
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": [{"kind": "pause", "node": "coordinator", "start": 10.0, "end": 14.0}]}))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml", "--run-mode",
                        "realtime", "--duration", "17", "--faults", str(plan), "--json", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    moved = dict(doc["switching"]["moved"])
    assert 1200 in moved and moved[1200] >= 1400, doc["switching"]
    J = moved[1200]
    rows = [row.split(",") for row in (out / "switching.csv").read_text().splitlines()[1:]]
    assert [(round(float(t) * 100), g) for t, g in rows] == [(0, "g1"), (600, "g2"), (J, "g3")], rows
    got = np.load(out / "trajectories.npz")
    sc = load_scenario(ROOT / "scenarios/paper-example-1.toml").with_overrides(duration=17.0)
    lived = replay_steps(design_for_replay(sc, sc.with_overrides(switching=_trace_of(out / "switching.csv", sc))), got)
    planned = replay_steps(design_fleet(sc), got)
    for aid in sc.agent_ids:
        checked, exact, wrong = lived[aid]
        assert wrong == [], (aid, exact, wrong[:5])
        assert exact >= 0.25 * doc["steps"], (aid, checked, exact)
    # agent 2 hears agent 1 in g3 only: under the planned signal its flagged steps in
    # [1200, J) are replayed with the wrong neighbours
    wrong2 = planned[2][2]
    assert wrong2 and all(1200 < k <= J for k in wrong2), wrong2[:5]
