"""Edge tokens on R keys per edge (shared/edge_slots.py): the readiness barrier never takes an
old token on a reused slot (switch s - R) as the confirmation of switch s, and the keys a
long switching run uses stay bounded."""
from hypothesis import given, settings, strategies as st

from coordinator.runtime.announce import Announcements
from shared.edge_slots import (EDGE_TOKEN_SLOTS as R, NO_BASE, NO_REPORT, EdgeSightings, baseline, confirms,
                               edge_slot, parse_report)
from shared.keys import FleetKeys, parse_edge_token

DST = 3


def report_of(src: EdgeSightings) -> tuple:
    """What the coordinator stores of a PROGRESS body (coordinator/runtime/coordinator.py)."""
    return parse_report({"edges": src.report(), "edge_epoch": src.epoch})


def test_the_token_keys_of_an_edge_are_bounded_by_R():
    k = FleetKeys("f")
    keys = {k.edge_token(0, DST, s) for s in range(0, 10 ** 6, 7)}
    assert len(keys) == R
    assert {parse_edge_token(x)[2] for x in keys} == set(range(R))
    assert edge_slot(5) == edge_slot(5 + R) == edge_slot(5 + 1000 * R) == 5


def test_an_old_token_of_switch_s_minus_R_is_not_confirmation_of_s():
    s = 7 * R + 11
    src = EdgeSightings()
    src.seen(DST, edge_slot(s - R), True)          # agent 3's token of switch s - R
    old = report_of(src)
    assert confirms(NO_BASE, old, DST, s - R)       # it confirmed s - R (announced before any report)
    base = baseline(old, DST, s)                    # s announced: the old token still reported
    assert not confirms(base, old, DST, s)          # the same report: not s's token
    src.seen(DST, edge_slot(s), True)               # a duplicate view of the old one is not a delete
    src.seen(DST, edge_slot(s), False)              # the old token goes
    assert not confirms(base, report_of(src), DST, s)
    src.seen(DST, edge_slot(s), True)               # s's token
    assert confirms(base, report_of(src), DST, s)
    assert not confirms(base, report_of(src), DST + 1, s) and not confirms(base, report_of(src), DST, s + 1)


def test_a_baseline_taken_while_the_slot_was_empty_takes_any_later_token():
    s = 3 * R
    src = EdgeSightings()
    src.seen(DST, edge_slot(s), True)
    src.seen(DST, edge_slot(s), False)              # s - R's token came and went
    base = baseline(report_of(src), DST, s)
    assert base == (src.epoch, 0)
    src.seen(DST, edge_slot(s), True)
    assert confirms(base, report_of(src), DST, s)


def test_another_session_of_the_source_confirms_what_it_sees_and_silence_confirms_nothing():
    s = 42
    before = EdgeSightings()
    before.seen(DST, edge_slot(s), True)
    base = baseline(report_of(before), DST, s)
    after = EdgeSightings()                         # the source restarted: a new epoch, counts from 1
    assert after.epoch != before.epoch or after.epoch == before.epoch == 0   # 31 random bits
    after.seen(DST, edge_slot(s), True)
    assert confirms(base, report_of(after), DST, s)
    assert not confirms(base, NO_REPORT, DST, s)    # never heard
    assert not confirms(base, report_of(EdgeSightings()), DST, s)   # heard, the key absent


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 10 * R), st.lists(st.tuples(st.integers(1, 3), st.booleans(), st.integers(0, 4)),
                                         min_size=1, max_size=8))
