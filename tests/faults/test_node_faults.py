"""Faults of the leader and the coordinator, without processes: a plan names any node, the
leader's state at any step is exact from its model, a leader outage is the edges from node 0
removed (theory check and simulation), a coordinator outage removes nothing."""
import numpy as np
import pytest

from scenario_util import example_path
from shared.design import design_fleet
from shared.errors import ScenarioError
from shared.exosystem import LeaderTrajectory, leader_state
from shared.faults import announced_cuts, parse_faults, removed_edges
from shared.scenario import load_scenario
from agent.plant import LeaderStep

from coordinator.analysis.certify import experienced_certificate
from coordinator.analysis.simulate import simulate


@pytest.fixture(scope="module")
def fd():
    return design_fleet(load_scenario(example_path(1)).with_overrides(duration=60.0))


def test_a_plan_names_the_leader_the_coordinator_or_an_agent_and_agent_stays_a_shorthand():
    plan = parse_faults([{"kind": "kill", "node": "leader", "start": 1.0, "restart_after": 0.5},
                         {"kind": "pause", "node": "coordinator", "start": 2.0, "end": 3.0},
                         {"kind": "kill", "node": "agent/2", "start": 4.0},
                         {"kind": "pause", "agent": 3, "start": 5.0, "end": 6.0},
                         {"kind": "inject", "node": "leader", "start": 1.0, "end": 2.0}], [1, 2, 3], 0.01)
    assert [(f.node, f.agent) for f in plan.faults] == [("leader", 0), ("coordinator", None), ("agent/2", 2),
                                                       ("agent/3", 3), ("leader", 0)]
    assert plan.faults[0].end == 150 and plan.faults[0].describe().startswith("kill leader")


def test_a_dropped_link_names_its_ends_by_id_or_by_node_name():
    by_id = parse_faults([{"kind": "drop_link", "from": 0, "to": 1, "start": 5.0, "end": 150.0}], [1, 2, 3], 0.01)
    by_name = parse_faults([{"kind": "drop_link", "from": "leader", "to": "agent/1", "start": 5.0, "end": 150.0}],
                           [1, 2, 3], 0.01)
    assert [(f.src, f.dst, f.start, f.end) for f in by_name.faults] == \
           [(f.src, f.dst, f.start, f.end) for f in by_id.faults] == [(0, 1, 500, 15000)]


@pytest.mark.parametrize("doc,msg", [
    ({"kind": "drop_link", "from": "leader", "to": "leader", "start": 1.0}, "to = 'leader' .*agent/1"),
    ({"kind": "drop_link", "from": "agent/9", "to": 1, "start": 1.0}, "from = 'agent/9' .*one of \\[0, 1, 2, 3\\]"),
    ({"kind": "kill", "node": "agnet/2", "start": 1.0}, "node = 'agnet/2' must be one of"),
    ({"kind": "kill", "node": "agent/9", "start": 1.0}, "node = 'agent/9' must be one of"),
    ({"kind": "pause", "node": "host/a", "start": 1.0, "end": 2.0}, "hosts and routers are not nodes"),
    ({"kind": "inject", "node": "coordinator", "start": 1.0}, "no output samples"),
    ({"kind": "kill", "node": "coordinator", "start": 1.0}, "needs restart_after"),
    ({"kind": "pause", "node": "coordinator", "start": 1.0}, "needs end"),
    ({"kind": "kill", "agent": 0, "start": 1.0}, "agent = 0 must be one of"),
    ({"kind": "kill", "agent": 1, "node": "leader", "start": 1.0}, "not both"),
    ({"kind": "kill", "start": 1.0}, "missing node"),
    ({"kind": "kill", "node": 2, "start": 1.0}, "node = 2 must be one of"),
])
def test_a_bad_node_name_is_refused_with_one_message(doc, msg):
    with pytest.raises(ScenarioError, match=msg):
        parse_faults([doc], [1, 2, 3], 0.01)


def test_the_leader_state_from_its_model_is_bit_identical_to_the_leader_process(fd):
    L = fd.leader
    ld = LeaderStep(L)
    traj = LeaderTrajectory(L.A0d, L.x_init)
    for k in range(1500):
        assert np.array_equal(traj.at(k), ld.x0), k       # exact: the same products in the same order
        ld.advance()
    assert np.array_equal(leader_state(L.A0d, L.x_init, 1500), ld.x0)
    restored = LeaderStep(L)
    restored.restore(777)
    assert np.array_equal(restored.x0, traj.at(777))
    assert np.array_equal(traj.states([5, 3, 1499]), np.stack([traj.at(5), traj.at(3), traj.at(1499)]))


def test_a_leader_outage_is_the_edges_from_node_0_removed(fd):
    """Theory check: a killed (or paused) leader removes every edge from node 0 over its
    outage, and nothing else; it is announced (the coordinator leaves those edges out of the
    assignments). On Example 1 only agent 1 hears the leader, so the outage is the same
    signal as dropping 0 -> 1, in simulation bit for bit; the exact design rides it out."""
    ids, dt = fd.scenario.agent_ids, fd.scenario.dt
    kill = parse_faults([{"kind": "kill", "node": "leader", "start": 8.0, "restart_after": 3.0}], ids, dt)
    pause = parse_faults([{"kind": "pause", "node": "leader", "start": 8.0, "end": 11.0}], ids, dt)
    drop = parse_faults([{"kind": "drop_link", "from": 0, "to": 1, "start": 8.0, "end": 11.0}], ids, dt)
    assert removed_edges(kill, 800) == {(0, "*")} == announced_cuts(kill, 1099) == announced_cuts(pause, 800)
    assert removed_edges(kill, 1100) == set() and removed_edges(kill, 799) == set()
    s_kill = simulate(fd, faults=kill, keep_states=False)
    s_drop = simulate(fd, faults=drop, keep_states=False)
    for i in ids:
        assert np.array_equal(s_kill.e[i], s_drop.e[i])
    cert = experienced_certificate(fd, kill, 6000)
    assert cert["converges"] and cert["exact"]
    free = simulate(fd, keep_states=False)
    # the 3 s outage delays convergence a little; 50 s later both are at the 1e-7 level or
    # below (the design decays ~10x per 10 s): within 10x of the fault-free tail
    assert s_kill.max_abs_e_over(54.0) <= 10 * free.max_abs_e_over(54.0) + 1e-12


def test_a_coordinator_outage_removes_no_edge(fd):
    ids, dt = fd.scenario.agent_ids, fd.scenario.dt
    plan = parse_faults([{"kind": "kill", "node": "coordinator", "start": 5.0, "restart_after": 2.0},
                         {"kind": "pause", "node": "coordinator", "start": 20.0, "end": 21.0}], ids, dt)
    assert all(removed_edges(plan, k) == set() == announced_cuts(plan, k) for k in (499, 500, 650, 2050))
    s = simulate(fd, faults=plan, steps=3000, keep_states=False)
    free = simulate(fd, steps=3000, keep_states=False)
    for i in ids:
        assert np.array_equal(s.e[i], free.e[i])
