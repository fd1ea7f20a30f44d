"""The fault injector of `cornet run --faults FILE` (docs/faults.md).

The fault plan itself (format, experienced signal) is shared/faults.py; its occurrences
and the coordinator's bookkeeping are coordinator/runtime/faults.py. Who enacts what:

    drop_link   the coordinator: the dropped edge is left out of the receiver's assignments,
                announced ahead like a switch, so the receiver undeclares its subscription
                exactly from step `start` (deterministic in lockstep) - `plan_assignments`
    kill        this injector (in the `cornet run` process, which owns the children):
                SIGKILL when the node has completed step `start` (the leader in lockstep: and
                the fleet step `start` - 1, `start_due`); an agent or the leader is
                started again with --rejoin, the coordinator with --resume, once the fleet
                has reached step `end` (restart_after)
    pause       SIGSTOP at `start`, SIGCONT once the fleet has reached `end`
                (both rules pure functions: coordinator/runtime/faults.py start_due, end_due)

    "The fleet has reached step end", lockstep: for an agent, its least PROGRESS over the
    nodes not down; for the leader, end - 1 (the coordinator holds the fleet there: the
    leader rejoins at end exactly) and the outage has lasted (end - start) dt of wall time;
    for the coordinator, (end - start) dt of wall time only - without a coordinator a
    lockstep fleet stands still. Realtime: the run's epoch, for every node, and the outage
    has lasted (end - start) dt; a node's fault starts once the node itself has reported
    step `start` (a node still starting after an earlier fault is not hit before it is back).
    inject      this injector's own Zenoh session is the rogue: bad samples on the agent's
                output key at `rate` per second while the fault is active (`bad_payloads`)
    partition   transport level, needs network namespaces (deploy/, tests/faults/test_partition.py)

Before step 0 the injector reports READY on the faults key, repeated, once every node's
liveliness token has reached it (it then hears every node and is heard by the coordinator,
which waits for that report: `cornet coordinator --await-injector`). The injector tells the
coordinator what it did, when (wall clock), on the key
cornet/<fleet>/faults (msgpack map); the coordinator logs it, times the liveliness
detection against it and puts it in the run summary. It watches the coordinator's
liveliness token too: its loss and return during a coordinator fault are reported
("lost", "back"), and a coordinator that appears gets the whole log again (a resumed one
missed what was sent while it was down; reports are told apart by (fault, event, time)). Steps are taken from the nodes'
PROGRESS (lockstep) or from the run's epoch (realtime).
"""
from __future__ import annotations

import os
import random
import signal
import threading
import time

import msgpack
import numpy as np
import zenoh

from shared import wire
from shared.faults import FaultPlan
from shared.besteffort import best_effort
from shared.keys import FleetKeys, node_of_key, parse_alive
from coordinator.runtime.faults import READY, end_due, occurrences, start_due

# --------------------------------------------------------------------------- bad samples
def bad_payloads(kind: str, node: int, k: int, p2: int, rng: random.Random, genuine: list[bytes]) -> list[bytes]:
    """Samples of one bad kind on node `node`'s output key near step k. Duplicated,
    reordered and stale ones replay genuine samples (captured from the key): the receiver
    must drop them by step index, never use them twice or out of order."""
    y = np.array([rng.uniform(-1, 1) for _ in range(p2)])
    yh = None if node == 0 else np.array([rng.uniform(-1, 1) for _ in range(p2)])
    if kind == "random":
        return [rng.randbytes(rng.randint(0, 64))]
    if kind == "truncated":
        b = wire.encode_out(node, k + 1, y, yh)
        return [b[:rng.randint(1, len(b) - 1)]]
    if kind == "oversized":
        return [msgpack.packb([wire.WIRE_VERSION, wire.OUT, node, k + 1, b"\0" * 200_000, b""]),
                msgpack.packb([wire.WIRE_VERSION, wire.OUT, node, k + 1] + [1.0] * 10_000)]
    if kind == "bad_version":
        b = [wire.WIRE_VERSION + 1, wire.OUT, node, k + 1, y.tobytes(), b"" if yh is None else yh.tobytes()]
        return [msgpack.packb(b)]
    if kind == "wrong_dim":
        return [wire.encode_out(node, k + 1, np.zeros(p2 + 1), None if node == 0 else np.zeros(p2 + 1))]
    if kind in ("nan", "inf"):
        bad = np.full(p2, np.nan if kind == "nan" else np.inf)
        return [wire.encode_out(node, k + 1, bad, yh)]
    if kind == "forged_sender":
        return [wire.encode_out(node + 100, k + 1, y, yh)]
    if kind == "duplicate":
        return genuine[-1:]
    if kind == "reordered":
        return genuine[-3:-1][::-1]
    if kind == "stale":
        return genuine[:1]
    raise ValueError(kind)


