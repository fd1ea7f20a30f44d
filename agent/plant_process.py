"""`cornet plant --id I`: agent I's plant as its own process, on the far side of the boundary.

It holds the ground truth (x, w) and the plant effects (agent/plant.py), and talks to its
agent over two keys (docs/plants.md):

    cornet/<fleet>/agent/<i>/plant/meas   plant -> agent  (k, y_s, y_d, [x, w])
    cornet/<fleet>/agent/<i>/plant/cmd    agent -> plant  (k, u)        (k = -1: a request)

lockstep (the plant is driven by its agent, a request/response over pub/sub):
    cmd(k, u) with k the plant's current step: apply u for step k, publish meas[k+1];
    a repeated cmd(k - 1) or a request: publish meas[k] again (the agent resends after a
    silence, so a lost or early sample costs a retry, never a deadlock); the noise of
    meas[k] is drawn once, so the run equals `cornet simulate` bit for bit. A cmd(k') from
    ahead (a restarted agent rejoining at k' + 1): the plant first runs steps k..k'-1 with
    its u held (it kept physical time), then applies it.
realtime (the plant keeps physical time on its own clock, from the start message's t0):
    at t0 + k dt it samples and publishes meas[k]; a cmd takes effect at the sub-step of
    dt / bundle.substeps in which it arrives (exact ZOH over each sub-step, matrices from
    the bundle: no scipy here) and is held; the sensor-to-actuator latency of step k is the
    arrival time of cmd(k) minus the sampling time of meas[k], on this process's clock.

Liveliness token @cornet_lv/<fleet>/plant/<i>: the agent sees the plant go. At the end it
publishes its counters and latency figures on .../plant/stats (and prints them with --json).
"""
from __future__ import annotations

import argparse
import queue
import sys
import time

import numpy as np
import zenoh

from shared import wire
from shared.bundle import AgentBundle
from shared.errors import ScenarioError
from shared.keys import FleetKeys

from .adapters import AdapterOptions, open_plant
from .plant import SimulatedPlant
from .zenoh_io import add_zenoh_args, make_config
from shared import json_out
from shared.out_mac import MEAS as _MEAS, put_tagged

T_CMD, T_CLOCK, T_LV = range(3)
LAT_CAP = 1 << 20          # latency samples kept (preallocated)


class PlantCounters:
    __slots__ = ("commands", "requests", "repeats", "skipped", "late", "overruns", "invalid")

    def __init__(self):
        self.commands = 0       # commands applied
        self.requests = 0       # measurement requests answered
        self.repeats = 0        # measurements published again (a repeated command)
        self.skipped = 0        # lockstep: steps run with u held because a command came from ahead
        self.late = 0           # realtime: cmd(k) arrived after period k had ended
        self.overruns = 0       # realtime: periods this process could not sample on time
        self.invalid = dict.fromkeys(wire.REASONS, 0)

    def bad(self, reason: str) -> None:
        self.invalid[reason] = self.invalid.get(reason, 0) + 1

    def as_dict(self) -> dict:
        return {"commands": self.commands, "requests": self.requests, "repeats": self.repeats, "skipped": self.skipped,
                "late": self.late, "overruns": self.overruns, "invalid": sum(self.invalid.values()),
                "invalid_by_reason": {k: v for k, v in self.invalid.items() if v}}


# what the lockstep plant does with a command of step kc when it is at step k
REQUEST, APPLY, REPEAT, OLD, AHEAD = "request", "apply", "repeat", "old", "ahead"


def lockstep_action(kc: int, k: int) -> str:
    """The lockstep plant's rule (module docstring): a request (kc = -1) or a repeat of the
    last command (kc = k - 1) -> publish meas[k] again; kc = k -> apply and publish meas[k+1];
    kc > k (a rejoined agent) -> run steps k..kc-1 with u held, then apply; older -> drop."""
    if kc == -1:
        return REQUEST
    if kc == k:
        return APPLY
    if kc == k - 1:
        return REPEAT
    return OLD if kc < k else AHEAD


def latency_stats(lat_s: np.ndarray) -> dict:
    """p50 / p99 / max of sensor-to-actuator latencies (seconds in, milliseconds out)."""
    if lat_s.size == 0:
        return {"samples": 0}
    p50, p99 = np.percentile(lat_s, [50, 99])
    return {"samples": int(lat_s.size), "p50_ms": 1e3 * float(p50), "p99_ms": 1e3 * float(p99),
            "max_ms": 1e3 * float(lat_s.max())}


