"""The protocol rules of a coordinator taking over a running fleet (coordinator/runtime/resume.py),
of realtime agents past the announced horizon (agent/horizon.py) and of the journal, as
pure functions: no processes."""
import pytest
from hypothesis import given, settings, strategies as st

from scenario_util import example_path
from shared.errors import ScenarioError
from shared.scenario import load_scenario
from shared.switching import SwitchSchedule
from agent.horizon import beyond_horizon, due
from coordinator.runtime.faults import plan_assignments
from coordinator.runtime.journal import Journal, frame, read_journal
from coordinator.runtime.resume import lockstep_frontier, next_advance_step, realtime_step, resume_assignments

SC = load_scenario(example_path(1))
K = 6000
PLAN = plan_assignments(SwitchSchedule(SC), SC.agent_ids, K, None)


def _in_force_at(i, m):
    return [e for e in PLAN[i] if e[0] <= m][-1]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, K - 1), min_size=3, max_size=3))
def test_resume_announces_exactly_what_is_in_force_and_everything_after_it(ms):
    next_m = dict(zip(SC.agent_ids, ms))
    in_force, todo = resume_assignments(PLAN, next_m)
    assert len(in_force) == len(SC.agent_ids)          # Example 1: every agent has an entry at step 0
    for s, i, g, nb in in_force:
        assert (s, g, nb) == _in_force_at(i, next_m[i])
    for i in SC.agent_ids:
        # what a fresh coordinator would announce from m_i on = in force + todo (nothing lost or doubled)
        mine = [(s, g, nb) for s, ii, g, nb in in_force + todo if ii == i]
        assert mine == [_in_force_at(i, next_m[i])] + [e for e in PLAN[i] if e[0] > next_m[i]]
    assert todo == sorted(todo, key=lambda t: (t[0], t[1]))


def test_resume_of_an_agent_before_its_first_assignment_announces_it_ahead():
    plan = {1: [(5, "g", ((0, 1.0),))], 2: [(0, "g", ())]}
    in_force, todo = resume_assignments(plan, {1: 3, 2: 3})
    assert in_force == [(0, 2, "g", ())] and todo == [(5, 1, "g", ((0, 1.0),))]


def test_next_step_frontier_and_the_realtime_clock():
    assert next_advance_step(99, 0) == 100 and next_advance_step(99, 2) == 98
    assert lockstep_frontier({0: 40, 1: 38, 2: 45, 3: 50}, live=[0, 1, 2]) == 38
    assert lockstep_frontier({}, live=[1]) == -1
    # t0 = 100 s, dt = 10 ms: at 100.0349 s the deadline of step 3 has passed, step 4 is next
    assert realtime_step(100.0, 100.0349, 0.01) == 4 and realtime_step(100.0, 99.0, 0.01) == 0


def test_a_realtime_agent_follows_what_was_announced_and_holds_it_past_the_horizon():
    assert due([10, 20, 30], 9) == 0 and due([10, 20, 30], 20) == 2 and due([], 5) == 0
    assert not beyond_horizon(120, 120) and beyond_horizon(121, 120)
    assert not beyond_horizon(10**9, None)          # lockstep: no horizon, the grant bounds


def test_the_journal_keeps_every_whole_record_and_drops_a_torn_last_one(tmp_path):
    p = tmp_path / "co.journal"
    j = Journal(str(p))
    j.append("start", {"t0": 1.5, "mode": "realtime"})
    for k in range(100):
        j.append("tel", k % 4, bytes([k]) * 50)
    j.close()
    Journal(str(p), resume=True).append("fault", b"x")          # a resumed coordinator appends
    whole = p.read_bytes()
    for cut in (3, 37):                                          # killed mid-write: header, payload
        with open(p, "ab") as fh:
            fh.write(frame(["tel", 1, b"y" * 500])[:cut])
        recs = read_journal(str(p))
        assert len(recs) == 102 and recs[0] == ["start", {"t0": 1.5, "mode": "realtime"}]
        assert recs[50] == ["tel", 49 % 4, bytes([49]) * 50] and recs[-1] == ["fault", b"x"]
        p.write_bytes(whole)
    with pytest.raises(ScenarioError, match="not found"):
        read_journal(str(tmp_path / "none"))
    (tmp_path / "bad").write_bytes(frame([5])[:-1] + b"\x06")
    with pytest.raises(ScenarioError, match="checksum"):
        read_journal(str(tmp_path / "bad"))
    (tmp_path / "bad").write_bytes(frame(5))
    with pytest.raises(ScenarioError, match="not a journal record"):
        read_journal(str(tmp_path / "bad"))


