"""`cornet agent --id I`: one agent as its own process, talking only over Zenoh.

The loop around `AgentStep` knows time and messages; `AgentStep` knows the math
(agent/step.py). Per step k the agent

    measures y_s, y_d from its plant, observe(k) -> u, yhat, r; publishes (k, y_d, yhat)
    collects the in-neighbours' r_j of step m = k - delay (leader: y_d0), by step index
    advance(count, weights, r_nb); actuates u

lockstep: waits for exactly the values of step m (and for the coordinator's grant, so it
never runs more than a window ahead of the slowest node); a neighbour that is dead
(liveliness token gone) or silent for `timeout` s is an absent edge for that step.
realtime: absolute deadlines t0 + k dt on time.monotonic(); a step whose deadline has
passed is skipped (counted as an overrun; plant and observer model propagated with u held), the advance of step k runs
at the start of period k + 1 with r_j of the newest step m' in [m - stale, m] that has
arrived, paired with the agent's own value of the same step m'; no such value -> absent
edge (counted as stale).

Imports numpy, msgpack and zenoh only: no scipy, rerun or matplotlib (tests check).
The protocol (keys, readiness barrier, grant window) is in docs/runtime.md.
"""
from __future__ import annotations

import argparse
import queue
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from shared import wire
from shared.bundle import AgentBundle, from_bytes
from shared.errors import ScenarioError
from shared.keys import FleetKeys, parse_alive, parse_edge_token
from agent.zenoh_io import add_zenoh_args, make_config

# inbox tags
T_OUT, T_ASSIGN, T_CLOCK, T_LV, T_EDGE = range(5)


class NonFinite(RuntimeError):
    """The agent's own state (observer z or plant x) is no longer finite."""


class Counters:
    __slots__ = ("received", "stale", "late", "overruns", "timeouts", "invalid", "absent_dead", "rejoins")

    def __init__(self):
        self.received = 0
        self.stale = 0
        self.late = 0          # realtime: r_j[m] missing, an older step m' within the bound used
        self.overruns = 0
        self.timeouts = 0
        self.absent_dead = 0   # edges absent because the neighbour was dead or not yet rejoined
        self.rejoins = 0       # times this node jumped ahead to rejoin the fleet
        self.invalid = dict.fromkeys(wire.REASONS, 0)

    def bad(self, reason: str) -> None:
        self.invalid[reason] = self.invalid.get(reason, 0) + 1

    def as_dict(self) -> dict:
        return {"received": self.received, "invalid": sum(self.invalid.values()),
                "invalid_by_reason": {k: v for k, v in self.invalid.items() if v},
                "stale": self.stale, "late": self.late, "overruns": self.overruns, "timeouts": self.timeouts,
                "absent_dead": self.absent_dead, "rejoins": self.rejoins}


class NeighbourRing:
    """r_j by step index for one source node: H slots, slot = step % H."""
    __slots__ = ("steps", "vals", "H", "first_needed")

    def __init__(self, H: int, p2: int, first_needed: int = 0):
        self.H = H
        self.first_needed = first_needed     # samples of earlier steps were never needed
        self.steps = np.full(H, -1, dtype=np.int64)
        self.vals = np.zeros((H, p2))

    def has(self, k: int) -> bool:
        return self.steps[k % self.H] == k