class PlantServer:
    """The plant of one agent behind its two keys. Lockstep: any local adapter (sim, mujoco,
    a user's); realtime: the exact ZOH plant with sub-steps (sim) or, for another adapter,
    u applied at the next period boundary."""

    def __init__(self, session: zenoh.Session, keys: FleetKeys, bundle: AgentBundle, run_mode: str,
                 spec: str | None = None, link_key: bytes | None = None):
        b = bundle
        self.s, self.keys, self.b, self.id = session, keys, b, b.agent_id
        self.run_mode = run_mode
        self.lockstep = run_mode == "lockstep"
        self.spec = spec or b.adapter or "sim"
        if self.spec == "zenoh":
            raise ScenarioError("the plant process cannot itself be a zenoh plant (use sim, "
                                "mujoco:FILE.xml or MODULE:FACTORY)")
        self.c = PlantCounters()
        self.verifier = None        # secure fleet: the clock's signature checked (shared/signing.py)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.started = self.stopped = False
        self.start_info: dict = {}
        self.k = 0                                   # the plant's current step
        self.y_s, self.y_d = np.zeros(b.p1), np.zeros(b.p2)
        self.u = np.zeros(b.m)                       # the input held
        self._u_in = np.zeros(b.m)
        self.truth = np.zeros(b.n + b.q)
        self.last_meas = b""
        self.lat = np.zeros(LAT_CAP)
        self.nlat = 0
        q = self.inbox
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        self.key = link_key          # secure fleet: the plant link's key (shared/out_mac.py)
        self._tag_keys = None if self.key is None else {self.id: self.key}   # put_tagged's
        self._subs = [
            session.declare_subscriber(keys.plant_cmd(self.id), self._cmd_sample(q)),
            session.declare_subscriber(keys.clock, self._clock_sample(q)),
        ]
        self.pub_meas = session.declare_publisher(keys.plant_meas(self.id), congestion_control=cc,
                                                  express=not self.lockstep)
        self.token = session.liveliness().declare_token(keys.plant_alive(self.id))

    # ------------------------------------------------------------------ messages
    def _cmd_sample(self, q):
        """Commands: with a plant link key, one without a valid tag of the link is refused
        here ("mac", counted; shared/out_mac.py) before it is queued. A replayed genuine
        command is the agent's own resend to the plant's rules (lockstep: a repeat answered
        with the measurement again; older: "old_step"), so it is left to them."""
        if self.key is None:
            return lambda smp: q.put((T_CMD, time.monotonic(), smp.payload.to_bytes()))
        from shared.out_mac import CMD, attachment_of, verify
        key, me = self.key, self.id

        def cb(smp):
            t, data = time.monotonic(), smp.payload.to_bytes()
            if not verify(attachment_of(smp), me, key, data, CMD):
                self.c.bad("mac")
                return
            q.put((T_CMD, t, data))
        return cb

    def _clock_sample(self, q):
        """The clock: a replayed envelope refused by its sequence number alone (shared/signing.py
        Verifier.stale), before it is queued."""
        def cb(smp):
            data = smp.payload.to_bytes()
            v = self.verifier
            if v is not None and v.stale(self.keys.clock, data):
                self.c.bad("replay")
                return
            q.put((T_CLOCK, 0.0, data))
        return cb

    def _put_meas(self, data: bytes) -> None:
        """A measurement, tagged for the plant link in a secure fleet."""
        put_tagged(self.pub_meas, data, self._tag_keys, _MEAS)

    def _clock(self, data: bytes) -> None:
        try:
            if self.verifier is not None:        # secure fleet: the coordinator's signature
                data = self.verifier.open(self.keys.clock, data)
            msg = wire.decode(data, wire.CLOCK, -1)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return
        if msg[4] == "start" and isinstance(msg[5], dict) and not self.started:
            self.start_info, self.started = msg[5], True
        elif msg[4] == "stop":
            self.stopped = True

    def _next(self, timeout: float):
        """The next inbox item within `timeout` s (clock messages handled here), or None."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                tag, t, data = self.inbox.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                return None
            if tag == T_CLOCK:
                self._clock(data)
                if self.stopped:
                    return None
                continue
            return t, data

    def _decode_cmd(self, data: bytes) -> int | None:
        try:
            return wire.decode_plant_cmd(data, self.id, self.b.m, self._u_in)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return None

    def _publish(self, k: int, plant) -> None:
        """Sample the plant for step k and publish meas[k] (kept for a repeat)."""
        plant.measure(k, self.y_s, self.y_d)
        tr = plant.truth()
        if tr is not None:
            x, w = tr
            self.truth[:self.b.n] = x
            self.truth[self.b.n:] = w
        self.last_meas = wire.encode_plant_meas(self.id, k, self.y_s, self.y_d, None if tr is None else self.truth)
        self._put_meas(self.last_meas)

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self, idle: float) -> None:
        """Serve commands until stop, or `idle` s without any."""
        plant = open_plant(self.spec, self.b, AdapterOptions(run_mode="lockstep"))
        try:
            self._publish(0, plant)
            while not self.stopped:
                item = self._next(idle)
                if item is None:
                    return
                kc = self._decode_cmd(item[1])
                if kc is None:
                    continue
                act = lockstep_action(kc, self.k)
                if act == REQUEST:
                    self.c.requests += 1
                    self._put_meas(self.last_meas)
                elif act == APPLY:
                    self._apply(plant, kc)
                elif act == REPEAT:
                    self.c.repeats += 1
                    self._put_meas(self.last_meas)
                elif act == OLD:
                    self.c.bad("old_step")
                else:               # the agent went on without us (a rejoin): keep time, u held
                    while self.k < kc:
                        plant.actuate(self.k, self.u)
                        self.c.skipped += 1
                        self.k += 1
                    self._apply(plant, kc)
        finally:
            plant.close()

    def _apply(self, plant, kc: int) -> None:
        self.u[:] = self._u_in
        plant.actuate(kc, self.u)
        self.c.commands += 1
        self.k += 1
        self._publish(self.k, plant)

    # ------------------------------------------------------------------ realtime
    def run_realtime(self, K: int) -> None:
        b = self.b
        t0_wall = float(self.start_info["t0"])
        dt = float(self.start_info["dt"])
        t0 = time.monotonic() + (t0_wall - time.time())
        exact = self.spec == "sim"
        if exact:
            plant, S = SimulatedPlant(b, fine=True), int(b.substeps)
        else:
            plant, S = open_plant(self.spec, b, AdapterOptions(run_mode="realtime")), 1
        h = dt / S
        sample_t = np.zeros(64)                 # sampling time of meas[k], slot k % 64
        sample_k = np.full(64, -1, dtype=np.int64)
        last_cmd = -1
        adapter = _SubstepView(plant) if exact else plant
        k = 0
        while k < K and not self.stopped:
            start = t0 + k * dt
            now = time.monotonic()
            while now < start:                  # the period's start: sleep, taking commands
                item = self._next(start - now)
                if item is not None:
                    last_cmd = self._take(item, last_cmd, k - 1, sample_k, sample_t)
                now = time.monotonic()
            if now > start + dt:                # this process was not running: keep physical time
                missed = min(int((now - start) / dt), K - k)
                for kk in range(k, k + missed):
                    if exact:
                        for _ in range(S):
                            plant.actuate(self.u)
                    else:
                        plant.actuate(kk, self.u)
                self.c.overruns += missed
                k += missed
                continue
            self._publish(k, adapter)
            sample_t[k % 64], sample_k[k % 64] = now, k
            j = 0                               # sub-steps of period k done
            end = start + dt
            while True:
                now = time.monotonic()
                if now >= end or self.stopped:
                    break
                item = self._next(end - now)
                if item is None:
                    continue
                t_arr = item[0]
                if exact:                       # the held u up to the sub-step the command arrived in
                    at = min(S, int((t_arr - start) / h) + 1)
                    while j < at:
                        plant.actuate(self.u)
                        j += 1
                last_cmd = self._take(item, last_cmd, k, sample_k, sample_t)
            if exact:
                while j < S:
                    plant.actuate(self.u)
                    j += 1
            else:
                plant.actuate(k, self.u)
            k += 1
            self.k = k
        if not exact:
            plant.close()

    def _take(self, item, last_cmd: int, k: int, sample_k, sample_t) -> int:
        """A command arrived at item[0] during period k: hold its u (the newest wins) and
        record its sensor-to-actuator latency. Returns the newest command step."""
        t_arr, data = item
        kc = self._decode_cmd(data)
        if kc is None or kc == -1:
            return last_cmd
        if kc <= last_cmd:
            self.c.bad("old_step")
            return last_cmd
        if kc > k:
            self.c.bad("ahead")
            return last_cmd
        self.u[:] = self._u_in
        self.c.commands += 1
        if kc < k:
            self.c.late += 1
        if sample_k[kc % 64] == kc and self.nlat < LAT_CAP:
            self.lat[self.nlat] = t_arr - sample_t[kc % 64]
            self.nlat += 1
        return kc

    def stats(self) -> dict:
        return {"agent": self.id, "mode": self.run_mode, "adapter": self.spec, "steps": self.k,
                **self.c.as_dict(), "latency": latency_stats(self.lat[:self.nlat])}

    def finish(self) -> dict:
        doc = self.stats()
        self.s.put(self.keys.plant_stats(self.id), json_out.dumps(doc).encode())
        return doc


class _SubstepView:
    """The fine (sub-step) plant seen through the adapter protocol, for sampling only."""

    def __init__(self, plant: SimulatedPlant):
        self.p = plant

    def measure(self, k, y_s, y_d):
        self.p.measure(y_s, y_d)
        return True

    def truth(self):
        return self.p.x, self.p.w


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    p = argparse.ArgumentParser(prog="cornet plant", description="run one agent's plant as its own process")
    p.add_argument("--id", type=int, required=True, help="agent id (as in the scenario)")
    add_zenoh_args(p)
    p.add_argument("--bundle", metavar="FILE", help="bundle file; default: ask the coordinator's queryable")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the coordinator (default 30)")
    p.add_argument("--plant", metavar="SPEC", default=None,
                   help="what this process runs: sim (default: the scenario's adapter), mujoco:FILE.xml, MODULE:FACTORY")
    p.add_argument("--idle", type=float, default=30.0, help="lockstep: exit after this many s without a command")
    p.add_argument("--json", action="store_true", help="print the final counters and latency figures as JSON")
    return p


def main(argv: list[str]) -> int:
    from .node import fetch_bundle, link_keys, load_bundle_file
    p = build_parser()
    args = p.parse_args(argv)
    keys = FleetKeys(args.fleet)
    conf = make_config(args)
    from .secure_io import setup as setup_secure
    secure = setup_secure(args, f"plant/{args.id}", conf)    # role plant/<i>: its meas and cmd keys only
    refused: list = []
    with zenoh.open(conf) as session:
        bundle = (load_bundle_file(args.bundle) if args.bundle
                  else fetch_bundle(session, keys, args.id, args.wait, plant=args.plant,
                                    verifier=secure and secure.verifier, refused=refused))
        if not isinstance(bundle, AgentBundle) or bundle.agent_id != args.id:
            raise ScenarioError(f"bundle is not agent {args.id}'s")
        srv = PlantServer(session, keys, bundle, args.run_mode, args.plant,
                          link_key=link_keys(args, "plant").get(args.id))
        srv.verifier = secure and secure.verifier
        for _ in refused:
            srv.c.bad("bundle")
        try:
            if srv.lockstep:
                srv.run_lockstep(args.idle)
            else:
                deadline = time.monotonic() + args.wait
                while not srv.started and not srv.stopped:
                    if time.monotonic() > deadline:
                        print(f"cornet plant {args.id}: no start from the coordinator within {args.wait:g} s",
                              file=sys.stderr)
                        return 3
                    srv._next(0.05)
                if srv.started:
                    srv.run_realtime(int(srv.start_info["steps"]))
        except KeyboardInterrupt:       # stopped by its launcher: what it did is still reported
            print(f"cornet plant {args.id}: interrupted at step {srv.k}", file=sys.stderr, flush=True)
        doc = srv.finish()
        if args.json:
            print(json_out.dumps(doc), flush=True)
        else:
            lat = doc["latency"]
            extra = (f", sensor-to-actuator latency p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms"
                     if lat.get("samples") else "")
            print(f"cornet plant {args.id}: {doc['steps']} steps, {doc['commands']} commands{extra}",
                  file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
