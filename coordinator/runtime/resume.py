"""`cornet coordinator --resume`: the protocol rules of taking over a running fleet, as pure
functions (the coordinator's I/O is elsewhere; docs/faults.md, "The coordinator").

A coordinator announces a schedule every node could compute: the per-agent assignments
(`coordinator.runtime.faults.plan_assignments`: the switching signal less the plan's announced
cuts) are a pure function of the scenario and the plan. A resumed coordinator therefore
needs only where each node is, which it learns from PROGRESS (the last completed step
`done`), and, in realtime, the run's epoch t0 (from its journal, `coordinator/runtime/journal.py`):

    agent i's next advance uses m_i = done_i + 1 - delay_i        (agent/step.py, eq:protocol)
    in force   the latest assignment with s <= m_i: announced again (the agent may have run
               past the announced horizon on an older one; one it still holds is harmless:
               the same neighbours, applied again), and counted confirmed - the fleet is
               past it, so its edges were confirmed by the coordinator that announced it
    todo       every assignment with s > m_i, announced ahead as usual (an agent drops one it
               already has pending: same switch step)
    lockstep   the frontier is the least `done` of the live nodes; grants go on from there
               (a node keeps the higher grant it may hold: grants only ever rise)
    realtime   the step is the clock's: int((now - t0) / dt) + 1
"""
from __future__ import annotations

import math


def next_advance_step(done: int, delay: int) -> int:
    """m of the next advance of a node whose last completed step is `done`."""
    return done + 1 - delay


def resume_assignments(plan: dict[int, list[tuple]], next_m: dict[int, int]) -> tuple[list, list]:
    """(in_force, todo) for a coordinator taking over.

    Parameters
    ----------
    plan : agent id -> [(s, graph, neighbours)] sorted by s (`plan_assignments`).
    next_m : agent id -> m_i, the step of its next advance (`next_advance_step`).

    Returns
    -------
    in_force : [(s, i, graph, neighbours)], per agent the latest entry with s <= m_i (none
        for an agent whose first assignment is still ahead).
    todo : [(s, i, graph, neighbours)] with s > m_i, sorted by (s, i).
    """
    in_force, todo = [], []
    for i, entries in plan.items():
        m = next_m[i]
        past = [e for e in entries if e[0] <= m]
        if past:
            s, g, nb = past[-1]
            in_force.append((s, i, g, nb))
        todo.extend((s, i, g, nb) for s, g, nb in entries if s > m)
    return sorted(in_force, key=lambda t: (t[0], t[1])), sorted(todo, key=lambda t: (t[0], t[1]))


def lockstep_frontier(progress: dict[int, int], live) -> int:
    """The least last-completed step over the live nodes (-1 when none has reported)."""
    vals = [progress[n] for n in live if n in progress]
    return min(vals) if vals else -1


def realtime_step(t0_wall: float, now_wall: float, dt: float) -> int:
    """The step the realtime clock is at: the next deadline's index, int((now - t0)/dt) + 1
    (0 before the epoch)."""
    if now_wall < t0_wall:
        return 0
    return int(math.floor((now_wall - t0_wall) / dt)) + 1
