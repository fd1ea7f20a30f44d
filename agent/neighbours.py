"""The neighbour table of one agent, without Zenoh: which r_j may be used for step m.

It holds, per source node j, a ring of r_j by step index; the assignments in force and
those announced for later (ASSIGN: in force from step s on); which neighbours are dead or
rejoining; and the rules of the protocol (docs/runtime.md):

- receive: a sample of step k is kept if lo <= k < lo + H, not a duplicate, and its ring
  is needed from k on (first_needed); otherwise it is counted by reason and dropped;
- lockstep: step m waits for r_j[m] of every current neighbour that is alive and not
  rejoining after m (`missing`); what has arrived is used (`take_lockstep`);
- realtime: the newest r_j[m'] with m - stale <= m' <= m whose own value of the same step
  m' exists, paired with it (`take_realtime`);
- admissibility: an emulated design has observer matrices for prepared in-degrees only; if
  absent edges leave a degree that was not prepared, every edge is dropped for the step;
- realtime, samples over liveliness (shared/neighbour_rules.py, the C agent's too): a node
  believed dead that sends a step later than the newest it had sent when it was lost is
  alive (`revives`); a current neighbour believed alive that has sent nothing new for
  `quiet` steps is subscribed to anew (`resubscribe_due`). Both are counted (`revived`,
  `resubscribed`).

The Zenoh side (subscriptions, edge tokens) is the caller's: the hooks `subscribe(j)`,
`unsubscribe(j)`, `resubscribe(j)` (declare the subscription to j again), `confirm(j, s)`
(declare the edge token of switch s) and `release(j, s)`.
Arrays are preallocated; the per-step rules do no allocation and no dict lookup of rings.
"""
from __future__ import annotations

import numpy as np

from shared import wire
from shared.neighbour_rules import MAX_NEIGHBOURS, QUIET_S, quiet_steps, resubscribe_due, revives  # noqa: F401 (re-exported)
from agent.counters import Counters

NEVER = 2**62      # first_needed of a ring no assignment needs any more
MIN_RING = 8       # ring length before the start message says the window


def _noop(*_):
    return None


class NeighbourRing:
    """r_j by step index for one source node: H slots, slot = step % H."""
    __slots__ = ("steps", "vals", "H", "first_needed", "newest", "since")

    def __init__(self, H: int, p2: int, first_needed: int = 0, newest: int = -1):
        self.H = H
        self.first_needed = first_needed     # samples of earlier steps were never needed
        self.steps = np.full(H, -1, dtype=np.int64)
        self.vals = np.zeros((H, p2))
        self.newest = newest                 # the newest step stored
        self.since = first_needed            # realtime: step of the last (re)subscription

    def has(self, k: int) -> bool:
        return self.steps[k % self.H] == k


