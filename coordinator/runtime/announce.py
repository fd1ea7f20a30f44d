"""The coordinator's announcements: which assignment (s, graph, neighbours) goes to which
agent when, what has been announced, and which switches the readiness barrier confirmed.

An assignment in force from step s is announced ahead of s (`until`); agent i then
subscribes to each new in-neighbour j and declares the edge token (j, i, s mod R); j reports
the tokens it sees in its PROGRESS, with a count of PUTs per key. A switch (s, i) is
confirmed once every live source of it has reported (i, s mod R) with a PUT counted after
the announcement, or i itself is not alive (`first_unconfirmed`; the rule and why an old
token on the slot is never taken for s: shared/edge_slots.py, docs/runtime.md).
"""
from __future__ import annotations

from shared.edge_slots import NO_BASE, NO_REPORT, baseline, confirms
from coordinator.runtime.resume import resume_assignments

Assignment = tuple[int, int, str, tuple]       # (first step s, agent i, graph, ((j, a_ij), ...))


class Announcements:
    """`plan[i]`: agent i's [(s, graph, neighbours)] (coordinator.runtime.faults.plan_assignments);
    `send(i, s, graph, neighbours)` publishes one ASSIGN; `edges[j]`: source j's last edge
    report (shared/edge_slots.py), read for the baselines when an assignment is announced."""

    def __init__(self, plan: dict, ids, send, edges: dict | None = None):
        self.plan, self.send = plan, send
        self.edges = edges if edges is not None else {}
        self.base: dict[tuple[int, int], dict] = {}    # (s, i) -> {j: baseline at the announcement}
        self.todo: list[Assignment] = sorted((s, i, g, nb) for i in ids for (s, g, nb) in plan[i])
        self.next_todo = 0
        self.announced: list[Assignment] = []  # since the last `forget_before`, in announcement order
        self.confirmed: set[tuple[int, int]] = set()
        self.moved: dict[int, int] = {}        # planned switch step -> the step it came into force
        self.last = -1                         # the latest step ever announced
        self._kept = 0                         # len(announced) after the last forget_before

    def _announce(self, s: int, i: int, g: str, nb: tuple) -> None:
        # the baseline before the ASSIGN goes out: a PUT counted above it came after
        self.base[(s, i)] = {j: baseline(self.edges.get(j, NO_REPORT), i, s) for j, _ in nb}
        self.send(i, s, g, nb)
        self.announced.append((s, i, g, nb))
        self.last = max(self.last, s)

    def forget_before(self, floor: int, slack: int = 64) -> int:
        """Forget the confirmed announcements of steps before `floor`, the step the fleet is
        at (lockstep: the first step not granted; realtime: the clock's step): nothing reads
        them again (a rejoin at J >= floor touches steps >= J; only unconfirmed ones are
        given up or waited for), and kept they would grow with the run (~590 B each with its baseline and confirmation, 0.6 a
        second for Example 1: the coordinator's last steady growth, docs/runtime.md) and make
        every `first_unconfirmed` scan the whole run. Amortized O(1): the list is filtered
        once it has doubled (plus `slack`) since the last time. Returns how many were forgotten."""
        n = len(self.announced)
        if n < 2 * self._kept + slack:
            return 0
        keep, drop = [], []
        for a in self.announced:
            (drop if a[0] < floor and (a[0], a[1]) in self.confirmed else keep).append(a)
        for s, i, _, _ in drop:
            self.confirmed.discard((s, i))
            self.base.pop((s, i), None)
        self.announced, self._kept = keep, len(keep)
        return len(drop)

    def until(self, s_max: int, floor: int | None = None) -> None:
        """Announce every planned assignment whose first step is <= s_max, in step order.
        `floor` (realtime): the earliest step an assignment announced now can still reach
        every agent before it comes into force. A planned step below it (the coordinator was
        stalled or taken over: the step has passed or is too close) is announced at `floor`
        instead, the same step for every agent of that switch, and recorded in `moved`: the
        signal the fleet experiences is then one signal, and `experienced` reports it."""
        while self.next_todo < len(self.todo) and self.todo[self.next_todo][0] <= s_max:
            s, i, g, nb = self.todo[self.next_todo]
            if floor is not None and s < floor:
                self.moved[s] = floor = self.moved.get(s, floor)
                s = floor
            self._announce(s, i, g, nb)
            self.next_todo += 1

    def experienced(self, planned: list[tuple[int, str]], K: int) -> list[tuple[int, str]]:
        """The planned switches [(step, graph)] as the fleet experienced them: each moved one
        at the step it came into force; of several at one step the last; none at or past K."""
        out: list[tuple[int, str]] = []
        for s, g in planned:
            s = self.moved.get(s, s)
            if s >= K:
                continue
            if out and out[-1][0] == s:
                out[-1] = (s, g)
            else:
                out.append((s, g))
        return out

    def first_unconfirmed(self, alive: set, edges: dict) -> int | None:
        """Earliest announced switch step whose new edges are not all routable yet; `edges[j]`:
        source j's last edge report (shared/edge_slots.py `confirms`)."""
        first = None
        for s, i, g, nb in self.announced:
            if (s, i) in self.confirmed or (first is not None and s >= first):
                continue
            base = self.base.get((s, i), {})
            ok = all(j not in alive or confirms(base.get(j, NO_BASE), edges.get(j, NO_REPORT), i, s)
                     for j, _ in nb) or i not in alive
            if ok:
                self.confirmed.add((s, i))
            else:
                first = s
        return first

    def replan(self, plan: dict) -> None:
        """A new plan (a live switch): what is announced stays; every assignment of the new
        plan after the last announced step is announced from then on. The caller chose the
        switch step after every announced one, so the two plans agree up to it."""
        self.plan = plan
        rest = sorted((s, i, g, nb) for i in plan for (s, g, nb) in plan[i] if s > self.last)
        self.todo = self.todo[:self.next_todo] + rest

    def give_up(self, s: int) -> None:
        """Realtime: switch step s was reached unconfirmed: count it as confirmed and go on."""
        for a in self.announced:
            if a[0] == s:
                self.confirmed.add((a[0], a[1]))

    def rejoin(self, n: int, J: int) -> None:
        """Node n continues at step J: it and every agent hearing it get their assignment in
        force at J again (and n what is announced for later), so the barrier re-confirms the
        edges touching n; switches from J on confirmed while n was gone are confirmed again.
        J itself included: a switch planned at J (e.g. the end of n's outage in the fault
        plan, its edges back) announced while n was lost was confirmed at once (n not alive),
        and its re-announcement must not inherit that (the lockstep leader-pause bug, issue
        22: the woken leader published step J before agent 1's subscription reached it)."""
        for i in self.plan:
            ent = [e for e in self.plan[i] if e[0] <= J]
            if not ent:
                continue
            s0, g, nb = ent[-1]
            if i != n and all(j != n for j, _ in nb):
                continue
            self._announce(J, i, g, nb)
            if i == n:       # and what is announced for later
                for (s, ii, gg, nbb) in self.announced:
                    if ii == n and s > J:
                        self.send(n, s, gg, nbb)
        self.confirmed -= {(s, i) for (s, i, g, nb) in self.announced
                           if s >= J and (i == n or any(j == n for j, _ in nb))}

    def resume(self, next_m: dict) -> int:
        """A coordinator taking over a running fleet (`cornet coordinator --resume`): each
        agent gets the assignment in force at the step of its next advance again, counted
        confirmed (the fleet is past it), and everything after it is announced ahead as
        usual (coordinator/runtime/resume.py). Returns how many were announced again."""
        in_force, todo = resume_assignments(self.plan, next_m)
        for s, i, g, nb in in_force:
            self._announce(s, i, g, nb)
            self.confirmed.add((s, i))
        self.todo, self.next_todo = todo, 0
        return len(in_force)
