"""Detection-time bounds of liveliness, one definition for every fault test.

The fault tests run their fleets with ``--lease 500`` (Zenoh's transport lease,
transport/link/tx/lease, in ms).

- A SIGKILLed process's sockets close at once: its token goes in milliseconds (measured
  0.007-0.01 s), far below the lease; a detection at or above the lease would mean the closed
  socket went unnoticed.
- A paused process (SIGSTOP) keeps its sockets open and is lost when the lease expires
  (measured 0.45-0.50 s): not before half a lease, and at most 1 s after it (Zenoh checks the
  lease every keep-alive, lease/4 = 125 ms; the rest is slack for a coordinator starved of CPU
  on two shared cores). Without ``--lease`` Zenoh's default lease (10 s) fails this bound.
"""
from __future__ import annotations

LEASE = 0.5          # s: the --lease 500 every fault test passes
SLACK = 1.0          # s past the lease a loaded two-core machine may take to notice


def assert_lost_at_once(fault: dict) -> None:
    """A killed node: detected well inside the lease (its sockets closed)."""
    assert fault["detected_at"] is not None and fault["detected_at"] < LEASE, fault


def assert_lost_by_lease(fault: dict) -> None:
    """A paused node: detected when its lease expires, within [LEASE/2, LEASE + SLACK]."""
    assert fault["detected_at"] is not None and LEASE / 2 <= fault["detected_at"] <= LEASE + SLACK, fault


def assert_lost_within_lease(fault: dict) -> None:
    """A node whose loss is timed by another process's session (the coordinator's kill, seen
    by the injector): detected, at most LEASE + SLACK after the fault."""
    assert fault["detected_at"] is not None and fault["detected_at"] <= LEASE + SLACK, fault
