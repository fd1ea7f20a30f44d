"""The coordinator's announcement rules (coordinator/runtime/announce.py), pure: an assignment
planned for a step the realtime coordinator has already passed (it was stalled, or took the
fleet over) comes into force at one later step for every agent of the switch, and the
switching report says the step the fleet experienced, not the planned one."""
from hypothesis import given, settings, strategies as st

from coordinator.runtime.announce import Announcements
from coordinator.runtime.faults import plan_assignments
from scenario_util import example_path
from shared.edge_slots import EdgeSightings, edge_slot, parse_report
from shared.scenario import load_scenario
from shared.switching import SwitchSchedule

SC = load_scenario(example_path(1))          # g1 from 0, g2 from 600, g3 from 1200, ... (dt 10 ms)
K = 4000
SCHED = SwitchSchedule(SC)
PLAN = plan_assignments(SCHED, SC.agent_ids, K, None)


def _announcements():
    sent = []
    return Announcements(PLAN, SC.agent_ids, lambda i, s, g, nb: sent.append((s, i, g))), sent


def test_on_time_announcements_keep_the_planned_steps_and_the_report_is_the_plan():
    ann, sent = _announcements()
    ann.until(20)                                # before the start (no floor)
    for k in range(1, K, 7):                     # a coordinator that keeps up, lookahead 20 ahead
        ann.until(k + 20, floor=k + 5)
    assert ann.moved == {}
    assert sorted(sent) == sorted((s, i, g) for i in SC.agent_ids for s, g, _ in PLAN[i])
    assert ann.experienced(SCHED.switch_steps(K), K) == SCHED.switch_steps(K)


def test_a_stalled_coordinator_moves_the_passed_switch_to_one_step_for_every_agent():
    ann, sent = _announcements()
    ann.until(20)                                # step 0 announced before the start
    for k in range(1, 1101):                     # on time up to 11 s, then stalled 5 s
        ann.until(k + 20, floor=k + 5)
    ann.until(1600 + 20, floor=1605)             # back at 16 s: the switch of 12 s has passed
    late = [(s, i, g) for s, i, g in sent if g == "g3"]
    assert late and {s for s, _, _ in late} == {1605}, late          # one step for every agent
    assert ann.moved == {1200: 1605}
    got = ann.experienced(SCHED.switch_steps(K), K)
    planned = SCHED.switch_steps(K)
    assert (1605, "g3") in got and (1200, "g3") not in got
    assert [g for _, g in got] == [g for _, g in planned]            # the same graphs, in order
    assert [s for s, _ in got] == [1605 if s == 1200 else s for s, _ in planned]


def test_switches_passed_in_one_stall_come_into_force_together_as_the_last_one():
    ann, _ = _announcements()
    ann.until(20)
    ann.until(2420, floor=2405)                  # stalled from 0 s to 24 s: 6, 12, 18 and 20 s passed
    got = ann.experienced(SCHED.switch_steps(K), K)
    assert ann.moved == {600: 2405, 1200: 2405, 1800: 2405, 2000: 2405}
    # in force together at 24.05 s: the last of them, g1 (of 20 s); then the plan from 26 s
    assert got == [(0, "g1"), (2405, "g1"), (2600, "g2"), (3200, "g3"), (3800, "g0")], got


def test_a_switch_moved_past_the_end_is_not_reported():
    ann, _ = _announcements()
    ann.until(20)
    ann.until(K + 50, floor=K + 10)
    assert all(s < K for s, _ in ann.experienced(SCHED.switch_steps(K), K))


@given(st.lists(st.integers(0, 300), min_size=1, max_size=30))
def test_every_agent_of_a_switch_gets_it_at_the_same_step_whatever_the_stalls(stalls):
    ann, sent = _announcements()
    k = 0
    ann.until(20)
    for gap in stalls:                           # a realtime coordinator with arbitrary stalls
        k += gap + 1
        ann.until(k + 20, floor=k + 5)
    # an agent's assignments arrive in planned order, each at its planned step or later, and
    # every agent of one planned switch gets it at one step (the moved one, if it was moved)
    actual_of: dict[int, set[int]] = {}
    for i in SC.agent_ids:
        mine = [(s, g) for s, j, g in sent if j == i]
        planned = [(s, g) for s, g, _ in PLAN[i]][:len(mine)]
        assert [g for _, g in mine] == [g for _, g in planned]
        assert [s for s, _ in mine] == sorted(s for s, _ in mine)
        for (s1, _), (s0, _) in zip(mine, planned):
            assert s1 >= s0 and s1 == ann.moved.get(s0, s0), (i, s0, s1)
            actual_of.setdefault(s0, set()).add(s1)
    assert all(len(v) == 1 for v in actual_of.values()), actual_of
    for s0, s1 in ann.moved.items():
        assert s1 > s0


