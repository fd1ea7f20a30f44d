"""Strict tables: every table of a scenario, a fault plan and a hosts file refuses a key it
does not know, naming the key and the table (docs/scenario.md). Parametrised over every
table; the key itself is drawn by hypothesis (any identifier the table does not know)."""
from __future__ import annotations

import copy

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coordinator.launch.configs_cmd import load_hosts
from scenario_util import ROOT, example_doc, write
from shared.errors import ScenarioError
from shared.faults import FAULT_KEYS, parse_faults
from shared.scenario import parse_scenario
from test_design_bad_input import cornet

GRAPHS = ["g1", "g2", "g3", "g0"]
SWITCHING = {
    "periodic": {"period": 20.0, "sequence": [["g1", 6.0], ["g2", 6.0], ["g3", 6.0], ["g0", 2.0]]},
    "random": {"kind": "random", "graphs": GRAPHS, "dwell": [1.0, 3.0], "seed": 4},
    "markov": {"kind": "markov", "graphs": GRAPHS, "dwell": [1.0, 2.0], "initial": "g2", "seed": 9,
               "P": [[0, 0.5, 0.5, 0], [0, 0, 0.5, 0.5], [0.5, 0, 0, 0.5], [1, 0, 0, 0]]},
    "live": {"kind": "live", "initial": "g3", "dwell_min": 0.5},
}

# table -> (how to reach it in the document, the table's name in the message)
SCENARIO_TABLES = {
    "top level": (lambda d: d, "top level"),
    "[observer]": (lambda d: d["observer"], "[observer]"),
    "[time]": (lambda d: d["time"], "[time]"),
    "[leader]": (lambda d: d["leader"], "[leader]"),
    "[[agent]] 2": (lambda d: d["agent"][1], "agent 2"),
    "[agent.plant]": (lambda d: d["agent"][0].setdefault("plant", {"noise_std": 0.0}), "agent 1: [agent.plant]"),
    "[plant]": (lambda d: d.setdefault("plant", {"noise_std": 0.0}), "[plant]"),
    "[[graph]] g1": (lambda d: d["graph"][0], "[[graph]] 'g1'"),
    "[[graph]] g0": (lambda d: d["graph"][3], "[[graph]] 'g0'"),
    **{f"[switching] {k}": ((lambda k: lambda d: d.__setitem__("switching", copy.deepcopy(SWITCHING[k]))
                             or d["switching"])(k), "[switching]") for k in SWITCHING},
}
FAULTS = {
    "drop_link": {"kind": "drop_link", "from": 0, "to": 1, "start": 1.0},
    "partition": {"kind": "partition", "hosts": [[0, 1], [2, 3]], "start": 1.0, "end": 2.0},
    "kill": {"kind": "kill", "agent": 2, "start": 1.0, "restart_after": 1.0},
    "pause": {"kind": "pause", "node": "agent/3", "start": 1.0, "end": 2.0},
    "inject": {"kind": "inject", "agent": 1, "start": 1.0, "end": 2.0, "payloads": ["nan"]},
}
HOSTS = ROOT / "deploy/secure/hosts.toml"
HOSTS_TABLES = {"top level": ("fleet = ", "top level"), "[hosts.A]": ('address = "192.0.2.1"', "[hosts.A]"),
                "[processes] agent/1": ('"agent/1" = { host = "B"', "[processes] 'agent/1'")}

keys = st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True)
quick = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def test_every_kind_of_fault_has_its_keys_listed():
    assert set(FAULTS) == set(FAULT_KEYS)
    assert parse_faults(list(FAULTS.values()), [1, 2, 3], 0.01)      # the plan itself is valid


@pytest.mark.parametrize("table", sorted(SCENARIO_TABLES))
@quick
@given(key=keys)
def test_a_scenario_table_refuses_a_key_it_does_not_know(table, key):
    reach, name = SCENARIO_TABLES[table]
    doc = example_doc(1)
    t = reach(doc)
    parse_scenario(copy.deepcopy(doc))                   # valid without the key
    if key in t:
        return                                          # a key the table knows
    t[key] = 5
    try:
        parse_scenario(doc)
    except ScenarioError as exc:
        msg = str(exc)
        assert f"{name}: unknown key(s) [{key!r}]" in msg and "known keys are" in msg, msg
    else:
        # the only tables where an unknown key might pass would be ignored silently: none
        pytest.fail(f"{table}: key {key!r} accepted")


@pytest.mark.parametrize("kind", sorted(FAULTS))
@quick
@given(key=keys)
def test_a_fault_table_refuses_a_key_it_does_not_know(kind, key):
    f = dict(FAULTS[kind])
    if key in f or key in FAULT_KEYS[kind] or key in {"kind", "start", "end", "every"} or key.endswith("_step"):
        return
    f[key] = 1
    with pytest.raises(ScenarioError) as ei:
        parse_faults([f], [1, 2, 3], 0.01)
    assert f"fault 1: unknown key(s) [{key!r}] for kind = {kind!r}" in str(ei.value)


@pytest.mark.parametrize("table", sorted(HOSTS_TABLES))
@quick
@given(key=keys)
def test_a_hosts_table_refuses_a_key_it_does_not_know(table, key, tmp_path_factory):
    anchor, name = HOSTS_TABLES[table]
    if key in {"fleet", "pki_path", "hosts", "processes", "address", "host", "port"}:
        return
    text = HOSTS.read_text()
    if table == "top level":
        text = f"{key} = 1\n" + text
    elif table == "[hosts.A]":
        text = text.replace(anchor, f"{anchor}\n{key} = 1", 1)
    else:
        text = text.replace(anchor, f"{anchor}, {key} = 1", 1)
    p = tmp_path_factory.mktemp("hosts") / "hosts.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as ei:
        load_hosts(str(p))
    assert f"{name}: unknown key(s) [{key!r}]" in str(ei.value), str(ei.value)


def test_graph_with_an_unknown_key_exits_2_naming_it(tmp_path):
    """The issue's case: `weights = [...]` and `bogus_key = 5` in a [[graph]] were accepted and
    ignored; now `cornet design` exits 2 with one line naming the key, the graph and where
    weights go."""
    doc = example_doc(1)
    doc["graph"][2]["bogus_key"] = 5
    rc, out, err = cornet("design", write(tmp_path, doc))
    assert rc == 2 and "Traceback" not in err and err.count("\n") == 1, err
    assert "[[graph]] 'g3': unknown key(s) ['bogus_key']" in err and "[parent, child, weight]" in err, err
    doc = example_doc(1)
    doc["graph"][0]["weights"] = [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(ScenarioError, match=r"\[\[graph\]\] 'g1': unknown key\(s\) \['weights'\]"):
        parse_scenario(doc)