def test_a_journal_with_flipped_bytes_refuses_the_resume_naming_the_record(tmp_path):
    import random
    recs = [["start", {"t0": None, "mode": "lockstep"}]] + [["tel", k % 3, bytes([k % 256]) * 300] for k in range(50)]
    data = b"".join(frame(r) for r in recs)
    rng = random.Random(5)
    for trial in range(200):
        bad = bytearray(data)
        for pos in rng.sample(range(len(data) - 400), 50):       # 50 flipped bytes, never only in the tail
            bad[pos] ^= 1 + rng.randrange(255)
        path = tmp_path / f"j{trial}"
        path.write_bytes(bytes(bad))
        with pytest.raises(ScenarioError, match=r"record \d+ at byte \d+") as ei:
            read_journal(str(path))
        assert "refusing" in str(ei.value) or "not a journal record" in str(ei.value) or "decode" in str(ei.value)


def test_announcements_of_a_resumed_coordinator_confirm_what_is_in_force_and_announce_the_rest_ahead():
    from coordinator.runtime.announce import Announcements
    sent = []
    ann = Announcements(PLAN, SC.agent_ids, lambda i, s, g, nb: sent.append((s, i, g, nb)))
    # 7 s into Example 1: g2 since 6 s, g3 from 12 s; entries only where an agent's
    # neighbours change (agent 3 hears agent 2 in g1, g2 and g3 alike)
    next_m = {1: 700, 2: 699, 3: 700}
    assert ann.resume(next_m) == 3
    assert sorted((s, i, g) for s, i, g, _ in sent) == [(0, 3, "g1"), (600, 1, "g2"), (600, 2, "g2")]
    assert ann.first_unconfirmed(alive={0, 1, 2, 3}, edges={}) is None
    ann.until(1200)                              # the next switch, announced ahead as usual
    assert [(s, i, g) for s, i, g, _ in sent[3:]] == [(1200, 2, "g3")]
    assert ann.first_unconfirmed(alive={0, 1, 2, 3}, edges={}) == 1200


def test_a_resumed_coordinator_need_not_wait_only_for_the_nodes_its_journal_knew_lost():
    from coordinator.runtime.faults import FaultBook
    book = FaultBook(None, K, 1.0, lambda *a: None)
    assert book.known_lost() == set()
    book.note("lost", 2, 10.0, 150)
    book.note("lost", 3, 11.0, 160)
    book.note("back", 3, 12.0, 170)          # 3 came back: expected alive again
    book.note("lost", 0, 13.0, 180)
    book.note("back", 0, 14.0, 190)
    book.note("lost", 0, 15.0, 200)          # the leader lost a second time, not back
    assert book.known_lost() == {2, 0}


def _fault(node: str, kind: str = "kill", start: float = 1.5):
    from shared.faults import parse_faults
    end = {"restart_after": 0.5} if kind == "kill" else {"end": start + 0.5}
    return parse_faults([{"kind": kind, "node": node, "start": start, **end}],
                        SC.agent_ids, SC.dt).faults[0]


@pytest.mark.parametrize("kind", ["kill", "pause"])
def test_a_lockstep_leader_outage_starts_once_the_fleet_has_used_its_samples_before_it(kind):
    """The leader's outage is its edges removed from step a exactly: it goes down only once
    every other node has done step a - 1 (a sample still queued on its links when it is
    killed would be missing at a - 1 - the CI failure of session 8)."""
    from coordinator.runtime.faults import start_due
    f = _fault("leader", kind)
    a = f.start
    assert a == 150
    assert not start_due(f, a, "lockstep", a - 1, a - 1)          # the leader has not done step a
    assert not start_due(f, a, "lockstep", a + 20, a - 2)         # a receiver has not done a - 1
    assert start_due(f, a, "lockstep", a + 20, a - 1)
    assert start_due(f, a, "realtime", a, a)


