"""`cornet simulate` applies fault plans (issue 20): the scenario's [[fault]] tables and
--faults FILE, as the lockstep runtime enacts them; what it models only in part is named."""
import json
import subprocess
import sys

import pytest

from coordinator.analysis.simulate import simulate
from scenario_util import ROOT, example_path, modified, write
from shared.design import design_fleet
from shared.faults import parse_faults, simulated_effect
from shared.scenario import parse_scenario
from shared.toml_out import dumps

LEADER_TO_1 = {"kind": "drop_link", "from": 0, "to": 1, "start": 5.0, "end": 150.0}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def _tails(doc):
    return {a: m["max_abs_e_tail"] for a, m in doc["agents"].items()}


def test_a_scenarios_fault_tables_are_simulated_not_ignored(tmp_path):
    """The issue's case: Example 1 with the leader -> agent 1 link dropped from 5 s on. It
    simulated to |e| ~1e-6 with the plan ignored; now the tails are those of the plan's
    simulation through the API (and of `cornet run`, next test), far above the fault-free."""
    path = write(tmp_path, modified(1, lambda d: d.__setitem__("fault", [LEADER_TO_1])))
    r = _cli("simulate", path, "--duration", "30", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["path"] == "agent" and doc["faults"]["not_exact"] == [] and doc["faults"]["plan"][0]["exact"]
    sc = parse_scenario(modified(1, lambda d: d["time"].__setitem__("duration", 30.0)))
    fd = design_fleet(sc)
    api = simulate(fd, faults=parse_faults([LEADER_TO_1], sc.agent_ids, sc.dt))
    assert _tails(doc) == {i: m["max_abs_e_tail"] for i, m in api.metrics().items()}
    free = simulate(fd, keep_states=False)
    assert doc["agents"]["1"]["max_abs_e_tail"] > 1e3 * free.metrics()["1"]["max_abs_e_tail"]


def test_cornet_simulate_and_cornet_run_of_the_same_fault_file_agree_exactly(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(dumps({"fault": [LEADER_TO_1, {"kind": "drop_link", "from": 2, "to": 3, "start": 8.0,
                                                    "end": 12.0}]}))
    sim = _cli("simulate", example_path(1), "--duration", "20", "--faults", plan, "--json")
    run = _cli("run", example_path(1), "--duration", "20", "--faults", plan, "--json")
    assert sim.returncode == 0 and run.returncode == 0, sim.stderr + run.stderr
    assert _tails(json.loads(sim.stdout)) == _tails(json.loads(run.stdout))


def test_an_agent_kill_is_simulated_by_its_edges_and_what_is_not_simulated_is_said(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(dumps({"fault": [{"kind": "kill", "agent": 2, "start": 5.0, "restart_after": 1.0},
                                     {"kind": "pause", "node": "leader", "start": 3.0, "end": 4.0}]}))
    r = _cli("simulate", example_path(1), "--duration", "10", "--faults", plan, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    kill, pause = doc["faults"]["plan"]
    assert not kill["exact"] and pause["exact"], doc["faults"]
    assert len(doc["faults"]["not_exact"]) == 1 and "kill agent 2" in doc["faults"]["not_exact"][0]
    assert "fault 1 (kill agent 2" in r.stderr and "is not simulated" in r.stderr, r.stderr


def test_a_bad_fault_file_is_one_message_and_exit_2(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(dumps({"fault": [{"kind": "drop_link", "from": 9, "to": 1, "start": 1.0}]}))
    r = _cli("simulate", example_path(1), "--faults", plan)
    assert r.returncode == 2 and "from = 9" in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("doc,exact", [
    ({"kind": "drop_link", "from": 2, "to": 1, "start": 1.0}, True),
    ({"kind": "partition", "hosts": [[0, 1], [2, 3]], "start": 1.0, "end": 2.0}, True),
    ({"kind": "inject", "agent": 1, "start": 1.0, "payloads": ["nan"]}, True),
    ({"kind": "kill", "node": "leader", "start": 1.0, "restart_after": 1.0}, True),
    ({"kind": "kill", "node": "coordinator", "start": 1.0, "restart_after": 1.0}, True),
    ({"kind": "pause", "agent": 3, "start": 1.0, "end": 2.0}, False),
    ({"kind": "kill", "agent": 3, "start": 1.0, "restart_after": 1.0}, False),
])
def test_simulated_effect_of_each_kind(doc, exact):
    f = parse_faults([doc], [1, 2, 3], 0.01).faults[0]
    got, what = simulated_effect(f)
    assert got is exact and what, (doc, what)
