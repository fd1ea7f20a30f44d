"""`--plant zenoh`: the agent's side of a plant process (agent/plant_process.py).

measure(k) (the first waits up to `startup` s for the plant's liveliness token):
    lockstep - wait for meas[k]; after RESEND s of silence send the last command again (or
        a request, step -1, before the first): a sample lost or published before this
        subscriber existed costs a retry, never a deadlock. No meas[k] within `timeout` s,
        or the plant's liveliness token gone: the plant is lost (False).
    realtime - wait for meas[k] until WAIT_FRACTION of the period has passed, then use the
        newest measurement of a step in [k - meas_stale, k]; none: False (the agent applies
        its `on_plant_loss` action, docs/plants.md). A measurement older than k is counted.
actuate(k, u): publish cmd(k, u) (the plant holds it); hold(k, u): a period passed
    unexecuted (lockstep: the same as actuate; realtime: nothing, the plant holds u).
truth(): the plant's (x, w) sent with the measurement used, or None if it sends none.

Bad samples are counted by reason (shared/wire.py) and dropped. numpy, msgpack, zenoh only.
"""
from __future__ import annotations

import queue
import time

import numpy as np
import zenoh

from shared import wire
from shared.bundle import AgentBundle
from shared.errors import ScenarioError
from shared.out_mac import CMD as _CMD, put_tagged

RESEND = 0.2            # s of silence before a lockstep command is sent again
WAIT_FRACTION = 0.5     # realtime: how long into the period meas[k] is waited for
_MEAS, _LV = 0, 1


def newest_within(steps: np.ndarray, k: int, stale: int) -> int:
    """The newest step k' in [k - stale, k] whose measurement is in the ring `steps`
    (slot k' % len(steps) holds step k'), or -1: the realtime freshness rule."""
    H = len(steps)
    for kk in range(k, max(k - stale, 0) - 1, -1):
        if steps[kk % H] == kk:
            return kk
    return -1


