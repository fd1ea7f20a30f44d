"""The lockstep grant rule (coordinator/runtime/grant.py): each term binds where it should.

Integers only: every assert is exact."""
from hypothesis import given, settings, strategies as st

from coordinator.runtime.grant import grant_due, grant_limit, ring_length


def test_window_ahead_of_the_frontier():
    assert grant_limit(frontier=10, window=32, K=1000) == 42
    assert grant_limit(frontier=-1, window=32, K=1000) == 31      # before any step completed


def test_never_past_the_last_step():
    assert grant_limit(frontier=990, window=32, K=1000) == 999


def test_stops_before_the_first_unconfirmed_switch():
    assert grant_limit(frontier=10, window=32, K=1000, first_unconfirmed=25) == 24
    assert grant_limit(frontier=10, window=32, K=1000, first_unconfirmed=100) == 42   # farther than the window
    assert grant_limit(frontier=-1, window=32, K=1000, first_unconfirmed=0) == -1     # switch at step 0


def test_fault_hold_stops_at_its_step():
    assert grant_limit(frontier=10, window=32, K=1000, hold=20) == 20     # the hold step itself may run
    assert grant_limit(frontier=10, window=32, K=1000, first_unconfirmed=15, hold=20) == 14


@given(st.integers(-1, 10**6), st.integers(2, 512), st.integers(1, 10**6),
       st.one_of(st.none(), st.integers(0, 10**6)), st.one_of(st.none(), st.integers(0, 10**6)))
def test_grant_is_the_least_of_its_bounds(frontier, window, K, s, h):
    g = grant_limit(frontier, window, K, s, h)
    assert g <= frontier + window and g <= K - 1
    assert s is None or g <= s - 1
    assert h is None or g <= h
    assert g in {frontier + window, K - 1} | ({s - 1} if s is not None else set()) | ({h} if h is not None else set())


def test_ring_holds_two_windows_and_the_staleness_bound():
    assert ring_length(32, 2) == 82


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(1, 7), min_size=2, max_size=6), st.integers(1, 16), st.integers(50, 400),
       st.integers(0, 2**32))
def test_a_quantum_of_grants_never_leaves_the_fleet_waiting(speeds, quantum, K, seed):
    """Nodes advance at random speeds up to the published grant; the coordinator publishes
    only when `grant_due`. Whenever every node waits for a grant, one is due, so the run
    always completes: no deadlock, whatever the quantum."""
    import random
    rnd = random.Random(seed)
    window = max(2, 2 * quantum)
    done = [-1] * len(speeds)
    granted = -1
    for _ in range(100 * K):
        frontier = min(done)
        g = grant_limit(frontier, window, K)
        if grant_due(g, granted, frontier, quantum):
            granted = g
        if all(d >= K - 1 for d in done):
            break
        waiting = all(d >= granted for d in done)
        assert not waiting or grant_due(grant_limit(frontier, window, K), granted, frontier, quantum) \
            or granted >= K - 1
        for n, sp in enumerate(speeds):
            done[n] = min(granted, done[n] + rnd.randint(0, sp))
    assert all(d == K - 1 for d in done)
