"""The lockstep grant rule (coordinator/grant.py): each term binds where it should.

Integers only: every assert is exact."""
from hypothesis import given, strategies as st

from coordinator.grant import grant_limit, ring_length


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