class NeighbourTable:
    """Rings, assignments and the collection rules of one agent (see the module doc)."""

    def __init__(self, p2: int, counters: Counters, prepared=lambda degree: True, realtime: bool = False,
                 subscribe=_noop, unsubscribe=_noop, confirm=_noop, release=_noop,
                 nmax: int = MAX_NEIGHBOURS, resubscribe=_noop, quiet: int = 2**62):
        self.p2 = p2
        self.c = counters
        self.prepared = prepared                  # AgentBundle.prepared: in-degree has matrices
        self.realtime = realtime
        self.subscribe, self.unsubscribe, self.confirm, self.release = subscribe, unsubscribe, confirm, release
        self.resubscribe, self.quiet = resubscribe, quiet     # realtime: quiet_steps(dt)
        self.H = 0
        self.rings: dict[int, NeighbourRing] = {}
        self.subscribed: set[int] = set()
        self.lo = 0                               # lowest step still accepted
        self.pending: list[tuple[int, str, tuple]] = []   # assignments not yet in force
        self.cur: tuple[tuple[int, float], ...] = ()
        self.cur_rings: tuple = ()                # the rings of self.cur, resolved once per assignment
        self.cur_graph = ""
        self.dead: set[int] = set()
        self.dead_at: dict[int, int] = {}         # dead node -> its newest step when it was lost
        self.absent_before: dict[int, int] = {}   # rejoined neighbour j: no value of steps < J
        self.joined = 0                           # first step this process ran (rejoin: J)
        self.weights = np.zeros(nmax)
        self.r_nb = np.zeros((nmax, p2))
        self._tmp = np.zeros(p2)
        # realtime: the agent's own value (r or y_d) by step, and which step AgentStep's slot holds
        self.own_steps = np.zeros(0, dtype=np.int64)
        self.own_vals = np.zeros((0, p2))
        self.own_slot_step = -1

    def set_window(self, H: int) -> None:
        """Ring length H (from the start message): rings are rebuilt empty."""
        self.H = H
        for j in list(self.rings):
            self.rings[j] = NeighbourRing(H, self.p2, self.rings[j].first_needed, self.rings[j].newest)
        self.cur_rings = tuple(self.rings.get(j) for j, _ in self.cur)
        if self.realtime:
            self.own_steps = np.full(H, -1, dtype=np.int64)
            self.own_vals = np.zeros((H, self.p2))

    # ------------------------------------------------------------------ samples
    def receive(self, src: int, data: bytes) -> bool:
        """An OUT sample from node `src`: validate and store it; False if dropped."""
        ring = self.rings.get(src)
        if ring is None:
            return False
        try:
            k = wire.decode_out(data, src, self.p2, self._tmp)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return False
        if not self._store(ring, k, self._tmp):
            return False
        if self.dead and src in self.dead:
            self._revive(src, k)
        return True

    def receive_decoded(self, src: int, k: int, value: np.ndarray) -> bool:
        """An OUT sample of node `src` already decoded and validated by wire.decode_out for
        this table's p2 (a host decodes once for all its agents): the same rules as receive."""
        ring = self.rings.get(src)
        if ring is None or not self._store(ring, k, value):
            return False
        if self.dead and src in self.dead:
            self._revive(src, k)
        return True

    def _revive(self, src: int, k: int) -> None:
        """Realtime: a node believed dead sent a step it computed since it was lost."""
        if self.realtime and revives(self.dead_at.get(src, -1), k):
            self.dead.discard(src)
            self.c.revived += 1

    def _store(self, ring: NeighbourRing, k: int, value: np.ndarray) -> bool:
        if k < self.lo:
            if k >= ring.first_needed:        # needed once, and too late (or replayed)
                self.c.bad("old_step")
            return False
        if k >= self.lo + ring.H:
            self.c.bad("ahead")
            return False
        slot = k % ring.H
        if ring.steps[slot] == k:
            self.c.bad("duplicate")
            return False
        ring.steps[slot] = k
        ring.vals[slot] = value
        if k > ring.newest:
            ring.newest = k
        self.c.received += 1
        return True

    # ------------------------------------------------------------------ assignments
    def announce(self, s: int, graph: str, nbrs: tuple) -> bool:
        """An assignment in force from step s: kept pending until then. False if it repeats a
        pending switch step or has more neighbours than the table holds; a repeat declares
        the pending switch's edge tokens anew (a rejoin announces it again and the barrier
        waits for a PUT after that, shared/edge_slots.py)."""
        for p in self.pending:
            if p[0] == s:
                for j, _ in p[2]:
                    self.confirm(j, s)
                return False
        if len(nbrs) > len(self.weights):
            return False
        self.pending.append((s, graph, nbrs))
        self.pending.sort(key=lambda p: p[0])
        for j, _ in nbrs:
            self._need(j, s)
            # the token names the switch: the source confirms it saw *this* announcement
            self.confirm(j, s)
        return True

    def _need(self, j: int, s: int) -> None:
        if j in self.subscribed:
            return
        if j not in self.rings:
            self.rings[j] = NeighbourRing(max(self.H, MIN_RING), self.p2, s)
        else:
            self.rings[j].first_needed = self.rings[j].since = s
        self.subscribed.add(j)
        self.subscribe(j)

    def apply_assignments(self, m: int) -> None:
        """Put in force every announced assignment whose first step is <= m; unsubscribe
        from sources that neither the current nor a pending assignment needs."""
        changed = False
        while self.pending and self.pending[0][0] <= m:
            s, graph, nbrs = self.pending.pop(0)
            self.cur, self.cur_graph = nbrs, graph
            self.cur_rings = tuple(self.rings.get(j) for j, _ in nbrs)   # no lookup per step
            for j, _ in nbrs:
                self.release(j, s)
            changed = True
        if changed:
            need = {j for j, _ in self.cur} | {j for p in self.pending for j, _ in p[2]}
            for j in [j for j in self.subscribed if j not in need]:
                self.subscribed.discard(j)
                self.unsubscribe(j)                 # an off edge carries no samples
                self.rings[j].first_needed = NEVER  # ignore what was still in flight
            on = {j for j, _ in self.cur}
            for j in self.subscribed:               # kept for a later assignment: not needed till then
                if j not in on:
                    self.rings[j].first_needed = min(p[0] for p in self.pending if any(q == j for q, _ in p[2]))

    # ------------------------------------------------------------------ liveliness
    def on_dead(self, nid: int) -> None:
        if nid not in self.dead:
            ring = self.rings.get(nid)
            self.dead_at[nid] = -1 if ring is None else ring.newest
        self.dead.add(nid)

    def on_alive(self, nid: int) -> None:
        self.dead.discard(nid)

    def on_rejoin(self, nid: int, step: int) -> None:
        """Node `nid` continues at step J: it has no value of an earlier step (absent edge)."""
        self.absent_before[nid] = step
        self.dead.discard(nid)
        ring = self.rings.get(nid)
        if ring is not None:
            ring.since = max(ring.since, step)   # nothing new is due from it before J
            if ring.first_needed < step:
                ring.first_needed = step       # its steps < J were never going to come

    def jumped(self, J: int, delay: int) -> None:
        """This agent continues at step J: neighbour values of steps < J - delay are never used."""
        self.joined = J
        self.lo = max(self.lo, J - delay)

    # ------------------------------------------------------------------ lockstep
    def missing(self, m: int) -> bool:
        """Lockstep: is r_j[m] of a current neighbour still to come (alive, not rejoining after m)?"""
        for (j, _), ring in zip(self.cur, self.cur_rings):
            if (ring is not None and not ring.has(m) and j not in self.dead
                    and m >= self.absent_before.get(j, 0)):
                return True
        return False

    def take_lockstep(self, m: int) -> int:
        """Lockstep: r_j[m] of the current neighbours that have it into weights / r_nb, in
        order; the rest are absent edges (counted). Returns the count used."""
        count = 0
        for (j, a), ring in zip(self.cur, self.cur_rings):
            if ring is not None and ring.has(m):
                self.weights[count] = a
                self.r_nb[count] = ring.vals[m % ring.H]
                count += 1
            else:
                self.c.stale += 1
                if j in self.dead or m < self.absent_before.get(j, 0):
                    self.c.absent_dead += 1
        return self.admissible(count)

    # ------------------------------------------------------------------ realtime
    def record_own(self, k: int, value: np.ndarray) -> None:
        """Realtime: the agent's own value of step k (r, or y_d for own_ref = "y_d")."""
        self.own_steps[k % self.H] = k
        self.own_vals[k % self.H] = value

    def take_realtime(self, m: int, stale: int) -> int:
        """Realtime: the newest r_j[m'] with m - stale <= m' <= m, paired with own[m'] (the
        same step); no such value: an absent edge (stale). Returns the count used."""
        own_m_step = self.own_slot_step
        own_used = self.own_vals[own_m_step % self.H] if own_m_step >= 0 else None
        count = 0
        for (j, a), ring in zip(self.cur, self.cur_rings):
            used = False
            if ring is not None and j not in self.dead and own_used is not None:
                for mm in range(m, m - stale - 1, -1):
                    if mm < 0:
                        break
                    if ring.has(mm) and self.own_steps[mm % self.H] == mm:
                        r = ring.vals[mm % ring.H]
                        if mm == own_m_step:
                            self.r_nb[count] = r
                        else:   # own[m'] - r_j[m'] is what enters: shift by what AgentStep uses
                            np.subtract(r, self.own_vals[mm % self.H], out=self.r_nb[count])
                            np.add(self.r_nb[count], own_used, out=self.r_nb[count])
                        self.weights[count] = a
                        count += 1
                        used = True
                        if mm != m:
                            self.c.late += 1
                        break
            if not used:
                self.c.stale += 1
                if j in self.dead:
                    self.c.absent_dead += 1
                elif ring is not None and resubscribe_due(m, ring.newest, ring.since, self.quiet):
                    ring.since = m
                    self.c.resubscribed += 1
                    self.resubscribe(j)
        return self.admissible(count)

    def admissible(self, count: int) -> int:
        """An emulated design has observer matrices for prepared in-degrees only: if absent
        edges leave a degree that was not prepared, drop every edge for the step."""
        if count == len(self.cur) or self.prepared(float(self.weights[:count].sum())):
            return count
        self.c.stale += count
        return 0
