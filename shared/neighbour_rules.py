"""Realtime rules by which an agent trusts its neighbours' samples over liveliness (pure; the
Python agent's agent/neighbours.py and the generated C agent, shared/codegen.py, follow them
both; docs/faults.md, "The suite under load").

- `revives`: a node believed dead (its liveliness token gone) that sends a step later than
  the newest it had sent when it was lost is alive: a liveliness DELETE can come late, after
  the node's return, and nothing would undo it.
- `resubscribe_due`: a current neighbour believed alive that has sent nothing new for
  `quiet_steps(dt)` steps is subscribed to anew: a subscription lost below cornet (e.g. in a
  transport that closed after the node's return) is declared again.
"""
from __future__ import annotations

MAX_NEIGHBOURS = 64  # in-neighbours an agent takes at most (its table; the C agent's CORNET_NMAX)
QUIET_S = 1.0        # realtime: a live current neighbour silent this long is subscribed to anew


def quiet_steps(dt: float) -> int:
    """The `quiet` of a realtime agent at step dt: QUIET_S in steps, at least 20 (above a
    lease of liveliness at the shortest steps, so a paused node is found lost first)."""
    return max(20, int(round(QUIET_S / dt)))


def revives(dead_at: int, k: int) -> bool:
    """A sample of step k from a node believed dead whose newest step was `dead_at` when it
    was lost: a later step is a step it computed since, so it is alive."""
    return k > dead_at


def resubscribe_due(m: int, newest: int, since: int, quiet: int) -> bool:
    """At step m, a current neighbour whose newest sample is of step `newest`, subscribed to
    (or last subscribed to anew) at step `since`: nothing new for more than `quiet` steps."""
    return m - max(newest, since) > quiet
