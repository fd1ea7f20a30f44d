"""The neighbour table's rules (agent/neighbours.py), on synthetic samples, without Zenoh.

Every value is a small integer times a power of two, so sums and differences are exact in
float64: the asserts compare with tolerance 0 where the rule is a copy or an exact
difference, and each test would fail if its rule changed (window, duplicate, old step,
waiting set, absent edges, admissibility, realtime pairing, assignment timing).
"""
import numpy as np
import pytest

from shared import wire
from agent.counters import Counters
from agent.neighbours import NEVER, NeighbourTable, quiet_steps, resubscribe_due, revives

P2 = 2


def out(src: int, k: int, yd, yhat=None) -> bytes:
    """An OUT sample of node src (leader: src 0, r = y_d; agent: r = y_d - yhat)."""
    return wire.encode_out(src, k, np.array(yd, float), None if src == 0 else np.array(yhat, float))


class Hooks:
    def __init__(self):
        self.log = []

    def kw(self):
        return dict(subscribe=lambda j: self.log.append(("sub", j)), unsubscribe=lambda j: self.log.append(("unsub", j)),
                    confirm=lambda j, s: self.log.append(("confirm", j, s)),
                    release=lambda j, s: self.log.append(("release", j, s)),
                    resubscribe=lambda j: self.log.append(("resub", j)))


def table(nbrs=((0, 1.0), (2, 0.5)), H=8, realtime=False, prepared=lambda d: True, hooks=None):
    c = Counters()
    t = NeighbourTable(P2, c, prepared=prepared, realtime=realtime, **(hooks.kw() if hooks else {}))
    t.set_window(H)
    t.announce(0, "g0", tuple(nbrs))
    t.apply_assignments(0)
    return t, c


def test_receive_keeps_window_and_drops_duplicate_ahead_old_by_reason():
    t, c = table()
    assert t.receive(2, out(2, 3, [1.0, 2.0], [0.25, 0.5]))
    np.testing.assert_array_equal(t.rings[2].vals[3 % 8], [0.75, 1.5])    # r = y_d - yhat, exact
    assert not t.receive(2, out(2, 3, [9.0, 9.0], [0.0, 0.0]))           # same step again
    assert c.invalid["duplicate"] == 1
    np.testing.assert_array_equal(t.rings[2].vals[3], [0.75, 1.5])       # the first value stays
    assert t.receive(2, out(2, 7, [0, 0], [0, 0]))                       # lo + H - 1 = 7: last slot
    assert not t.receive(2, out(2, 8, [0, 0], [0, 0]))                   # lo + H: ahead
    assert c.invalid["ahead"] == 1
    t.lo = 5
    assert not t.receive(2, out(2, 4, [0, 0], [0, 0]))                   # needed (first_needed 0), too late
    assert c.invalid["old_step"] == 1
    assert not t.receive(2, b"\x93garbage")
    assert c.invalid["decode"] == 1
    assert not t.receive(0, out(2, 5, [0, 0], [0, 0]))                   # sender 2 on node 0's key
    assert c.invalid["sender"] == 1
    assert not t.receive(7, out(7, 5, [0, 0], [0, 0]))                   # no ring: not a neighbour
    assert c.received == 2 and sum(c.invalid.values()) == 5


def test_sample_before_first_needed_is_dropped_uncounted():
    t, c = table(nbrs=((0, 1.0),))
    t.announce(10, "g1", ((0, 1.0), (3, 1.0)))       # 3 needed from step 10 on
    t.lo = 6
    assert not t.receive(3, out(3, 5, [0, 0], [0, 0]))
    assert sum(c.invalid.values()) == 0               # never needed: not an error
    assert t.rings[3].first_needed == 10


def test_assignment_in_force_only_from_its_step_and_subscriptions_follow():
    h = Hooks()
    t, c = table(nbrs=((0, 1.0), (2, 1.0)), hooks=h)
    assert h.log == [("sub", 0), ("confirm", 0, 0), ("sub", 2), ("confirm", 2, 0), ("release", 0, 0), ("release", 2, 0)]
    h.log.clear()
    assert t.announce(20, "g1", ((3, 2.0),))
    assert t.announce(40, "g2", ((2, 1.0),))
    assert not t.announce(20, "again", ((4, 1.0),))  # a switch step already pending: its tokens anew
    assert not t.announce(50, "big", tuple((j, 1.0) for j in range(1, 70)))   # more than the table holds
    assert h.log == [("sub", 3), ("confirm", 3, 20), ("confirm", 2, 40),       # 2 is subscribed already
                     ("confirm", 3, 20)]
    h.log.clear()
    t.apply_assignments(19)
    assert t.cur == ((0, 1.0), (2, 1.0)) and h.log == []
    t.apply_assignments(20)
    assert t.cur == ((3, 2.0),) and t.cur_graph == "g1"
    assert t.cur_rings == (t.rings[3],)
    # 0 is needed by no assignment any more: unsubscribed, its late samples ignored;
    # 2 is kept for step 40: not needed before it
    assert h.log == [("release", 3, 20), ("unsub", 0)]
    assert t.rings[0].first_needed == NEVER and t.rings[2].first_needed == 40
    t.apply_assignments(45)
    assert t.cur == ((2, 1.0),) and h.log[-2:] == [("release", 2, 40), ("unsub", 3)]