@pytest.mark.parametrize("node", ["agent/2", "coordinator"])
def test_other_kills_start_when_their_node_has_done_the_step(node):
    from coordinator.runtime.faults import start_due
    f = _fault(node)
    a = f.start
    assert not start_due(f, a, "lockstep", a - 1, a - 1)
    assert start_due(f, a, "lockstep", a, a - 30)                  # the fleet behind: no wait


@pytest.mark.parametrize("kind", ["kill", "pause"])
def test_a_realtime_outage_waits_for_its_node_to_be_back_and_lasts_as_planned(kind):
    """Realtime: a node's fault starts once the node itself has reported step a, however far
    the clock is (a node still starting after an earlier fault is not hit: the fault suite's
    leader, killed at 1 s and paused at 3 s, was still starting at 3 s under load, and its
    pause was never seen); it ends once the clock has reached b and it has lasted (b - a) dt,
    so a late start does not shorten it below the lease that detects it."""
    from coordinator.runtime.faults import end_due, start_due
    f = _fault("leader", kind)
    a, dt = f.start, SC.dt
    b = f.end if f.end is not None else a + round(0.5 / dt)
    assert not start_due(f, a, "realtime", 100, a + 40)            # still starting: clock past a
    assert start_due(f, a, "realtime", a, a + 40)
    assert not end_due(f, a, b, "realtime", b, None, dt)          # not enacted
    assert not end_due(f, a, b, "realtime", b, 0.5 * (b - a) * dt, dt)   # started late: not lasted
    assert not end_due(f, a, b, "realtime", b - 1, (b - a) * dt, dt)     # lasted, clock before b
    assert end_due(f, a, b, "realtime", b, (b - a) * dt, dt)


def test_lockstep_outages_end_by_the_fleet_and_the_leader_and_coordinator_by_time_too():
    from coordinator.runtime.faults import end_due
    dt = SC.dt
    ag, ld, co = _fault("agent/2"), _fault("leader"), _fault("coordinator")
    a = ag.start
    b = a + 50
    assert end_due(ag, a, b, "lockstep", b, None, dt) and not end_due(ag, a, b, "lockstep", b - 1, 1e9, dt)
    assert not end_due(ld, a, b, "lockstep", b - 1, 0.1 * (b - a) * dt, dt)
    assert not end_due(ld, a, b, "lockstep", b - 2, (b - a) * dt, dt)
    assert end_due(ld, a, b, "lockstep", b - 1, (b - a) * dt, dt)
    assert end_due(co, a, b, "lockstep", a, (b - a) * dt, dt)          # the fleet stands still
    assert not end_due(co, a, b, "lockstep", a, 0.9 * (b - a) * dt, dt)


def test_a_node_waiting_for_a_grant_counts_its_patience_from_the_coordinators_return():
    """A node cut off from the coordinator (its router killed) waits `wait` s while the
    token is gone; when the token comes back it gives the coordinator a whole `timeout` for
    the rejoin - counted from the last grant, it gave up at once (agent/loop.py)."""
    from agent.loop import grant_wait_over
    timeout, wait = 1.0, 30.0
    last_grant = 100.0
    assert not grant_wait_over(110.0, last_grant, timeout, wait, coordinator_alive=False)   # lost: waits
    assert grant_wait_over(131.0, last_grant, timeout, wait, coordinator_alive=False)
    back = 112.0                                                                             # the token is back
    assert not grant_wait_over(112.5, max(last_grant, back), timeout, wait, coordinator_alive=True)
    assert grant_wait_over(113.5, max(last_grant, back), timeout, wait, coordinator_alive=True)
    assert grant_wait_over(101.5, last_grant, timeout, wait, coordinator_alive=True)         # there all along


def test_a_lockstep_report_short_of_the_last_step_is_an_incomplete_run():
    from coordinator.runtime.results import stopped_short
    assert stopped_short("lockstep", 400, 398)
    assert not stopped_short("lockstep", 400, 399)
    assert not stopped_short("realtime", 400, 10)