def test_confirmation_only_by_a_report_made_after_the_new_token_was_seen(s0, cycles):
    """One slot used by switches s0, s0 + R, ...: for each, agent 3 declares its token and the
    source sees a PUT (and reports it `present` times), later the DELETE (seen twice when a
    link is re-established). The coordinator reads the reports in order and late: as in
    lockstep, it announces s + R (takes the baseline) only after the report that confirmed s,
    and possibly a few more (`extra`). Reports still showing s's token, read after s + R was
    announced, never confirm s + R."""
    src = EdgeSightings()
    made: list[tuple[tuple, int]] = []          # (report, the switch whose token it last saw put)
    read, last = 0, NO_REPORT
    for c, (present, twice, extra) in enumerate(cycles):
        s = s0 + c * R
        base = baseline(last, DST, s)           # s announced
        src.seen(DST, edge_slot(s), True)
        made += [(report_of(src), s)] * present
        src.seen(DST, edge_slot(s), False)
        if twice:
            src.seen(DST, edge_slot(s), False)
        made.append((report_of(src), s))
        confirmed = False
        while not confirmed and read < len(made):
            rep, upto = made[read]
            read, last = read + 1, rep
            confirmed = confirms(base, rep, DST, s)
            assert not confirmed or upto == s, (s, upto)
        assert confirmed                        # the first report with s's token does
        for rep, _ in made[read:read + extra]:  # read on before s + R is announced
            last = rep
        read = min(len(made), read + extra)


def test_announcements_wait_for_a_put_after_the_announcement():
    """Announcements with reports of the form the coordinator keeps: switch s + R of agent 3
    (source 2) is not confirmed by agent 3's old token on the slot, still in source 2's
    report, and is once source 2 reports a new PUT of it."""
    s = 2 * R + 5
    plan = {3: [(s, "g1", ((2, 1.0),)), (s + R, "g2", ((2, 1.0),))]}
    edges: dict = {}
    sent = []
    ann = Announcements(plan, [3], lambda i, s_, g, nb: sent.append((s_, i)), edges)
    ann.until(s)
    src = EdgeSightings()
    assert ann.first_unconfirmed({2, 3}, edges) == s
    src.seen(3, edge_slot(s), True)
    edges[2] = report_of(src)
    assert ann.first_unconfirmed({2, 3}, edges) is None
    ann.until(s + R)                                # the old token still reported
    assert sent == [(s, 3), (s + R, 3)]
    assert ann.first_unconfirmed({2, 3}, edges) == s + R
    assert ann.first_unconfirmed({3}, edges) is None and (s + R, 3) in ann.confirmed   # source 2 not alive
    ann.confirmed.discard((s + R, 3))
    src.seen(3, edge_slot(s), False)
    src.seen(3, edge_slot(s + R), True)
    edges[2] = report_of(src)
    assert ann.first_unconfirmed({2, 3}, edges) is None


def test_a_malformed_report_is_refused():
    import pytest
    for body in ({"edges": [[1, 2]]}, {"edges": [["a", 1, 1]]}, {"edges": [], "edge_epoch": "x"}, {"edges": 5}):
        with pytest.raises((TypeError, ValueError)):
            parse_report(body)


def test_a_switch_at_the_rejoin_step_confirmed_while_its_source_was_lost_is_confirmed_again():
    """The lockstep leader-pause bug (issue 22): the fault plan puts the leader's edges back
    at step 500, the end of its outage; announced at ~440 while the leader was lost, the
    switch counted as confirmed (its source not alive). The leader rejoins at J = 500: the
    barrier must wait for the leader to see agent 1's token again, or the woken leader
    publishes step 500 before agent 1's subscription has reached it (and agent 1 waits it out)."""
    plan = {1: [(0, "g1", ((0, 1.0),)), (400, "cut", ()), (500, "g1", ((0, 1.0),))]}
    edges: dict = {}
    ann = Announcements(plan, [1], lambda *a: None, edges)
    ann.until(500)
    assert ann.first_unconfirmed({1}, edges) is None          # the leader (0) lost: nothing to wait for
    leader = EdgeSightings()
    edges[0] = report_of(leader)
    ann.rejoin(0, 500)
    assert ann.first_unconfirmed({0, 1}, edges) == 500
    leader.seen(1, edge_slot(500), True)
    edges[0] = report_of(leader)
    assert ann.first_unconfirmed({0, 1}, edges) is None