def test_lockstep_waits_for_live_neighbours_and_takes_in_order():
    t, c = table(nbrs=((0, 1.0), (2, 0.5), (4, 0.25)))
    assert t.missing(3)
    t.receive(4, out(4, 3, [4.0, 4.0], [1.0, 1.0]))
    t.receive(0, out(0, 3, [1.0, -1.0]))
    assert t.missing(3)                          # 2 still to come
    t.on_dead(2)
    assert not t.missing(3)                      # a dead neighbour is not waited for
    n = t.take_lockstep(3)
    assert n == 2
    np.testing.assert_array_equal(t.weights[:2], [1.0, 0.25])   # in assignment order, 2 left out
    np.testing.assert_array_equal(t.r_nb[:2], [[1.0, -1.0], [3.0, 3.0]])
    assert c.stale == 1 and c.absent_dead == 1
    t.on_alive(2)
    assert t.missing(4)
    t.on_rejoin(4, 9)                            # 4 continues at step 9: nothing of steps < 9
    t.receive(0, out(0, 4, [0, 0]))
    t.receive(2, out(2, 4, [0, 0], [0, 0]))
    assert not t.missing(4) and t.rings[4].first_needed == 9
    assert t.take_lockstep(4) == 2 and c.stale == 2 and c.absent_dead == 2
    assert t.missing(9)                          # from J on it is waited for again


def test_inadmissible_in_degree_drops_every_edge_of_the_step():
    degrees = []
    t, c = table(nbrs=((0, 1.0), (2, 0.5)), prepared=lambda d: degrees.append(d) or d == 1.5)
    t.receive(0, out(0, 0, [1, 1]))
    t.on_dead(2)
    assert t.take_lockstep(0) == 0               # degree 1.0 has no observer matrices
    assert degrees == [1.0] and c.stale == 2     # the absent edge and the dropped one
    t.on_alive(2)
    t.receive(0, out(0, 1, [1, 1]))
    t.receive(2, out(2, 1, [1, 1], [0, 0]))
    assert t.take_lockstep(1) == 2 and degrees == [1.0]   # full degree: prepared is not asked


def test_realtime_uses_newest_value_within_stale_paired_with_own_value():
    t, c = table(nbrs=((2, 1.0), (3, 1.0), (5, 1.0)), realtime=True)
    for k, own in ((4, [1.0, 0.0]), (5, [2.0, 0.0]), (6, [4.0, 0.0])):
        t.record_own(k, np.array(own))
    t.own_slot_step = 6                            # AgentStep's own slot holds step 6
    t.receive(2, out(2, 6, [0.5, 0.5], [0, 0]))    # on time
    t.receive(3, out(3, 4, [3.0, 1.0], [0, 0]))    # two steps late: within stale = 2
    t.receive(5, out(5, 3, [7.0, 7.0], [0, 0]))    # three steps late: beyond the bound
    n = t.take_realtime(6, stale=2)
    assert n == 2
    np.testing.assert_array_equal(t.r_nb[0], [0.5, 0.5])
    # own[6] - (own[4] - r_3[4]) = r_3[4] - own[4] + own[6]: the difference of the same step
    np.testing.assert_array_equal(t.r_nb[1], [3.0 - 1.0 + 4.0, 1.0])
    assert c.late == 1 and c.stale == 1
    t.on_dead(2)
    assert t.take_realtime(6, stale=2) == 1 and c.absent_dead == 1


def test_revives_and_resubscribe_due_rules():
    assert not revives(dead_at=5, k=5) and not revives(5, 3) and revives(5, 6)
    assert revives(-1, 0)                          # lost before it sent anything: any step
    assert not resubscribe_due(m=13, newest=10, since=0, quiet=3)
    assert resubscribe_due(14, 10, 0, 3)
    assert not resubscribe_due(14, 10, since=12, quiet=3)   # subscribed to anew at 12
    assert not resubscribe_due(14, -1, since=20, quiet=3)   # rejoins at 20: nothing due yet
    assert quiet_steps(0.01) == 100 and quiet_steps(0.001) == 1000 and quiet_steps(0.1) == 20


def _realtime_own(t, ks):
    for k in ks:
        t.record_own(k, np.array([float(k), 0.0]))