def _lockstep_run(advances, rejoins, lag, forget):
    """A lockstep coordinator's use of Announcements (coordinator.py run_lockstep), pure:
    announce ahead of the frontier, grant up to the first unconfirmed switch, and each
    source see an announced edge's token `lag` iterations after its ASSIGN went out;
    `rejoins` {iteration: node} rejoin at the first step not granted. With `forget`, what is
    past is forgotten after every grant. Returns the barrier's answers, the grants and what
    was sent."""
    sent, edges = [], {}
    ann = Announcements(PLAN, SC.agent_ids, lambda i, s, g, nb: sent.append((s, i, g, nb)), edges)
    sources = {j: EdgeSightings() for j in [0, *SC.agent_ids]}
    for j, src in sources.items():
        src.epoch = 100 + j                          # the same sessions in both runs
    alive = set(sources)
    answers, grants, grant, out_at, forgot = [], [], -1, [], 0
    for it, adv in enumerate(advances):
        ann.until(grant + 1 + 20)
        if it in rejoins:
            ann.rejoin(rejoins[it], grant + 1)
        out_at.extend([it] * (len(sent) - len(out_at)))
        for (s, i, g, nb), t in zip(sent, out_at):
            if t == it - lag:
                for j, _ in nb:
                    sources[j].seen(i, edge_slot(s), True)
                    edges[j] = parse_report({"edges": sources[j].report(), "edge_epoch": sources[j].epoch})
        first = ann.first_unconfirmed(alive, edges)
        answers.append(first)
        g = min(grant + adv, K - 1) if first is None else min(grant + adv, first - 1, K - 1)
        if g > grant:
            grant = g
            if forget:
                forgot += ann.forget_before(grant + 1, slack=4)
        grants.append(grant)
    return (answers, grants, sent), forgot


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 120), min_size=20, max_size=150), st.integers(0, 3),
       st.dictionaries(st.integers(0, 149), st.sampled_from([0, *SC.agent_ids]), max_size=4))
def test_forgetting_what_is_past_changes_nothing_the_coordinator_does(advances, lag, rejoins):
    """forget_before at the first step not granted: the same barrier answers, grants and
    ASSIGNs as keeping every announcement, whatever the pace, the sources' lag and rejoins."""
    (kept, forgot), (whole, _) = _lockstep_run(advances, rejoins, lag, True), _lockstep_run(advances, rejoins, lag, False)
    assert kept == whole
    if sum(advances) > 3000:                     # past several switches: something was forgotten
        assert forgot > 0


def test_forgetting_what_is_past_bounds_the_announcements_of_a_long_run():
    """The coordinator's last steady memory growth (docs/runtime.md): every announcement of
    the run kept (~440 B each). With forget_before(floor) at the fleet's step, what is kept is
    bounded by the window ahead, however long the run."""
    long_k = 400_000                                  # 4,000 s of Example 1: 800 switches
    plan = plan_assignments(SCHED, SC.agent_ids, long_k, None)
    ann = Announcements(plan, SC.agent_ids, lambda *a: None, {})
    peak = 0
    ann.until(20)                                     # before the start
    for k in range(10, long_k, 10):
        ann.until(k + 20, floor=k + 5)
        assert ann.first_unconfirmed(set(), {}) is None      # no source alive: confirmed at once
        ann.forget_before(k)
        peak = max(peak, len(ann.announced), len(ann.confirmed), len(ann.base))
    total = sum(len(plan[i]) for i in plan)
    assert total > 1_500 and peak <= 200, (total, peak)
    assert ann.moved == {} and ann.last == max(s for i in plan for s, _, _ in plan[i] if s < long_k + 20)