class Node:
    """What the agent and the leader processes share: session, inbox, clock messages,
    liveliness, the source side of the readiness barrier and progress reports."""

    role = "agent"

    def __init__(self, session: zenoh.Session, keys: FleetKeys, node_id: int, run_mode: str):
        self.s = session
        self.keys = keys
        self.id = node_id
        self.run_mode = run_mode
        self.lockstep = run_mode == "lockstep"
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.c = Counters()
        self.grant = -1
        self.started = False
        self.stopped = False
        self.start_info: dict = {}
        self.alive_nodes: set[int] = set()
        self.coordinator_alive = False
        self.out_edges: set[tuple[int, int]] = set()   # (dst, switch step) tokens seen
        self.done = -1                                  # last completed step
        self.rejoin_to: int | None = None               # coordinator: "continue at step J"
        self.log = None                                 # AgentSideLogger (cornet agent --rerun)
        self._last_progress = 0.0
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self.cc = cc
        q = self.inbox
        # subscribers first, liveliness token last: whoever sees the token knows these
        # subscriptions are registered (declarations travel in order on a link)
        self._subs = [
            session.declare_subscriber(keys.clock, lambda smp: q.put((T_CLOCK, 0, smp.payload.to_bytes()))),
            session.liveliness().declare_subscriber(
                keys.alive_all, lambda smp: q.put((T_LV, smp.kind == zenoh.SampleKind.PUT, str(smp.key_expr))),
                history=True),
        ]
        self.pub_out = session.declare_publisher(keys.out(node_id), congestion_control=cc,
                                                 express=not self.lockstep)
        self.pub_tel = session.declare_publisher(keys.telemetry(node_id), congestion_control=cc)
        self.pub_progress = session.declare_publisher(keys.progress(node_id))

    def declare_alive(self) -> None:
        self.token = self.s.liveliness().declare_token(self.keys.alive(self.role, self.id))

    # ------------------------------------------------------------------ messages
    def handle(self, item) -> None:
        tag, arg, data = item
        if tag == T_OUT:
            self.on_out(arg, data)
        elif tag == T_CLOCK:
            try:
                msg = wire.decode(data, wire.CLOCK, -1)
            except wire.Invalid as exc:
                self.c.bad(exc.reason)
                return
            cmd, val = msg[4], msg[5]
            if cmd == "grant":
                if msg[3] > self.grant:
                    self.grant = msg[3]
            elif cmd == "start" and isinstance(val, dict) and not self.started:
                self.start_info = val
                self.started = True
            elif cmd == "stop":
                self.stopped = True
            elif cmd == "rejoin" and isinstance(val, dict):
                n, J = val.get("agent"), val.get("step")
                if type(n) is not int or type(J) is not int:
                    self.c.bad("decode")
                elif n == self.id:
                    if not self.started:
                        self.start_info = val
                        self.started = True
                    if J > self.done + 1:
                        self.rejoin_to = J
                else:
                    self.on_rejoin(n, J)
        elif tag == T_LV:
            put, key = arg, data
            e = parse_edge_token(key)
            if e is not None:
                src, dst, s = e
                if src == self.id:
                    (self.out_edges.add if put else self.out_edges.discard)((dst, s))
                return
            a = parse_alive(key)
            if a is not None:
                role, nid = a
                if role == "coordinator":
                    self.coordinator_alive = put
                else:
                    (self.alive_nodes.add if put else self.alive_nodes.discard)(nid)
                    (self.on_alive if put else self.on_dead)(nid)
        elif tag == T_ASSIGN:
            self.on_assign(data)

    def on_out(self, src: int, data: bytes) -> None: ...
    def on_assign(self, data: bytes) -> None: ...
    def on_dead(self, nid: int) -> None: ...
    def on_alive(self, nid: int) -> None: ...
    def on_rejoin(self, nid: int, step: int) -> None: ...

    def pump(self, timeout: float) -> bool:
        """Handle one inbox item, waiting at most `timeout` s; then everything queued."""
        try:
            item = self.inbox.get(timeout=max(timeout, 0.0)) if timeout > 0 else self.inbox.get_nowait()
        except queue.Empty:
            return False
        self.handle(item)
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return True
            self.handle(item)

    def progress(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_progress > 0.02:
            self._last_progress = now
            body = self.c.as_dict()
            body["edges"] = sorted(self.out_edges)
            self.pub_progress.put(wire.encode(wire.PROGRESS, self.id, self.done, body))

    def wait_rejoin(self, wait: float) -> None:
        """A restarted node: wait for the coordinator's "rejoin" (step J and the start info)."""
        deadline = time.monotonic() + wait
        while self.rejoin_to is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.role} {self.id}: no rejoin from the coordinator within {wait:g} s")
            self.pump(0.02)
            self.progress()

    def wait_start(self, wait: float) -> None:
        deadline = time.monotonic() + wait
        while not self.started:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.role} {self.id}: no start from the coordinator within {wait:g} s")
            self.pump(0.02)
            self.progress()

    def wait_grant(self, k: int, timeout: float) -> bool:
        """Lockstep: block until the coordinator grants step k. False on stop / lost coordinator."""
        t_last = time.monotonic()
        self.progress(force=True)
        while self.grant < k:
            # the coordinator's token may go and come back (this node was paused and lost
            # its links): give up only after `timeout` s without a grant
            if self.stopped:
                return False
            if self.rejoin_to is not None:
                return True
            g = self.grant
            self.pump(0.02)
            self.progress()
            now = time.monotonic()
            if self.grant != g:
                t_last = now
            elif now - t_last > timeout:
                return False
        return True

    def finish(self, wait: float) -> None:
        body = self.c.as_dict()
        body["edges"] = sorted(self.out_edges)
        self.progress(force=True)
        pub = self.s.declare_publisher(self.keys.report(self.id))
        deadline = time.monotonic() + wait
        last = 0.0
        while not self.stopped and time.monotonic() < deadline and self.coordinator_alive:
            if time.monotonic() - last > 0.2:     # repeated until the coordinator says stop
                pub.put(wire.encode(wire.REPORT, self.id, self.done, body))
                last = time.monotonic()
            self.pump(0.05)

    def realtime_clock(self):
        """(t0 on time.monotonic(), dt) from the start message (wall epoch, NTP across hosts)."""
        t0_wall = float(self.start_info["t0"])
        return time.monotonic() + (t0_wall - time.time()), float(self.start_info["dt"])


