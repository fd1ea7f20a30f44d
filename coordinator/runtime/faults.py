"""Fault plans on the coordinator's side (docs/faults.md): loading a plan, its occurrences,
the assignments it changes, and the coordinator's fault bookkeeping (`FaultBook`).

The fault plan format and the experienced signal are shared/faults.py; who enacts what
(the injector of `cornet run`) is coordinator/launch/injector.py.
"""
from __future__ import annotations

import time
from dataclasses import replace

from shared.errors import ScenarioError
from shared.faults import FaultPlan, announced_cuts, is_cut, parse_faults

HOLD_TIMEOUTS = 3      # lockstep: a fault hold is released after this many --timeout
READY = "ready"        # the injector's report (fault index -1) that it reaches every node


def load_fault_file(path: str, agent_ids, dt: float) -> FaultPlan:
    from shared.limits import MAX_FAULT_PLAN_BYTES, MAX_FAULTS
    from shared.reader import read_toml
    doc = read_toml(path, "fault plan", max_bytes=MAX_FAULT_PLAN_BYTES)    # size, UTF-8, TOML with the line
    if isinstance(doc.get("fault"), list) and len(doc["fault"]) > MAX_FAULTS:
        raise ScenarioError(f"fault plan {path}: {len(doc['fault']):,} faults; the limit is {MAX_FAULTS:,}")
    extra = set(doc) - {"fault"}
    if extra:
        raise ScenarioError(f"fault plan {path}: unknown top-level key(s) {sorted(extra)}; expected [[fault]] tables")
    return parse_faults(doc.get("fault", []), agent_ids, dt, source=f"fault plan {path}")


def occurrences(f, K: int) -> list[tuple[int, int | None]]:
    """[start, end) step intervals of a fault within a run of K steps (periodic ones repeated)."""
    if not f.every:
        return [(f.start, f.end)] if f.start < K else []
    out, s = [], f.start
    while s < K:
        out.append((s, s + (f.end - f.start)))
        s += f.every
    return out


def announced(f) -> bool:
    """Whether a fault is enacted by the assignments (shared.faults.announced_cuts): a
    dropped link, and a kill or pause of the leader (its edges left out over the outage)."""
    return f.kind == "drop_link" or (f.kind in ("kill", "pause") and f.agent == 0)


def start_due(f, a: int, mode: str, node_step: int, fleet_step: int) -> bool:
    """Whether the occurrence starting at step `a` of a kill / pause fault f may be enacted
    (the injector's rule; `node_step`: the last step f's node reported done, `fleet_step`:
    the least over the nodes not down). Every fault: once its node has done step a. A
    lockstep kill or pause of the leader also waits until the fleet has done step a - 1:
    its outage is exactly its edges removed from a (`announced_cuts`), so every sample it
    published for the steps before a must have reached its receivers - a SIGKILL right
    after the leader's PROGRESS can lose samples still queued on its links to other peers
    (found in CI: agent 1 missed the leader's step a - 1 and its host counted it absent).
    Realtime: `fleet_step` is the epoch's clock and `node_step` the node's own PROGRESS
    (the clock for the coordinator, which reports none), so a node still starting again
    after an earlier fault is not killed or paused before it is back: the leader killed at
    1 s and restarted at 2 s was, under load, still starting when its pause at 3 s came,
    the coordinator did not yet believe it alive and never saw it lost (fault suite under a
    full test run, 1 of 5)."""
    if node_step < a:
        return False
    if mode == "lockstep" and f.agent == 0 and f.kind in ("kill", "pause"):
        return fleet_step >= a - 1
    return True


def end_due(f, a: int, b: int, mode: str, fleet_step: int, lasted_s: float | None, dt: float | None) -> bool:
    """Whether the occurrence [a, b) of kill / pause fault f is over (the injector's rule;
    `fleet_step`: the least step over the nodes not down in lockstep, the epoch's clock in
    realtime; `lasted_s`: wall seconds since the occurrence was enacted, None if it was not).
    Lockstep: an agent's once the fleet has reached b (the coordinator holds it there); the
    leader's once the outage has lasted (b - a) dt and the fleet has reached b - 1 (it
    rejoins at b exactly); the coordinator's once it has lasted (without a coordinator a
    lockstep fleet stands still). Realtime: once the clock has reached b and the outage has
    lasted (b - a) dt - its start may come late (start_due), its length is the plan's."""
    lasted = lasted_s is not None and dt is not None and lasted_s >= (b - a) * dt
    if mode == "realtime":
        return fleet_step >= b and lasted
    if f.agent not in (0, None):
        return fleet_step >= b
    return lasted and (f.agent is None or fleet_step >= b - 1)