# --------------------------------------------------------------------------- injector
class FaultInjector:
    """Enacts kill / pause / inject faults of a plan on the children of `cornet run`.

    `procs` maps a node name of the plan ("leader", "coordinator", "agent/<i>") -> object
    with .p (Popen); `restart(name)` starts the node again (--rejoin; the coordinator
    --resume) and returns the new object. Runs in a thread; `stop()` resumes any paused
    child so that the fleet can be stopped."""

    def __init__(self, session, keys: FleetKeys, plan: FaultPlan, K: int, ids, p2: int, procs: dict,
                 restart, mode: str, seed: int = 0, cohosted=None):
        self.s, self.keys, self.plan, self.K, self.ids, self.p2 = session, keys, plan, K, list(ids), p2
        self.procs, self.restart_fn, self.mode = procs, restart, mode
        # node name -> the nodes of its process (cornet host): a kill or pause takes all of them down
        self.cohosted = cohosted or {}
        self._ids_of = {f"agent/{i}": i for i in self.ids}
        self.rng = random.Random(seed)
        self.progress = {n: -1 for n in [0] + self.ids}
        self.t0: float | None = None
        self.dt: float | None = None
        self.expected_exit: set[int] = set()      # pids we killed on purpose
        self.paused: set[int] = set()
        self.log: list[dict] = []
        self.sent = 0
        self.invalid = 0                          # progress / clock samples that did not decode: dropped
        self.genuine: dict[int, list[bytes]] = {}
        self._stop = threading.Event()
        self._down: set[str] = set()              # nodes (plan names) a kill / pause fault has taken down
        self._started_at: dict[tuple, float] = {}  # (fault, occurrence start) -> wall t of the start
        self._co_seen: list[tuple[bool, float]] = []   # coordinator token (put?, wall t), from the callback
        self._pub = session.declare_publisher(keys.faults)
        self._subs = [session.declare_subscriber(keys.progress_all, self._on_progress),
                      session.declare_subscriber(keys.clock, self._on_clock),
                      session.liveliness().declare_subscriber(
                          keys.alive("coordinator"),
                          lambda smp: self._co_seen.append((smp.kind == zenoh.SampleKind.PUT, time.time())))]
        # every node's token (history: those declared before this subscriber too); a token
        # reaches this session over a link to its node (or its router), so all of them seen
        # = the injector hears every node's PROGRESS and the coordinator hears the injector
        self._seen_alive: set[tuple[str, int]] = set()
        self._need_alive = {("coordinator", 0), ("leader", 0)} | {("agent", i) for i in self.ids}
        self._subs.append(session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True))
        self._out_pubs = {}
        for f in plan.of_kind("inject"):
            a = f.agent
            if a not in self._out_pubs:
                self._out_pubs[a] = session.declare_publisher(keys.out(a))
                self.genuine[a] = []
                self._subs.append(session.declare_subscriber(keys.out(a), self._keeper(a)))
        self._th = threading.Thread(target=self._run, name="fault-injector", daemon=True)

    # ------------------------------------------------------------------ inputs
    def _keeper(self, a: int):
        buf = self.genuine[a]

        def cb(smp):
            b = smp.payload.to_bytes()
            try:     # keep only genuine samples of the agent (ours are bad)
                if wire.decode(b, wire.OUT, a):
                    buf.append(b)
                    if len(buf) > 64:
                        del buf[:32]
            except wire.Invalid:
                return     # not the agent's own sample (or one of ours): not kept
        return cb

    def _on_alive(self, smp):
        a = parse_alive(str(smp.key_expr))
        if a is not None and smp.kind == zenoh.SampleKind.PUT:
            self._seen_alive.add((a[0], 0 if a[0] == "coordinator" else a[1]))

    def ready(self) -> bool:
        """Whether every node's liveliness token has reached this session (module doc)."""
        return self._need_alive <= self._seen_alive

    def fleet_started(self) -> bool:
        return self.t0 is not None if self.mode == "realtime" else max(self.progress.values()) >= 0

    def _on_progress(self, smp):
        try:
            msg = wire.decode_progress(smp.payload.to_bytes())
        except wire.Invalid:
            self.invalid += 1
            return
        n = msg.sender
        if n in self.progress and node_of_key(str(smp.key_expr)) == n:
            self.progress[n] = max(self.progress[n], msg.step)

    def _on_clock(self, smp):
        try:      # it only reads the epoch: a secure fleet's signed clock is read, not verified
            msg = wire.decode_clock(wire.unsigned_inner(smp.payload.to_bytes()))
        except wire.Invalid:
            self.invalid += 1
            return
        if msg.cmd == "start" and isinstance(msg.arg, dict):
            if self.dt is None and isinstance(msg.arg.get("dt"), float):
                self.dt = float(msg.arg["dt"])
            if msg.arg.get("t0") and self.t0 is None:
                self.t0, self.dt = float(msg.arg["t0"]), float(msg.arg["dt"])

    # ------------------------------------------------------------------ step
    def step_of(self, agent: int | None = None) -> int:
        """Where the fleet is: realtime from the epoch, lockstep from PROGRESS (of `agent`
        when given, else the least over the nodes that are not down by a fault)."""
        if self.mode == "realtime":
            return -1 if self.t0 is None else int((time.time() - self.t0) / self.dt)
        if agent is not None:
            return self.progress[agent]
        down = {f.agent for f in self.plan.of_kind("kill", "pause") if f.node in self._down}
        down |= {self._ids_of.get(n) for n in self._down}          # and the agents sharing their process
        vals = [v for n, v in self.progress.items() if n not in down]
        return min(vals) if vals else -1

    def _sharing(self, node: str) -> set[str]:
        return self.cohosted.get(node, {node})

    def _emit(self, f, ev: str, k: int, t: float | None = None, **extra) -> None:
        doc = {"i": f.index, "ev": ev, "t": time.time() if t is None else t, "k": int(k), **extra}
        self.log.append(doc)
        best_effort("telling the coordinator of a fault event", self._pub.put, msgpack.packb(doc))

    def end_due(self, f, a: int, b: int) -> bool:
        """Whether the occurrence [a, b) of kill / pause fault f is over (faults.end_due)."""
        t = self._started_at.get((f.index, a))
        return end_due(f, a, b, self.mode, self.step_of(), None if t is None else time.time() - t, self.dt)

    def node_step(self, f) -> int:
        """The step fault f's node has done, for start_due: its own PROGRESS (in realtime too,
        so that a node still starting after an earlier fault is not hit before it is back);
        the coordinator's: the fleet's (it reports none)."""
        return self.step_of() if f.agent is None else self.progress[f.agent]

    def _coordinator_seen(self) -> None:
        """Report the coordinator's token going / coming back during a coordinator fault;
        give a coordinator that appears the whole log again."""
        while self._co_seen:
            put, t = self._co_seen.pop(0)
            f = self._co_fault
            if f is not None:
                self._emit(f, "back" if put else "lost", self.step_of(), t=t)
                if put and f.node not in self._down:
                    self._co_fault = None
            if put:
                for doc in list(self.log):
                    best_effort("sending the fault log again", self._pub.put, msgpack.packb(doc))

    # ------------------------------------------------------------------ loop
    def start(self) -> None:
        self._th.start()

    def stop(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        for pid in list(self.paused):
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        self.paused.clear()

    _co_fault = None          # the coordinator fault under way: down, or restarted and not seen back

    def _run(self) -> None:
        todo = []      # (step, order, fault, "start"|"end", occurrence start)
        for f in self.plan.faults:
            if f.kind not in ("kill", "pause", "inject"):
                continue
            for a, b in occurrences(f, self.K):
                todo.append((a, 0, f, "start", a))
                if b is not None and b < self.K:
                    todo.append((b, 1, f, "end", a))
        todo.sort(key=lambda t: (t[0], t[1]))
        active_inject: list = []
        next_inject = next_ready = 0.0
        while not self._stop.is_set():
            self._coordinator_seen()
            # READY, repeated until the fleet has started (the coordinator waits for it before step 0)
            if time.monotonic() >= next_ready and not self.fleet_started() and self.ready():
                next_ready = time.monotonic() + 0.2
                best_effort("telling the coordinator the injector is ready", self._pub.put,
                            msgpack.packb({"i": -1, "ev": READY, "t": time.time(), "k": -1}))
            while todo:
                k_at, _, f, ev, a = todo[0]
                # a fault starts when its node has done the step; ends when the fleet has
                # (kill / pause: `end_due`)
                if ev == "end" and f.kind != "inject":
                    if not self.end_due(f, a, k_at):
                        break
                elif ev == "start" and f.kind != "inject":
                    if not start_due(f, k_at, self.mode, self.node_step(f), self.step_of()):
                        break
                elif self.step_of(f.agent if ev == "start" else None) < k_at:
                    break
                k = self.step_of(f.agent if ev == "start" else None)
                todo.pop(0)
                if ev == "start":
                    self._started_at[(f.index, a)] = time.time()
                try:
                    self._enact(f, ev, k, active_inject)
                except Exception as exc:     # never let the injector take the run down
                    self._emit(f, "error", k, text=f"{type(exc).__name__}: {exc}")
            now = time.monotonic()
            if active_inject and now >= next_inject:
                rate = max(f.rate for f in active_inject)
                for f in active_inject:
                    k = max(self.step_of(f.agent), 0)
                    kind = f.payloads[self.rng.randrange(len(f.payloads))]
                    for b in bad_payloads(kind, f.agent, k, self.p2, self.rng, self.genuine[f.agent]):
                        self._out_pubs[f.agent].put(b)
                        self.sent += 1
                next_inject = now + 1.0 / rate
            self._stop.wait(0.002 if active_inject else 0.005)

    def _enact(self, f, ev: str, k: int, active_inject: list) -> None:
        if f.kind == "inject":
            if ev == "start":
                active_inject.append(f)
            elif f in active_inject:
                active_inject.remove(f)
            self._emit(f, ev, k, sent=self.sent)
            return
        ch = self.procs[f.node]
        pid = ch.p.pid
        if f.kind == "kill":
            if ev == "start":
                self._emit(f, "start", k, pid=pid)
                if f.agent is None:
                    self._co_fault = f
                self.expected_exit.add(pid)
                self._down.update(self._sharing(f.node))
                os.kill(pid, signal.SIGKILL)
            elif f.restart_after is not None or f.end is not None:
                new = self.restart_fn(f.node)
                self.procs[f.node] = new
                self._down.difference_update(self._sharing(f.node))
                self._emit(f, "end", k, pid=new.p.pid,
                           text="restarted with --resume" if f.agent is None else "restarted with --rejoin")
        else:   # pause
            if ev == "start":
                self._emit(f, "start", k, pid=pid)
                if f.agent is None:
                    self._co_fault = f
                self._down.update(self._sharing(f.node))
                self.paused.add(pid)
                os.kill(pid, signal.SIGSTOP)
            else:
                os.kill(pid, signal.SIGCONT)
                self.paused.discard(pid)
                self._down.difference_update(self._sharing(f.node))
                self._emit(f, "end", k, pid=pid)
