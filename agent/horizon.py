"""What a realtime agent does with the switching signal when the coordinator is gone.

The coordinator announces each assignment (s, graph, neighbours) ahead of step s, and, in
realtime, the horizon H it has announced through (CLOCK "horizon": every switch with
s <= H has been sent). While it is down the agent keeps its fixed-rate loop and follows
what was announced: each pending assignment comes into force at its step, exactly as
planned, up to H. Beyond H it does not know the signal: it keeps the assignment in force
(a graph of the schedule, one the design rides), counts each such advance as `held`, and
takes the first announcement of a resumed coordinator (`cornet coordinator --resume`,
which announces the assignment in force again and everything after it) as soon as it
arrives - a late switch, applied at the next step. Lockstep agents never get there: they
advance only to the grant, and nothing is granted beyond what is announced.
"""
from __future__ import annotations


def due(pending_steps, m: int) -> int:
    """How many of the pending assignments (their first steps, sorted) are in force at m."""
    n = 0
    for s in pending_steps:
        if s > m:
            break
        n += 1
    return n


def beyond_horizon(m: int, horizon: int | None) -> bool:
    """Whether step m lies past the announced horizon (None: no horizon announced, as in
    lockstep, where the grant is the bound)."""
    return horizon is not None and m > horizon