class AgentNode(Node):
    role = "agent"

    def __init__(self, session, keys, bundle: AgentBundle, run_mode: str):
        super().__init__(session, keys, bundle.agent_id, run_mode)
        b = bundle
        self.b = b
        from agent.plant import SimulatedPlant
        from agent.step import AgentStep
        self.step = AgentStep(b)
        self.plant = SimulatedPlant(b)
        self.delay = int(b.delay)
        self.p2 = b.p2
        self.H = 0
        self.rings: dict[int, NeighbourRing] = {}
        self.lo = 0                               # lowest step still accepted
        self.nb_subs: dict[int, object] = {}      # src -> subscriber
        self.tokens: dict[tuple[int, int], object] = {}   # (src, switch step) -> token
        self.pending: list[tuple[int, str, tuple]] = []   # assignments not yet in force
        self.cur: tuple[tuple[int, float], ...] = ()
        self.cur_rings: tuple = ()            # the rings of self.cur, resolved once per assignment
        self.cur_graph = ""
        self.dead: set[int] = set()
        self.absent_before: dict[int, int] = {}   # rejoined neighbour j: no value of steps < J
        self.joined = 0                           # first step this process ran (rejoin: J)
        self.ckpt_path: str | None = None         # checkpoint file (written atomically)
        self.ckpt_every = 25
        nmax = 64
        self.tel = wire.TelemetryBatch(wire.TELEM_AGENT, self.id, (b.n, b.q, b.m, b.nz, b.p1, b.p2, b.p2),
                                       self.pub_tel.put)
        self.weights = np.zeros(nmax)
        self.r_nb = np.zeros((nmax, b.p2))
        self._tmp = np.zeros(b.p2)
        self.y_s = np.zeros(b.p1)
        self.y_d = np.zeros(b.p2)
        q = self.inbox
        self._subs.append(session.declare_subscriber(keys.assign(self.id),
                                                     lambda smp: q.put((T_ASSIGN, 0, smp.payload.to_bytes()))))

    def set_window(self, H: int) -> None:
        self.H = H
        for j in list(self.rings):
            self.rings[j] = NeighbourRing(H, self.p2, self.rings[j].first_needed)
        self.cur_rings = tuple(self.rings.get(j) for j, _ in self.cur)
        if self.run_mode == "realtime":
            self.own_steps = np.full(H, -1, dtype=np.int64)
            self.own_vals = np.zeros((H, self.p2))

    # ------------------------------------------------------------------ messages
    def on_out(self, src: int, data: bytes) -> None:
        ring = self.rings.get(src)
        if ring is None:
            return
        try:
            k = wire.decode_out(data, src, self.p2, self._tmp)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return
        if k < self.lo:
            if k >= ring.first_needed:        # needed once, and too late (or replayed)
                self.c.bad("old_step")
            return
        if k >= self.lo + ring.H:
            self.c.bad("ahead")
            return
        slot = k % ring.H
        if ring.steps[slot] == k:
            self.c.bad("duplicate")
            return
        ring.steps[slot] = k
        ring.vals[slot] = self._tmp
        self.c.received += 1

    def on_assign(self, data: bytes) -> None:
        try:
            s, graph, nbrs = wire.decode_assign(data)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return
        if any(p[0] == s for p in self.pending) or len(nbrs) > len(self.weights):
            return
        self.pending.append((s, graph, nbrs))
        self.pending.sort(key=lambda p: p[0])
        for j, _ in nbrs:
            self._subscribe(j, s)
            # the token names the switch: the source confirms it saw *this* announcement
            self.tokens[(j, s)] = self.s.liveliness().declare_token(self.keys.edge_token(j, self.id, s))

    def on_dead(self, nid: int) -> None:
        self.dead.add(nid)
        if self.log is not None:
            self.log.text(max(self.done, 0), f"node {nid} lost (liveliness)", "WARN")

    def on_alive(self, nid: int) -> None:
        self.dead.discard(nid)

    def on_rejoin(self, nid: int, step: int) -> None:
        """Node `nid` continues at step J: it has no value of an earlier step (absent edge)."""
        self.absent_before[nid] = step
        self.dead.discard(nid)
        ring = self.rings.get(nid)
        if ring is not None and ring.first_needed < step:
            ring.first_needed = step       # its steps < J were never going to come
        if self.log is not None:
            self.log.text(max(self.done, 0), f"node {nid} rejoins at step {step}")

    # ------------------------------------------------------------------ own state
    def check_finite(self, k: int) -> None:
        if not np.isfinite(self.step.z.sum() + self.plant.x.sum()):
            raise NonFinite(f"agent {self.id}: own state became non-finite at step {k} "
                            f"(observer z or plant x; the design diverges at this dt/eps); stopping")

    def write_checkpoint(self, k: int, z_step: int) -> None:
        """Plant state after step k (x[k+1], w[k+1]), u[k], and the observer state z of step
        z_step (k + 1 once step k's advance is done, k while it is pending): tmp file, then
        rename (atomic)."""
        import msgpack
        import os
        pl = self.plant
        tmp = self.ckpt_path + ".tmp"
        with open(tmp, "wb") as fh:
            fh.write(msgpack.packb([2, k, pl.x.tobytes(), pl.w.tobytes(), self.step.u.tobytes(),
                                    self.step.z.tobytes(), z_step]))
        os.replace(tmp, self.ckpt_path)

    def restore(self, k0: int) -> str:
        """A restarted agent: the simulated plant from the checkpoint, carried to step k0 with
        the checkpointed u held (the plant kept running while the process was down), and the
        observer state of the checkpoint predicted to step k0 with the same u (its model and
        the plant move together, so the estimate error is the checkpoint's, propagated). An
        unreadable or missing checkpoint: plant from x_init carried with u = 0, observer afresh."""
        import msgpack
        pl, b, st = self.plant, self.b, self.step
        k_c, u, z, z_step = -1, np.zeros(b.m), None, None
        what = "no checkpoint: plant from x_init, observer afresh"
        if self.ckpt_path and Path(self.ckpt_path).exists():
            try:
                v, k_c, x, w, ub, zb, z_step = msgpack.unpackb(Path(self.ckpt_path).read_bytes())
                x, w, u, z = (np.frombuffer(a, "<f8").copy() for a in (x, w, ub, zb))
                if (v != 2 or x.shape != pl.x.shape or w.shape != pl.w.shape or u.shape != (b.m,)
                        or z.shape != st.z.shape or not isinstance(z_step, int)):
                    raise ValueError("shape")
                np.copyto(pl.x, x)
                np.copyto(pl.w, w)
                what = f"plant and observer from the checkpoint of step {k_c}"
            except Exception as exc:
                k_c, u, z = -1, np.zeros(b.m), None
                what = f"checkpoint unreadable ({exc}): plant from x_init, observer afresh"
        for _ in range(max(0, k0 - (k_c + 1))):
            pl.actuate(u)
        if z is not None:
            np.copyto(st.z, z)
            np.copyto(st.u, u)
            for _ in range(max(0, k0 - z_step)):
                st.predict()
        return f"{what}, carried to step {k0} with u held"

    def _jump(self, k: int, J: int) -> None:
        """Rejoin at step J > k (after a pause): the plant keeps physical time with u held,
        the observer's model is propagated with it; neighbour values of steps < J are never used."""
        for _ in range(J - k):
            self.plant.actuate(self.step.u)
            self.step.predict()        # the observer's model keeps time too (u held)
        self.joined = J
        self.lo = max(self.lo, J - self.delay)
        self.done = J - 1
        self.c.rejoins += 1
        self.progress(force=True)
        if self.log is not None:
            self.log.text(J, f"rejoined at step {J} (skipped {J - k} steps, u held)")

    def _log_step(self, k: int, count: int) -> None:
        self.log.scalar(k, "r", self.step.r)
        self.log.scalar(k, "in_degree", [float(self.weights[:count].sum())])

    def _subscribe(self, j: int, s: int) -> None:
        if j in self.nb_subs:
            return
        if j not in self.rings:
            self.rings[j] = NeighbourRing(max(self.H, 8), self.p2, s)
        else:
            self.rings[j].first_needed = s
        q = self.inbox
        self.nb_subs[j] = self.s.declare_subscriber(
            self.keys.out(j), lambda smp, j=j: q.put((T_OUT, j, smp.payload.to_bytes())))

    def apply_assignments(self, m: int) -> None:
        """Put in force every announced assignment whose first step is <= m; undeclare
        subscribers that neither the current nor a pending assignment needs."""
        changed = False
        while self.pending and self.pending[0][0] <= m:
            s, graph, nbrs = self.pending.pop(0)
            self.cur, self.cur_graph = nbrs, graph
            self.cur_rings = tuple(self.rings.get(j) for j, _ in nbrs)   # no lookup per step
            for j, _ in nbrs:
                tok = self.tokens.pop((j, s), None)
                if tok is not None:
                    tok.undeclare()
            changed = True
        if changed:
            need = {j for j, _ in self.cur} | {j for p in self.pending for j, _ in p[2]}
            for j in [j for j in self.nb_subs if j not in need]:
                self.nb_subs.pop(j).undeclare()     # an off edge carries no samples
                self.rings[j].first_needed = 2**62  # ignore what was still in flight
            on = {j for j, _ in self.cur}
            for j in self.nb_subs:                  # kept for a later assignment: not needed till then
                if j not in on:
                    self.rings[j].first_needed = min(p[0] for p in self.pending if any(q == j for q, _ in p[2]))

    # ------------------------------------------------------------------ lockstep
    def collect_lockstep(self, m: int, timeout: float) -> int:
        """Wait for r_j[m] of every current neighbour; fill weights / r_nb in order."""
        self.lo = m
        t_end = None
        while True:
            missing = False
            for (j, _), ring in zip(self.cur, self.cur_rings):
                if (ring is not None and not ring.has(m) and j not in self.dead
                        and m >= self.absent_before.get(j, 0)):
                    missing = True
                    break
            if not missing or self.rejoin_to is not None:
                break
            now = time.monotonic()
            if t_end is None:
                t_end = now + timeout
            elif now > t_end:
                self.c.timeouts += 1
                break
            self.pump(min(0.05, t_end - now))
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
        return self._admissible(count)

    def _admissible(self, count: int) -> int:
        """An emulated design has observer matrices for prepared in-degrees only: if absent
        edges leave a degree that was not prepared, drop every edge for the step."""
        if count == len(self.cur) or self.b.prepared(float(self.weights[:count].sum())):
            return count
        self.c.stale += count
        return 0

    def run_lockstep(self, K: int, timeout: float, k0: int = 0) -> None:
        step, plant, kid = self.step, self.plant, self.id
        ys, yd = self.y_s, self.y_d
        enc_out, tel = wire.encode_out, self.tel.add
        put_out = self.pub_out.put
        delay, ckpt = self.delay, self.ckpt_every if self.ckpt_path else 0
        self.joined = k0
        self.lo = max(self.lo, k0 - delay)
        k = k0
        while k < K:
            if self.grant < k and not self.wait_grant(k, 3 * timeout):
                return
            if self.rejoin_to is not None:        # we were paused and the fleet went on
                J, self.rejoin_to = self.rejoin_to, None
                if J > k:
                    self._jump(k, J)
                    k = J
                    continue
            plant.measure(ys, yd)
            step.observe(k, ys, yd)
            self.check_finite(k)
            put_out(enc_out(kid, k, yd, step.yhat))
            tel(k, plant.x, plant.w, step.u, step.z, ys, yd, step.yhat)
            m = k - delay
            count = 0
            if m >= 0:
                if self.pending and self.pending[0][0] <= m:
                    self.apply_assignments(m)
                if self.cur and m >= self.joined:   # own values of steps < joined do not exist
                    count = self.collect_lockstep(m, timeout)
                self.lo = m + 1
            step.advance(count, self.weights, self.r_nb)
            plant.actuate(step.u)
            self.done = k
            if self.log is not None:
                self._log_step(k, count)
            if ckpt and k % ckpt == 0:
                self.write_checkpoint(k, k + 1)      # after the advance: z[k+1]
            if (k & 7) == 7:
                self.pump(0)
                self.progress(force=True)
            k += 1

    # ------------------------------------------------------------------ realtime
    def collect_realtime(self, m: int, stale: int) -> int:
        """Newest r_j[m'] with m - stale <= m' <= m, paired with own[m'] (same step)."""
        own_m_step = self._own_slot_step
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
        return self._admissible(count)

    def run_realtime(self, K: int, stale: int, k0: int = 0) -> None:
        step, plant, kid = self.step, self.plant, self.id
        ys, yd = self.y_s, self.y_d
        enc_out, tel = wire.encode_out, self.tel.add
        put_out = self.pub_out.put
        delay, H = self.delay, self.H
        residual = self.b.own_ref == "residual"
        t0, dt = self.realtime_clock()
        slot_steps = np.full(delay + 1, -1, dtype=np.int64)   # which step AgentStep's own slot holds
        self._own_slot_step = -1
        prev = -1                      # last executed step, advance pending
        mono = time.monotonic
        ckpt = self.ckpt_every if self.ckpt_path else 0
        k = k0
        self.joined = k0
        while k < K:
            deadline = t0 + k * dt
            now = mono()
            while now < deadline:      # sleep to the deadline, handling messages meanwhile
                self.pump(deadline - now)
                now = mono()
            if self.stopped:
                break
            if now > deadline + dt:    # overrun: skip every step whose period has passed
                late = min(int((now - deadline) / dt), K - k)
                if prev >= 0:
                    self._advance_rt(prev, stale, slot_steps)
                    prev = -1
                for _ in range(late):
                    plant.actuate(step.u)   # the plant keeps physical time, u held,
                    step.predict()          # and so does the observer's model (no catch-up)
                self.c.overruns += late
                k += late
                continue
            if prev >= 0:              # advance of step k-1 at the start of period k
                self._advance_rt(prev, stale, slot_steps)
            self.rejoin_to = None      # realtime: the clock, not the coordinator, says where we are
            plant.measure(ys, yd)
            step.observe(k, ys, yd)
            self.check_finite(k)
            slot_steps[k % (delay + 1)] = k
            self.own_steps[k % H] = k
            self.own_vals[k % H] = step.r if residual else yd
            put_out(enc_out(kid, k, yd, step.yhat))
            tel(k, plant.x, plant.w, step.u, step.z, ys, yd, step.yhat)
            plant.actuate(step.u)
            prev = k
            self.done = k
            if ckpt and k % ckpt == 0:
                self.write_checkpoint(k, k)          # the advance of step k is still pending: z[k]
            if (k & 15) == 15:
                self.progress(force=True)
            k += 1
        if prev >= 0:
            self._advance_rt(prev, stale, slot_steps)

    def _advance_rt(self, kp: int, stale: int, slot_steps) -> None:
        m = kp - self.delay
        count = 0
        if m >= 0:
            if self.pending and self.pending[0][0] <= m:
                self.apply_assignments(m)
            self._own_slot_step = int(slot_steps[m % (self.delay + 1)])
            if self.cur and m >= self.joined:
                count = self.collect_realtime(m, stale)
            self.lo = m + 1 - stale
        self.step.advance(count, self.weights, self.r_nb)
        if self.log is not None:
            self._log_step(kp, count)


