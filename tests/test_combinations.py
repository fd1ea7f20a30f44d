"""Every capability together: `cornet run` over a pairwise covering of {plain, --secure} x
{one process per agent, hosts of 2, routed over 2 routers} x {the model in the agent, plant
processes, a MODULE:FACTORY adapter per agent} x {no faults, a link drop, an agent killed and
restarted, a leader outage} x {periodic, random, live switching}: every pair of values of two
factors is run at least once (where the pair exists; `supported` says which do not, and
README lists them). Each lockstep run equals `cornet simulate --agent-path` of the same files
exactly (live: the simulation of the signal the run recorded). The one exception is stated:
an agent's own outage (killed, restarted from its checkpoint) is not simulated
(shared/faults.py simulated_effect), so that run equals the simulation up to the kill and then
regulates on its own. Realtime: one more run (hosts with plant processes, a link drop, random switching) for completeness and convergence."""
from __future__ import annotations

import itertools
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
from shared.faults import parse_faults
from shared.keys import FleetKeys
from shared.scenario import Switching, load_scenario
from shared.trace import read_trace
from tests.exact import assert_run_equals_simulation
from tests.scenario_util import example_doc, write
from tests.zenoh_util import listening_peer

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")])}

FACTORS = {
    "security": ("plain", "secure"),
    "processes": ("agent", "hosts", "routed"),
    "plant": ("model", "process", "adapter"),
    "faults": ("none", "drop", "kill", "leader"),
    "switching": ("periodic", "random", "live"),
}
DURATION = 4.0
KILL_AT = 1.5


def supported(c: dict) -> bool:
    """The combinations `cornet run` takes: all of them (a secure fleet's policy has a role for
    hosts, plant processes, routers and the live-switch operator, docs/security.md)."""
    return True


def pairwise(factors: dict, ok) -> list[dict]:
    """A small set of combinations (greedy) in which every pair of values of two factors that
    occurs in some supported combination occurs at least once."""
    names = list(factors)
    combos = [dict(zip(names, v)) for v in itertools.product(*factors.values())]
    combos = [c for c in combos if ok(c)]

    def pairs(c):
        return {((a, c[a]), (b, c[b])) for a, b in itertools.combinations(names, 2)}
    todo = set().union(*(pairs(c) for c in combos))
    chosen = []
    while todo:
        best = max(combos, key=lambda c: len(pairs(c) & todo))
        chosen.append(best)
        todo -= pairs(best)
    return chosen


ROWS = pairwise(FACTORS, supported)


def test_the_covering_covers_every_supported_pair():
    names = list(FACTORS)
    every = [dict(zip(names, v)) for v in itertools.product(*FACTORS.values()) if supported(dict(zip(names, v)))]
    for a, b in itertools.combinations(names, 2):
        need = {(c[a], c[b]) for c in every}
        have = {(c[a], c[b]) for c in ROWS}
        assert need <= have, (a, b, need - have)
    assert len(ROWS) <= 16


def _scenario(tmp_path: Path, c: dict, duration: float = DURATION) -> Path:
    d = example_doc(1)
    d["time"]["duration"] = duration
    if c["switching"] == "random":
        d["switching"] = {"kind": "random", "graphs": ["g1", "g2", "g3", "g0"], "dwell": [0.3, 0.9], "seed": 5}
    elif c["switching"] == "live":
        d["switching"] = {"kind": "live", "initial": "g1", "dwell_min": 0.5}
    else:       # the paper's sequence, shortened so that a 4 s run sees every graph
        d["switching"] = {"period": 3.5, "sequence": [["g1", 1.0], ["g2", 1.0], ["g0", 0.5], ["g3", 1.0]]}
    if c["plant"] == "adapter":
        for a in d["agent"]:
            a.setdefault("plant", {})["adapter"] = "plant_adapters_for_tests:exact"
    return write(tmp_path, d)