def plan_assignments(schedule, ids, K: int, plan: FaultPlan | None):
    """Per agent, [(s, graph, neighbours)] at every step where its in-neighbour set changes:
    the switching signal's, with the edges the plan cuts left out (`announced_cuts`: a
    dropped link, the leader's edges while it is down) - an assignment change, announced
    ahead like a switch, so that the cut is exact in lockstep."""
    cuts = [f for f in (plan.faults if plan else []) if announced(f)]
    steps = {s: g for s, g in schedule.switch_steps(K)}
    cands = set(steps)
    for f in cuts:
        for a, b in occurrences(f, K):
            cands.add(a)
            if b is not None and b < K:
                cands.add(b)
    out = {i: [] for i in ids}
    for s in sorted(cands):
        g = schedule.graph_at(s)
        cut = announced_cuts(plan, s)
        for i in ids:
            nb = tuple((j, a) for j, a in schedule.neighbours_in_graph(g, i) if not is_cut(cut, j, i))
            if not out[i] or out[i][-1][2] != nb:
                out[i].append((s, g, nb))
    return out


def load_plan(sc, path: str | None) -> FaultPlan:
    """The scenario's [[fault]] tables followed by those of the --faults FILE."""
    plan = parse_faults(list(sc.faults), sc.agent_ids, sc.dt, source=f"{sc.name}: [[fault]]") if sc.faults \
        else FaultPlan()
    if path:
        more = load_fault_file(path, sc.agent_ids, sc.dt)
        n = len(plan.faults)
        plan = FaultPlan(plan.faults + [replace(f, index=n + j) for j, f in enumerate(more.faults)])
    return plan