class ZenohPlant:
    def __init__(self, bundle: AgentBundle, options):
        if options.session is None or options.keys is None:
            raise ScenarioError("plant adapter 'zenoh' needs the agent's Zenoh session (it runs in `cornet agent`)")
        b = bundle
        self.b, self.o, self.id = b, options, b.agent_id
        self.lockstep = options.run_mode == "lockstep"
        self.stale = int(options.meas_stale)
        H = self.H = max(4, self.stale + 2)
        self.steps = np.full(H, -1, dtype=np.int64)
        self.ys, self.yd = np.zeros((H, b.p1)), np.zeros((H, b.p2))
        self.tr = np.zeros((H, b.n + b.q))
        self.has_truth = np.zeros(H, dtype=bool)
        self._ys, self._yd, self._tr = np.zeros(b.p1), np.zeros(b.p2), np.zeros(b.n + b.q)
        self.x, self.w = np.zeros(b.n), np.zeros(b.q)
        self._truth_ok = False
        self.lo = 0
        self.alive: bool | None = None           # the plant's token: unknown / present / gone
        self.received = self.repeats = self.resent = self.older = 0
        self.invalid = dict.fromkeys(wire.REASONS, 0)
        s, keys = options.session, options.keys
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        q = self.inbox
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self.key = options.link_key      # secure fleet: the plant link's key (shared/out_mac.py)
        self._tag_keys = None if self.key is None else {self.id: self.key}   # put_tagged's
        self._subs = [
            s.declare_subscriber(keys.plant_meas(self.id), self._meas_sample(q)),
            s.liveliness().declare_subscriber(keys.plant_alive(self.id),
                                              lambda smp: q.put((_LV, smp.kind == zenoh.SampleKind.PUT)),
                                              history=True),
        ]
        self.pub = s.declare_publisher(keys.plant_cmd(self.id), congestion_control=cc, express=not self.lockstep)
        self.last_cmd = wire.encode_plant_cmd(self.id, -1, None)
        self.requested = False
        self.lost_reason = ""

    # ------------------------------------------------------------------ messages
    def _meas_sample(self, q):
        """The measurement subscriber's callback. With a plant link key: cheapest first, a
        step already here is a repeat (the plant's own resend, or a replay) dropped by its
        step alone (shared/peek.py); then a sample without a valid tag of the link is
        refused ("mac", counted at the agent: part of the run's refused total); only then
        queued. Without a key: queued as it is."""
        if self.key is None:
            return lambda smp: q.put((_MEAS, smp.payload.to_bytes()))
        from shared.out_mac import MEAS, attachment_of, verify
        from shared.peek import peek_step
        key, me, steps, H = self.key, self.id, self.steps, self.H
        bad = self.o.bad or (lambda r: self.invalid.__setitem__(r, self.invalid[r] + 1))

        def cb(smp):
            data = smp.payload.to_bytes()
            k = peek_step(data)
            if k is not None and k >= 0 and steps[k % H] == k:
                self.repeats += 1
                return
            if not verify(attachment_of(smp), me, key, data, MEAS):
                bad("mac")
                return
            q.put((_MEAS, data))
        return cb

    def _put(self, data: bytes) -> None:
        """A command (or request) to the plant, tagged for the plant link in a secure fleet."""
        put_tagged(self.pub, data, self._tag_keys, _CMD)

    def _handle(self, item) -> None:
        tag, val = item
        if tag == _LV:
            self.alive = val
            return
        b = self.b
        try:
            k, truth = wire.decode_plant_meas(val, self.id, b.p1, b.p2, b.n + b.q, self._ys, self._yd, self._tr)
        except wire.Invalid as exc:
            self.invalid[exc.reason] += 1
            return
        slot = k % self.H
        if k < self.lo or self.steps[slot] == k:
            self.repeats += 1            # a repeat of what was already here (or no longer needed)
            return
        if k >= self.lo + self.H:
            self.invalid["ahead"] += 1
            return
        self.steps[slot] = k
        self.ys[slot], self.yd[slot] = self._ys, self._yd
        self.has_truth[slot] = truth
        if truth:
            self.tr[slot] = self._tr
        self.received += 1

    def _pump(self, timeout: float) -> None:
        try:
            self._handle(self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait())
        except queue.Empty:
            return
        while True:
            try:
                self._handle(self.inbox.get_nowait())
            except queue.Empty:
                return

    # ------------------------------------------------------------------ protocol
    def measure(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> bool:
        self.lo = k - self.stale
        got = self._wait_lockstep(k) if self.lockstep else self._wait_realtime(k)
        if got < 0:
            self._truth_ok = False
            return False
        slot = got % self.H
        y_s[:], y_d[:] = self.ys[slot], self.yd[slot]
        self._truth_ok = bool(self.has_truth[slot])
        if self._truth_ok:
            self.x[:], self.w[:] = self.tr[slot, :self.b.n], self.tr[slot, self.b.n:]
        if got != k:
            self.older += 1
        return True

    def wait_ready(self, wait: float) -> bool:
        """Wait (at most `wait` s) until the plant process's liveliness token is seen."""
        deadline = time.monotonic() + wait
        while self.alive is not True:
            now = time.monotonic()
            if now > deadline:
                return False
            self._pump(min(0.05, deadline - now))
        return True

    def _wait_lockstep(self, k: int) -> int:
        if self.alive is None and not self.wait_ready(float(self.o.startup)):
            return -1
        if not self.requested:
            self._put(self.last_cmd)          # the request: "send meas of your step"
            self.requested = True
        now = time.monotonic()
        t_end, t_resend = now + float(self.o.timeout), now + RESEND
        slot = k % self.H
        while self.steps[slot] != k:
            if self.alive is False or now > t_end:
                self.lost_reason = ("its liveliness token went" if self.alive is False
                                    else f"silent for {float(self.o.timeout):g} s")
                return -1
            if now > t_resend:
                self._put(self.last_cmd)
                self.resent += 1
                t_resend = now + RESEND
            self._pump(min(0.05, max(t_end - now, 0.0)))
            now = time.monotonic()
        return k

    def _wait_realtime(self, k: int) -> int:
        t0, dt = self.o.clock
        until = t0 + (k + WAIT_FRACTION) * dt
        slot = k % self.H
        self._pump(0)
        while self.steps[slot] != k:
            now = time.monotonic()
            if now >= until:
                break
            self._pump(until - now)
        return newest_within(self.steps, k, self.stale)

    def actuate(self, k: int, u: np.ndarray) -> None:
        self.last_cmd = wire.encode_plant_cmd(self.id, k, u)
        self._put(self.last_cmd)

    def hold(self, k: int, u: np.ndarray) -> None:
        """Period k passed unexecuted with u held: a lockstep plant is stepped (it is driven
        by its agent), a realtime one holds u by itself (nothing to send)."""
        if self.lockstep:
            self.actuate(k, u)

    def truth(self):
        return (self.x, self.w) if self._truth_ok else None

    def counters(self) -> dict:
        return {"plant_received": self.received, "plant_repeats": self.repeats, "plant_resent": self.resent,
                "plant_older": self.older, "plant_invalid": sum(self.invalid.values())}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