FAULT_TABLES = {
    "none": [],
    "drop": [{"kind": "drop_link", "from": 0, "to": 1, "start": 1.0, "end": 2.5}],
    # agent 1: with hosts of 2 (and routed) its process holds agent 2 as well, so both go down
    # and come back (tests/test_hosts_routed.py tests a host's restart on its own too)
    "kill": [{"kind": "kill", "node": "agent/1", "start": KILL_AT, "restart_after": 0.5}],
    "leader": [{"kind": "kill", "node": "leader", "start": KILL_AT, "restart_after": 0.5}],
}


def _argv(c: dict, path: Path, out: Path, plan: Path | None) -> list[str]:
    a = [sys.executable, "-m", "coordinator.cli", "run", str(path), "--json", "--out", str(out), "--lease", "1000"]
    a += ["--secure"] if c["security"] == "secure" else []
    a += {"agent": [], "hosts": ["--agents-per-process", "2"],
          "routed": ["--agents-per-process", "2", "--topology", "routed", "--hosts", "2"]}[c["processes"]]
    a += ["--plants", "process"] if c["plant"] == "process" else []
    a += ["--faults", str(plan)] if plan is not None else []
    return a


def _secure_switch(out: Path, fleet: str, graph: str) -> dict | None:
    """`cornet switch GRAPH` as the secure fleet's operator, once the run has written its config."""
    import time
    conf = out / "zenoh" / "host-operator.json5"
    deadline = time.monotonic() + 60
    while not conf.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "switch", graph, "--fleet", fleet, "-c", str(conf),
                        "--json", "--timeout", "60"], cwd=ROOT, env=ENV, text=True, capture_output=True, timeout=90)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def _label(c: dict) -> str:
    return "-".join(c.values())


