"""A coordinator started with `--resume` taking a running fleet over (docs/faults.md): the
journal of the coordinator before it replayed, then every node's step learned from PROGRESS
and what is in force announced again. The rules themselves are pure functions in
coordinator/runtime/resume.py."""
from __future__ import annotations

import time

from shared import wire
from shared.errors import ScenarioError
from shared.keys import node_label
from coordinator.runtime.coordinator import RESUME_LISTEN, T_FAULT
from coordinator.runtime.resume import lockstep_frontier, next_advance_step, realtime_step


def replay(co, records: list) -> float | None:
    """What the coordinator before this one journaled (coordinator/runtime/journal.py): its
    telemetry (into the store and the recording) and the injector's reports. Returns
    the realtime epoch t0 it had announced (None in lockstep)."""
    t0 = None
    journal, co.journal = co.journal, None      # what is replayed is journaled already
    for rec in records:
        kind = rec[0]
        try:
            if kind == "start":
                if rec[1].get("mode") != co.mode:
                    raise ScenarioError(f"--resume: the journal is of a {rec[1].get('mode')} run, "
                                        f"this coordinator runs {co.mode}")
                t0 = rec[1].get("t0")
            elif kind == "tel":
                co.tel.add(int(rec[1]), rec[2])
            elif kind == "fault":
                co._handle((T_FAULT, co.keys.faults, rec[1]))
            elif kind == "node":
                d = rec[1]
                co.book.note(d["ev"], int(d["node"]), float(d["t"]), int(d["step"]), record=False)
        except (wire.Invalid, TypeError, ValueError, IndexError, AttributeError, KeyError):
            co.invalid += 1
    co.journal = journal
    return t0

def take_over(co, wait: float) -> int:
    """`--resume`: learn where every node is from PROGRESS (listening RESUME_LISTEN s, or
    until every node is alive and heard, at most `wait` s), announce the assignment in
    force again and the schedule from there (Announcements.resume). A node not alive by
    then is lost; it rejoins when its token comes back. Returns the fleet's step
    (lockstep: the least completed step of the live nodes; realtime: the clock's)."""
    t_begin = time.monotonic()
    # the nodes alive when the coordinator before this one last knew (its journal): waited
    # for up to `wait` s; only the ones it knew lost may be missing after RESUME_LISTEN
    expected = set(co.nodes) - co.book.known_lost()
    while True:
        now = time.monotonic()
        every = set(co.nodes) <= co.alive and co.alive <= co.heard
        if every or now - t_begin > wait or (now - t_begin > RESUME_LISTEN and expected <= co.alive <= co.heard):
            break
        co.pump(0.02)
    for n in co.nodes:
        co.seen.add(n)
        if n not in co.alive and n not in co.died:
            co.died.append(n)
            co.book.note("lost", n, time.time(), co.progress[n])
            co.event(f"resume: {node_label(n)} is not alive", "ERROR")
    if co.mode == "realtime":
        k = realtime_step(co._t0_wall, time.time(), co.dt)
        co._realtime_k = k
        # a realtime agent's next advance is where the clock is (its PROGRESS lags up to 16 steps)
        next_m = {i: max(next_advance_step(co.progress[i], co.fleet.agents[i].delay),
                         k - 1 - co.fleet.agents[i].delay) for i in co.ids}
    else:
        k = lockstep_frontier(co.progress, [n for n in co.nodes if n in co.alive])
        co.grant = k
        next_m = {i: next_advance_step(co.progress[i], co.fleet.agents[i].delay) for i in co.ids}
    n = co.ann.resume(next_m)
    co.resuming = True
    co.event(f"resumed: taking the fleet over at step {k} (last steps {co.progress}); "
               f"{n} assignment(s) in force announced again")
    return k