def test_realtime_a_node_believed_dead_that_sends_a_later_step_is_alive_again():
    # a liveliness DELETE that comes after the node's return would leave it dead for good:
    # its next step proves it alive; a step it had sent before it was lost does not
    t, c = table(nbrs=((2, 1.0),), realtime=True)
    _realtime_own(t, range(4, 8))
    t.receive(2, out(2, 5, [1, 1], [0, 0]))
    t.on_dead(2)
    t.own_slot_step = 5
    assert t.take_realtime(5, stale=2) == 0 and c.absent_dead == 1   # dead: not used
    assert not t.receive(2, out(2, 5, [1, 1], [0, 0]))               # the same step again: dropped
    assert 2 in t.dead and c.revived == 0
    assert t.receive(2, out(2, 4, [1, 1], [0, 0]))                   # older than when lost: stays dead
    assert 2 in t.dead and c.revived == 0
    assert t.receive(2, out(2, 6, [2, 2], [0, 0]))                   # a step it computed since
    assert 2 not in t.dead and c.revived == 1
    t.own_slot_step = 6
    assert t.take_realtime(6, stale=2) == 1 and c.absent_dead == 1
    np.testing.assert_array_equal(t.r_nb[0], [2.0, 2.0])
    # lockstep: liveliness and the coordinator's rejoin decide; a sample does not
    t, c = table(nbrs=((2, 1.0),))
    t.on_dead(2)
    t.receive(2, out(2, 1, [1, 1], [0, 0]))
    assert 2 in t.dead and c.revived == 0


def test_realtime_a_live_neighbour_silent_for_quiet_steps_is_subscribed_to_anew_once_per_quiet():
    h = Hooks()
    t, c = table(nbrs=((2, 1.0),), realtime=True, hooks=h, H=16)
    t.quiet = 3
    _realtime_own(t, range(0, 16))
    t.receive(2, out(2, 1, [1, 1], [0, 0]))
    for m in range(1, 13):
        t.own_slot_step = m
        t.take_realtime(m, stale=0)
    # newest 1: due at m = 5 (5 - 1 > 3), then 3 steps after each resubscription (9, 13, ...)
    assert [e for e in h.log if e[0] == "resub"] == [("resub", 2)] * 2 and c.resubscribed == 2
    assert t.rings[2].since == 9
    t.on_dead(2)                                   # a dead neighbour is not subscribed to anew
    for m in range(13, 16):
        t.own_slot_step = m
        t.take_realtime(m, stale=0)
    assert c.resubscribed == 2
    t.on_rejoin(2, 20)                             # back from step 20: nothing due before it
    t.own_slot_step = 15
    t.take_realtime(15, stale=0)
    assert c.resubscribed == 2 and t.rings[2].since == 20


def test_realtime_without_own_value_of_the_step_is_absent():
    t, c = table(nbrs=((2, 1.0),), realtime=True)
    t.receive(2, out(2, 5, [1, 1], [0, 0]))
    t.own_slot_step = 5                            # the own ring has no step 5 (never recorded)
    assert t.take_realtime(5, stale=2) == 0 and c.stale == 1


@pytest.mark.parametrize("H", [8, 16])
def test_set_window_rebuilds_rings_and_keeps_first_needed(H):
    t, c = table(nbrs=((2, 1.0),), H=8)
    t.announce(30, "g1", ((2, 1.0), (6, 1.0)))
    t.receive(2, out(2, 1, [1, 1], [0, 0]))
    t.set_window(H)
    assert t.rings[2].H == H and not t.rings[2].has(1) and t.rings[6].first_needed == 30
    assert t.cur_rings == (t.rings[2],)


def test_receive_decoded_applies_the_same_rules_as_receive():
    # a host decodes a sample once for all its agents (agent/host.py): the table rules after
    # the decode (window, duplicate, ahead, old step, no ring) must be receive's, sample by sample
    samples = [(2, 3, [1.0, 2.0], [0.25, 0.5]), (2, 3, [9.0, 9.0], [0.0, 0.0]), (2, 7, [0, 0], [0, 0]),
               (2, 8, [0, 0], [0, 0]), (7, 5, [0, 0], [0, 0]), (0, 4, [0.5, 0.5], None)]
    a, ca = table()
    b, cb = table()
    buf = np.zeros(P2)
    for lo in (0, 5):
        a.lo = b.lo = lo
        for src, k, yd, yhat in samples:
            data = out(src, k, yd, yhat)
            got_b = b.receive_decoded(src, wire.decode_out(data, src, P2, buf), buf)
            assert a.receive(src, data) == got_b, (lo, src, k)
    assert ca.as_dict() == cb.as_dict() and ca.received == 4      # 3, 7, leader 4; then 8 (lo 5)
    for j in (0, 2):
        np.testing.assert_array_equal(a.rings[j].steps, b.rings[j].steps)
        np.testing.assert_array_equal(a.rings[j].vals, b.rings[j].vals)
