"""Fault plans: parsing, the experienced switching signal, and the theory check (the
certificate of the signal a plan leaves) against simulation."""
import pytest

from scenario_util import example_path
from shared.design import design_fleet
from shared.errors import ScenarioError
from shared.faults import parse_faults, removed_edges
from shared.scenario import load_scenario

from coordinator.analysis.certify import experienced_certificate
from coordinator.analysis.simulate import simulate


@pytest.fixture(scope="module")
def fd():
    return design_fleet(load_scenario(example_path(1)))


def _check(fd, plan_doc):
    plan = parse_faults(plan_doc, fd.scenario.agent_ids, fd.scenario.dt)
    cert = experienced_certificate(fd, plan, 20000)
    run = simulate(fd, faults=plan, keep_states=False)
    return cert, run.max_abs_e_over(180.0)


@pytest.mark.parametrize("plan_doc", [
    [{"kind": "drop_link", "from": 2, "to": 1, "start": 30.0, "end": 60.0}],            # temporary
    [{"kind": "drop_link", "from": 0, "to": 1, "start": 10.0, "end": 15.0, "every": 20.0}],  # periodic, keeps the condition
    [{"kind": "pause", "agent": 2, "start": 40.0, "end": 45.0}],
])
def test_drops_that_keep_the_frequently_connected_condition_converge(fd, plan_doc):
    cert, tail = _check(fd, plan_doc)
    assert cert["converges"] and cert["exact"]
    assert tail < 1e-10


@pytest.mark.parametrize("plan_doc", [
    # at 3 s, while the errors are O(1): the executed design decays at 1.0 /s, so by 30 s it
    # is at rounding (3e-13) and a drop for good then leaves nothing to see
    [{"kind": "drop_link", "from": 2, "to": 3, "start": 3.0}],       # agent 3 hears only agent 2: cut off for good
    [{"kind": "drop_link", "from": 0, "to": 1, "start": 3.0}],       # the leader's only listener goes deaf
])
def test_drops_that_break_it_are_predicted_and_seen_not_to_converge(fd, plan_doc):
    cert, tail = _check(fd, plan_doc)
    assert not cert["converges"]
    assert not cert["asymptotic_signal_has_spanning_tree"]
    assert tail > 1e-6


def test_removed_edges_of_each_kind():
    plan = parse_faults([
        {"kind": "drop_link", "from": 2, "to": 1, "start_step": 5, "end_step": 7},
        {"kind": "kill", "agent": 3, "start_step": 6, "restart_after": 0.05},
        {"kind": "partition", "hosts": [[0, 1], [2, 3]], "start_step": 100, "end_step": 101},
    ], [1, 2, 3], 0.01)
    assert removed_edges(plan, 4) == set()
    assert removed_edges(plan, 5) == {(2, 1)}
    assert removed_edges(plan, 6) == {(2, 1), (3, "*")}
    assert removed_edges(plan, 11) == set()                     # restarted after 5 steps
    assert (0, 2) in removed_edges(plan, 100) and (3, 1) in removed_edges(plan, 100)


@pytest.mark.parametrize("doc,msg", [
    ({"kind": "explode", "start": 1.0}, "kind = 'explode'"),
    ({"kind": "drop_link", "from": 9, "to": 1, "start": 1.0}, "from = 9"),
    ({"kind": "drop_link", "from": 2, "to": 1}, "missing start"),
    ({"kind": "drop_link", "from": 2, "to": 1, "start": 5.0, "end": 4.0}, "must come after start"),
    ({"kind": "inject", "agent": 1, "start": 1.0, "payloads": ["poison"]}, "unknown payload kind"),
    ({"kind": "partition", "hosts": [[0, 1], [1, 2]], "start": 1.0}, "appears in two groups"),
])
def test_bad_fault_plans_are_refused_with_a_clear_message(doc, msg):
    with pytest.raises(ScenarioError, match=msg.replace("(", r"\(")):
        parse_faults([doc], [1, 2, 3], 0.01)
