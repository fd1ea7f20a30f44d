"""The fault injector of `cornet run --faults FILE` (docs/faults.md).

The fault plan itself (format, experienced signal) is shared/faults.py; its occurrences
and the coordinator's bookkeeping are coordinator/faults.py. Who enacts what:

    drop_link   the coordinator: the dropped edge is left out of the receiver's assignments,
                announced ahead like a switch, so the receiver undeclares its subscription
                exactly from step `start` (deterministic in lockstep) - `plan_assignments`
    kill        this injector (in the `cornet run` process, which owns the children):
                SIGKILL when the agent has completed step `start`; the agent is started
                again with --rejoin once the fleet has reached step `end` (restart_after)
    pause       SIGSTOP at `start`, SIGCONT once the fleet has reached `end`
    inject      this injector's own Zenoh session is the rogue: bad samples on the agent's
                output key at `rate` per second while the fault is active (`bad_payloads`)
    partition   transport level, needs network namespaces (deploy/, tests/faults/test_partition.py)

The injector tells the coordinator what it did, when (wall clock), on the key
cornet/<fleet>/faults (msgpack map); the coordinator logs it, times the liveliness
detection against it and puts it in the run summary. Steps are taken from the nodes'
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

from shared import wire
from shared.faults import FaultPlan
from shared.besteffort import best_effort
from shared.keys import FleetKeys, node_of_key
from coordinator.faults import occurrences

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

    `procs` maps agent id -> object with .p (Popen); `restart(aid)` starts the agent again
    (with --rejoin) and returns the new object. Runs in a thread; `stop()` resumes any
    paused child so that the fleet can be stopped."""

    def __init__(self, session, keys: FleetKeys, plan: FaultPlan, K: int, ids, p2: int, procs: dict,
                 restart, mode: str, seed: int = 0):
        self.s, self.keys, self.plan, self.K, self.ids, self.p2 = session, keys, plan, K, list(ids), p2
        self.procs, self.restart_fn, self.mode = procs, restart, mode
        self.rng = random.Random(seed)
        self.progress = {n: -1 for n in [0] + self.ids}
        self.t0: float | None = None
        self.dt: float | None = None
        self.expected_exit: set[int] = set()      # pids we killed on purpose
        self.paused: set[int] = set()
        self.log: list[dict] = []
        self.sent = 0
        self.genuine: dict[int, list[bytes]] = {}
        self._stop = threading.Event()
        self._down: set[int] = set()              # agents a kill / pause fault has taken down
        self._pub = session.declare_publisher(keys.faults)
        self._subs = [session.declare_subscriber(keys.progress_all, self._on_progress),
                      session.declare_subscriber(keys.clock, self._on_clock)]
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

    def _on_progress(self, smp):
        try:
            msg = wire.decode_progress(smp.payload.to_bytes())
        except wire.Invalid:
            return
        n = msg.sender
        if n in self.progress and node_of_key(str(smp.key_expr)) == n:
            self.progress[n] = max(self.progress[n], msg.step)

    def _on_clock(self, smp):
        try:      # it only reads the epoch: a secure fleet's signed clock is read, not verified
            msg = wire.decode_clock(wire.unsigned_inner(smp.payload.to_bytes()))
        except wire.Invalid:
            return
        if msg.cmd == "start" and isinstance(msg.arg, dict) and msg.arg.get("t0") and self.t0 is None:
            self.t0, self.dt = float(msg.arg["t0"]), float(msg.arg["dt"])

    # ------------------------------------------------------------------ step
    def step_of(self, agent: int | None = None) -> int:
        """Where the fleet is: realtime from the epoch, lockstep from PROGRESS (of `agent`
        when given, else the least over the nodes that are not down by a fault)."""
        if self.mode == "realtime":
            return -1 if self.t0 is None else int((time.time() - self.t0) / self.dt)
        if agent is not None:
            return self.progress[agent]
        down = {f.agent for f in self.plan.of_kind("kill", "pause") if f.agent in self._down}
        vals = [v for n, v in self.progress.items() if n not in down]
        return min(vals) if vals else -1

    def _emit(self, f, ev: str, k: int, **extra) -> None:
        doc = {"i": f.index, "ev": ev, "t": time.time(), "k": int(k), **extra}
        self.log.append(doc)
        best_effort("telling the coordinator of a fault event", self._pub.put, msgpack.packb(doc))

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

    def _run(self) -> None:
        todo = []      # (step, order, fault, "start"|"end", occurrence end)
        for f in self.plan.faults:
            if f.kind not in ("kill", "pause", "inject"):
                continue
            for a, b in occurrences(f, self.K):
                todo.append((a, 0, f, "start"))
                if b is not None and b < self.K:
                    todo.append((b, 1, f, "end"))
        todo.sort(key=lambda t: (t[0], t[1]))
        active_inject: list = []
        next_inject = 0.0
        while not self._stop.is_set():
            while todo:
                k_at, _, f, ev = todo[0]
                # a fault starts when its agent has done the step; ends when the fleet has
                k = self.step_of(f.agent if ev == "start" else None)
                if k < k_at:
                    break
                todo.pop(0)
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
        ch = self.procs[f.agent]
        pid = ch.p.pid
        if f.kind == "kill":
            if ev == "start":
                self._emit(f, "start", k, pid=pid)
                self.expected_exit.add(pid)
                self._down.add(f.agent)
                os.kill(pid, signal.SIGKILL)
            elif f.restart_after is not None or f.end is not None:
                new = self.restart_fn(f.agent)
                self.procs[f.agent] = new
                self._down.discard(f.agent)
                self._emit(f, "end", k, pid=new.p.pid, text="restarted with --rejoin")
        else:   # pause
            if ev == "start":
                self._emit(f, "start", k, pid=pid)
                self._down.add(f.agent)
                self.paused.add(pid)
                os.kill(pid, signal.SIGSTOP)
            else:
                os.kill(pid, signal.SIGCONT)
                self.paused.discard(pid)
                self._down.discard(f.agent)
                self._emit(f, "end", k, pid=pid)