@pytest.mark.parametrize("c", ROWS, ids=[_label(c) for c in ROWS])
def test_lockstep_combination_equals_the_simulation(tmp_path, c):
    path = _scenario(tmp_path, c)
    out = tmp_path / "out"
    plan = None
    if FAULT_TABLES[c["faults"]]:
        from shared.toml_out import dumps
        plan = tmp_path / "faults.toml"
        plan.write_text(dumps({"fault": FAULT_TABLES[c["faults"]]}))
    argv = _argv(c, path, out, plan)
    if c["switching"] == "live" and c["security"] == "secure":
        # the operator is a member of the policy (host/operator: may put on the switch key) and
        # runs `cornet switch` with the config the run wrote for it
        fleet = "combo" + os.urandom(4).hex()
        proc = subprocess.Popen(argv + ["--fleet", fleet, "--member", "host/operator"], cwd=ROOT, env=ENV, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            decisions = [_secure_switch(out, fleet, g) for g in ("g2", "g3")]
        finally:
            stdout, stderr = proc.communicate(timeout=180)
        assert all(d and d["accepted"] for d in decisions), (decisions, stderr[-2000:])
    elif c["switching"] == "live":
        conf, ep = listening_peer()
        fleet = "combo" + os.urandom(4).hex()
        with zenoh.open(conf) as s:
            proc = subprocess.Popen(argv + ["--fleet", fleet, "--connect", ep], cwd=ROOT, env=ENV, text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            try:
                decisions = send_switches(s, FleetKeys(fleet), ["g2", "g3"], 60.0)
            finally:
                stdout, stderr = proc.communicate(timeout=180)
        assert all(d and d["accepted"] for d in decisions), decisions
    else:
        proc = subprocess.run(argv, cwd=ROOT, env=ENV, text=True, capture_output=True, timeout=180)
        stdout, stderr = proc.stdout, proc.stderr
    assert proc.returncode == 0, stderr[-3000:]
    doc = json.loads(stdout)
    assert doc["died"] == [] and doc["failed"] == {} and doc["unreachable"] == {}, doc
    sc = load_scenario(path)
    faults = parse_faults(FAULT_TABLES[c["faults"]], sc.agent_ids, sc.dt) if plan is not None else None
    if c["switching"] == "live":
        trace = Switching(kind="trace", trace=read_trace(out / "switching.csv", sc.graphs), file=str(out / "switching.csv"))
        fd = design_for_replay(sc, sc.with_overrides(switching=trace))
    else:
        fd = design_fleet(sc)
    sim = simulate(fd, faults=faults)
    got = np.load(out / "trajectories.npz")
    if c["faults"] != "kill":
        assert_run_equals_simulation(got, sim, sc.agent_ids)
        return
    # an agent's own outage is not simulated: equal up to the kill, then complete and finite.
    # SIGKILL loses the telemetry batch the killed process had not sent yet (the steps since
    # its last send, fewer than one checkpoint interval): those steps are absent, not wrong
    k = int(round(KILL_AT / sc.dt))
    for i in sc.agent_ids:
        for q in ("e", "x", "u", "z"):
            run, ref = got[f"{q}_{i}"][:k], getattr(sim, q)[i][:k]
            lost = np.flatnonzero(np.isnan(run).any(axis=-1) if run.ndim > 1 else np.isnan(run))
            assert len(lost) <= 30 and (lost >= k - 40).all(), f"agent {i}: {q} lost steps {lost.tolist()}"
            keep = np.setdiff1d(np.arange(k), lost)
            assert np.array_equal(run[keep], ref[keep]), f"agent {i}: {q} differs from the simulation before the kill"
        # back in the run: from the step it rejoins at (a restart takes longer in a secure
        # fleet: TLS and certificates) every step to the end is there and finite
        ok = np.isfinite(np.asarray(got[f"e_{i}"])[k:]).all(axis=-1)
        assert ok.any() and ok[int(np.argmax(ok)):].all(), f"agent {i}: steps missing or not finite after it rejoined"
        assert ok[-50:].all(), f"agent {i} did not run to the end"


# one realtime run, of the options the lockstep rows exercise least in realtime elsewhere
# (co-hosted agents with plant processes; the secure and plain realtime fleets have tests of their own)
REALTIME = [{"security": "plain", "processes": "hosts", "plant": "process", "faults": "drop", "switching": "random"}]
REALTIME_DURATION = 12.0     # Example 1 regulates within ~11 s (README: convergence time)
MAX_MISSING = 0.05           # of the steps, per agent (an idle machine misses ~0.2 %: tests/test_runtime_realtime.py)


@pytest.mark.parametrize("c", REALTIME, ids=[_label(c) for c in REALTIME])
def test_realtime_combination_completes_and_converges(tmp_path, c):
    path = _scenario(tmp_path, c, REALTIME_DURATION)
    out = tmp_path / "out"
    plan = None
    if FAULT_TABLES[c["faults"]]:
        from shared.toml_out import dumps
        plan = tmp_path / "faults.toml"
        plan.write_text(dumps({"fault": FAULT_TABLES[c["faults"]]}))
    r = subprocess.run(_argv(c, path, out, plan) + ["--run-mode", "realtime"], cwd=ROOT, env=ENV, text=True,
                       capture_output=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    assert doc["died"] == [] and doc["failed"] == {}
    got = np.load(out / "trajectories.npz")
    K = int(round(REALTIME_DURATION / 0.01))
    for i in load_scenario(path).agent_ids:
        e = np.abs(got[f"e_{i}"]).max(axis=-1)
        missing = int(np.isnan(e).sum())
        assert e.shape[0] == K and missing <= MAX_MISSING * K, f"agent {i}: {missing} of {K} steps missing"
        # regulating as the fleet does: the error of the last second far below the first second's
        head, tail = np.nanmax(e[:100]), np.nanmax(e[-100:])
        assert tail < 0.25 * head, f"agent {i}: |e| {head:.3g} in the first second, {tail:.3g} in the last"
