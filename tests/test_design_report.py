"""`cornet design --json`, the automatic choice of design, and robustness of the scenario
parser to arbitrary edits (property-based)."""
import copy
import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenario_util import example_doc, example_path, modified
from shared.design import choose_design, design_fleet
from shared.errors import ScenarioError
from shared.scenario import load_scenario, parse_scenario
from test_design_bad_input import cornet


def test_design_json_document():
    rc, out, err = cornet("design", example_path(1), "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["design"] == "unified" and doc["eps"] == 0.2 and doc["theta"] == 0.1
    sc = load_scenario(example_path(1))
    for a in sc.agents:
        d = doc["agents"][str(a.id)]
        n_x2 = a.q + 2                           # xbar_i2 = [w_i; x0], nothing removed
        assert np.shape(d["F"]) == (a.m, a.n)
        assert np.shape(d["Pi"]) == (a.n, n_x2) and np.shape(d["Gamma"]) == (a.m, n_x2)
        assert np.shape(d["W"]) == (a.n + n_x2, a.n + a.q + 2)
    assert doc["graphs"]["g0"] == {"spanning_tree": False, "min_re_eig_L": 0.0}
    assert doc["graphs"]["g1"]["spanning_tree"] and abs(doc["graphs"]["g1"]["min_re_eig_L"] - (3 - 5 ** 0.5) / 2) < 1e-12
    names = [c["name"] for c in doc["checks"]]
    assert "theta below its bound" in names and any("stabilisable" in n for n in names)
    assert doc["dwell_time"]["kappa_star"] > 1e5 and doc["dwell_time"]["Tc_over_Td"] == 9.0


def test_design_readable_report():
    rc, out, err = cornet("design", example_path(2))
    assert rc == 0, err
    assert "design case1" in out and "Ka =" in out and "spanning tree from leader: no" in out


def test_auto_design_choice():
    def auto(d): d["design"] = "auto"
    sc1 = parse_scenario(modified(1, auto))
    assert choose_design(sc1)[0] == "unified"          # agent 2: (A, Cs) and (A, Cd) both unobservable
    sc2 = parse_scenario(modified(2, auto))
    assert choose_design(sc2)[0] == "case1"
    def case2_only(d):                                  # agent 1 of Example 3 loses its full local output
        auto(d)
        d["agent"][1]["Cs"] = [[0, 1]]
        del d["agent"][1]["F"]
    d3 = modified(3, case2_only)
    design, reason = choose_design(parse_scenario(d3))
    assert design == "case2" and "Case II" in reason


def _leaves(doc, path=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _leaves(v, path + (i,))
    else:
        yield path


LEAVES = [p for n in (1, 2, 3) for p in _leaves(example_doc(n))]
junk = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 6, 10 ** 6), st.floats(allow_nan=True),
                 st.text(max_size=5), st.lists(st.integers(-3, 3), max_size=4),
                 st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3), max_size=3),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([1, 2, 3]), picks=st.lists(st.tuples(st.integers(0, 10 ** 6), junk, st.booleans()),
                                                      min_size=1, max_size=3))
def test_any_edit_of_a_scenario_gives_a_scenario_error_or_a_design(n, picks):
    """Replace or delete random leaves of a shipped scenario: loading and designing either
    succeed or raise ScenarioError (the CLI's exit 2) - never another exception."""
    doc = copy.deepcopy(example_doc(n))
    leaves = list(_leaves(doc))
    for idx, value, delete in picks:
        path = leaves[idx % len(leaves)]
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            if delete and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue
    try:
        design_fleet(parse_scenario(doc))
    except ScenarioError:
        pass


NUMERIC_LEAVES = {n: [p for p in _leaves(example_doc(n))
                      if isinstance(p[-1], int) or p[-1] in ("eps", "theta", "dt", "duration")] for n in (1, 2, 3)}
numbers = st.one_of(st.sampled_from([0, 1, -1, 0.5, 3, 1e6, -1e6, 1e-9]), st.floats(-5, 5))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([1, 2, 3]), picks=st.lists(st.tuples(st.integers(0, 10 ** 6), numbers), min_size=1, max_size=3))
def test_any_numeric_edit_designs_or_gives_a_scenario_error(n, picks):
    """Numbers that parse but stress the numerics (singular or marginal systems, huge
    entries): the design succeeds or raises ScenarioError, never a scipy exception."""
    doc = copy.deepcopy(example_doc(n))
    leaves = NUMERIC_LEAVES[n]
    for idx, value in picks:
        path = leaves[idx % len(leaves)]
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        if isinstance(parent[path[-1]], (int, float)) and not isinstance(parent[path[-1]], bool):
            parent[path[-1]] = value
    try:
        with np.errstate(all="ignore"):
            design_fleet(parse_scenario(doc))
    except ScenarioError:
        pass