# --------------------------------------------------------------------------- bundles
def fetch_bundle(session: zenoh.Session, keys: FleetKeys, node: int, wait: float):
    """Ask the coordinator's queryable for a bundle, retrying until `wait` s have passed."""
    deadline = time.monotonic() + wait
    while True:
        for reply in session.get(keys.bundle(node), timeout=1.0):
            if reply.ok is not None:
                try:
                    return from_bytes(reply.ok.payload.to_bytes())
                except Exception as exc:
                    raise ScenarioError(f"bundle from {keys.bundle(node)} does not decode: {exc}") from None
        if time.monotonic() > deadline:
            raise ScenarioError(f"no bundle at {keys.bundle(node)} within {wait:g} s: is the coordinator "
                                f"of fleet {keys.fleet!r} running and reachable?")
        time.sleep(0.1)


def load_bundle_file(path: str):
    try:
        return from_bytes(Path(path).read_bytes())
    except FileNotFoundError:
        raise ScenarioError(f"bundle file not found: {path}") from None
    except Exception as exc:
        raise ScenarioError(f"bundle file {path} does not decode: {exc}") from None


def add_node_args(p: argparse.ArgumentParser) -> None:
    add_zenoh_args(p)
    p.add_argument("--bundle", metavar="FILE", help="bundle file (cornet design --bundle DIR); "
                   "default: ask the coordinator's queryable cornet/<fleet>/bundle/...")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the coordinator (default 30)")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="cornet agent", description="run one agent process")
    p.add_argument("--id", type=int, required=True, help="agent id (as in the scenario)")
    add_node_args(p)
    p.add_argument("--checkpoint", metavar="FILE", help="write the plant state to FILE every 25 steps "
                   "(atomically: tmp file + rename); with --rejoin, restore it")
    p.add_argument("--rejoin", action="store_true", help="this process restarts a dead agent: wait for the "
                   "coordinator's rejoin step instead of the start of the run (docs/faults.md)")
    p.add_argument("--rerun", metavar="URL", help="log this agent's own entities (agents/<id>/agent/...) to a "
                   "Rerun viewer URL or FILE.rrd, into the run's recording (--run-id)")
    p.add_argument("--run-id", default=None, help="Rerun recording id of the run (with --rerun)")
    args = p.parse_args(argv)
    keys = FleetKeys(args.fleet)
    conf = make_config(args)
    with zenoh.open(conf) as session:
        if args.bundle:
            bundle = load_bundle_file(args.bundle)
        else:
            bundle = fetch_bundle(session, keys, args.id, args.wait)
        if not isinstance(bundle, AgentBundle) or bundle.agent_id != args.id:
            raise ScenarioError(f"bundle is not agent {args.id}'s")
        node = AgentNode(session, keys, bundle, args.run_mode)
        node.ckpt_path = args.checkpoint
        node.declare_alive()
        try:
            node.wait_rejoin(args.wait) if args.rejoin else node.wait_start(args.wait)
        except TimeoutError as exc:
            print(f"cornet agent: {exc}", file=sys.stderr)
            return 3
        info = node.start_info
        K = int(info["steps"])
        node.set_window(int(info["ring"]))
        if info.get("mode", args.run_mode) != args.run_mode:
            print(f"cornet agent {args.id}: coordinator runs {info.get('mode')}, this agent {args.run_mode}",
                  file=sys.stderr)
            return 2
        if args.rerun:     # imported only here: without --rerun the agent never loads rerun
            from coordinator.recorder import AgentSideLogger
            node.log = AgentSideLogger(args.id, args.run_id or f"{args.fleet}", args.rerun, dt=float(info["dt"]))
        k0 = 0
        if args.rejoin:
            k0, node.rejoin_to = node.rejoin_to, None
            if not node.lockstep:      # realtime: start at the step the clock is at
                t0, dt = node.realtime_clock()
                k0 = max(k0, int((time.monotonic() - t0) / dt) + 1)
            what = node.restore(k0)
            node.c.rejoins += 1
            print(f"cornet agent {args.id}: rejoins at step {k0}: {what}", file=sys.stderr, flush=True)
        try:
            if node.lockstep:
                node.run_lockstep(K, float(info["timeout"]), k0)
            else:
                node.run_realtime(K, int(info["stale"]), k0)
        except NonFinite as exc:
            print(f"cornet agent {args.id}: error: {exc}", file=sys.stderr, flush=True)
            return 4         # the token goes with the session: neighbours drop the edge at once
        finally:
            node.tel.flush()           # the last rows of telemetry, also after a failure
            if node.log is not None:
                node.log.close()
        node.finish(float(info.get("linger", 10.0)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