# --------------------------------------------------------------------------- bookkeeping
class FaultBook:
    """What the coordinator keeps about the faults of a run: the planned boundaries (logged
    as the fleet passes them), the lockstep holds, what the injector reports it did (wall
    clock), and the liveliness losses and rejoins of nodes. `event(text, level)` logs."""

    def __init__(self, plan: FaultPlan | None, K: int, timeout: float, event):
        self.plan = plan if plan else None
        self.K, self.timeout, self.event = K, timeout, event
        faults = self.plan.faults if self.plan else []
        self.marks = sorted((a if ev == "start" else b, ev == "start", f.index, ev)
                            for f in faults for a, b in occurrences(f, K) for ev in ("start", "end")
                            if ev == "start" or (b is not None and b < K))
        self.next_mark = 0
        # lockstep: kill / pause occurrences (fault, n-th occurrence, start step, end step) at
        # whose steps the fleet waits, so that they happen where the plan says
        self.holds = [(f, n, a, b) for f in (self.plan.of_kind("kill", "pause") if self.plan else [])
                      for n, (a, b) in enumerate(occurrences(f, K))]
        self._held_since: dict[tuple, float | None] = {}   # hold -> when the fleet got there
        self.injected: list[dict] = []              # injector events
        self.lost: dict[int, list] = {}             # node -> [(wall t, last step)] losses
        self.back: dict[int, list] = {}             # node -> [(wall t, rejoin step J)]
        self.rejoined_at: dict[int, list] = {}      # node -> [(wall t, step)] first progress >= J
        self.resumed: list[tuple[float, int]] = []  # (wall t, step) a resumed coordinator took over
        self.injector_ready = False                 # the injector reported every node reached (READY)

    journal = None                                  # coordinator.runtime.journal.Journal: notes go there too

    def note(self, what: str, node: int, t: float, step: int, record: bool = True) -> None:
        """Node `node` "lost" (after its last step), "back" (rejoins at step J) or "rejoined"
        (back in step with the fleet) at wall time t; journaled (a resumed coordinator's
        fault report covers what happened before it)."""
        {"lost": self.lost, "back": self.back, "rejoined": self.rejoined_at}[what].setdefault(node, []).append(
            (t, step))
        if record and self.journal is not None:
            self.journal.append("node", {"ev": what, "node": node, "t": t, "step": step})

    def known_lost(self) -> set[int]:
        """Nodes whose last note is a loss (not back since): what a resumed coordinator need
        not wait for."""
        last = lambda d, n: max((t for t, _ in d.get(n, ())), default=None)
        return {n for n in self.lost if last(self.back, n) is None or last(self.back, n) < last(self.lost, n)}

    @property
    def planned_losses(self) -> set[int]:
        """Nodes a kill / pause of the plan takes down (0: the leader): lost is expected of them."""
        return {f.agent for f in (self.plan.of_kind("kill", "pause") if self.plan else [])}

    def injector_event(self, doc: dict) -> str | None:
        """Record what the injector reports; the text to log (None: a report already had,
        as the injector sends its whole log again to a resumed coordinator)."""
        if any(d.get("i") == doc.get("i") and d.get("ev") == doc.get("ev") and d.get("t") == doc.get("t")
               for d in self.injected):
            return None
        self.injected.append(doc)
        faults = self.plan.faults if self.plan else []
        f = faults[doc["i"]] if 0 <= doc["i"] < len(faults) else None
        what = f.describe() if f else f"fault {doc['i']}"
        return (f"injector: fault {doc['i'] + 1} ({what}) {doc.get('ev')} at step {doc.get('k')}"
                + (f": {doc['text']}" if doc.get("text") else ""))

    def due(self, k: int) -> list:
        """The planned boundaries the fleet has reached at step k, each once: (step, fault, ev)."""
        out = []
        while self.next_mark < len(self.marks) and self.marks[self.next_mark][0] <= k:
            step, _, idx, ev = self.marks[self.next_mark]
            self.next_mark += 1
            out.append((step, self.plan.faults[idx], ev))
        return out

    def _reported(self, f, ev: str, n: int) -> bool:
        """Whether the injector has reported the n-th occurrence of fault f's `ev`."""
        return sum(1 for d in self.injected if d.get("i") == f.index and d.get("ev") == ev) > n

    def hold(self, frontier: int, died) -> int | None:
        """Lockstep runs faster than an injector can act, so a kill or pause happens where the
        plan says only if the fleet waits for it: grant nothing past a fault's start step until
        the injector reports it enacted, and (kill with restart_after, pause) nothing past its
        end step until the agent is back; it rejoins at the next step. The leader's outage is
        announced (its edges are out of the assignments over [start, end)), so it must be back
        *at* its end step: nothing past end - 1 until the injector reports the end and the
        leader is not lost; it rejoins at end exactly. A hold the fleet has waited at for
        3 x --timeout s is released (WARN), so nothing hangs. None: no hold."""
        g = None
        for f, n, a, b in self.holds:
            started = self._reported(f, "start", n)
            if not started:
                if self._waited_out(("start", f.index, n), frontier >= a, f"fault {f.index + 1} to start at step {a}"):
                    continue
                g = a if g is None else min(g, a)
            elif f.agent == 0 and b is not None and b < self.K and frontier <= b - 1:
                if self._reported(f, "end", n) and 0 not in died:
                    continue
                if self._waited_out(("end", f.index, n), frontier >= b - 1, f"the leader back at step {b}"):
                    continue
                g = b - 1 if g is None else min(g, b - 1)
            elif f.agent is not None and b is not None and b < self.K and f.agent in died and frontier <= b:
                if self._waited_out(("end", f.index, n), frontier >= b, f"agent {f.agent} back at step {b}"):
                    continue
                g = b if g is None else min(g, b)
        return g

    def _waited_out(self, key: tuple, arrived: bool, what: str) -> bool:
        if not arrived:
            return False
        now = time.monotonic()
        t = self._held_since.setdefault(key, now)
        if t is None:
            return True
        if now - t > HOLD_TIMEOUTS * self.timeout:
            self._held_since[key] = None
            self.event(f"waited {HOLD_TIMEOUTS * self.timeout:g} s for {what}: the fleet goes on", "WARN")
            return True
        return False
