"""The switching coordinator of a fleet, its own process (`cornet coordinator SCENARIO`,
options and `main` in coordinator/runtime/coordinator_cmd.py).

It follows the scenario's switching signal and tells each agent its in-neighbours, ahead
of time; it serves every node its bundle (queryable cornet/<fleet>/bundle/...); it paces
a lockstep run (grant window) and starts a realtime one (common epoch); and it collects
the ground-truth telemetry, joins it by step and computes e_i = Ds x + Dw w + D0 x0
(coordinator/runtime/telemetry.py). The protocol is in docs/runtime.md:

    barrier   wait for the liveliness token of the leader and of every agent
    announce  ASSIGN (s, graph, neighbours) to agent i before step s; agent i subscribes
              and declares @cornet_lv/<fleet>/edge/<j>/<i>/<s mod R>; source j reports
              the tokens it sees in its PROGRESS: edge j->i is then routable at j
              (a PUT counted after the announcement: shared/edge_slots.py)
    lockstep  grant G = min(frontier + window, K - 1, s - 1 for the first switch s whose
              edges are not all confirmed); frontier = min last completed step of the
              live nodes (a node whose token disappears is dropped and reported)
    realtime  start at epoch t0 once the first switches are confirmed; later switches are
              announced `lookahead` steps ahead (CLOCK "horizon": announced through here);
              an unconfirmed switch reaching its step is counted (late_switches)
    resume    `--resume --journal FILE`: take over a running fleet whose coordinator died
              (docs/faults.md): what the journal holds (epoch, telemetry, injector reports),
              the telemetry the nodes' caches still hold, each node's step from PROGRESS;
              the assignment in force announced again, the schedule continued from there
              (coordinator/runtime/resume.py)
"""
from __future__ import annotations

import queue
import sys
import time

import msgpack
import zenoh
import zenoh.ext as zext

from shared import wire
from shared.besteffort import best_effort
from shared.bundle import to_bytes
from shared.edge_slots import NO_REPORT, parse_report
from shared.keys import COORDINATOR_ID, LEADER_ID, FleetKeys, node_ids, node_label, node_of_key, parse_alive
from coordinator.runtime.liveness import Liveness
from coordinator.runtime.announce import Announcements
from coordinator.runtime.faults import READY, FaultBook, plan_assignments
from coordinator.runtime.journal import Journal
from coordinator.runtime.live_switch import LiveSwitching
from coordinator.runtime.grant import DEFAULT_STALE, DEFAULT_TIMEOUT, DEFAULT_WINDOW, grant_due, grant_limit, ring_length
from coordinator.runtime.results import run_results, stopped_short
from coordinator.runtime.telemetry import TelemetryStore
from coordinator.runtime.telemetry_guard import TelemetryGuard

T_PROGRESS, T_REPORT, T_TELEM, T_LV, T_FAULT, T_SWITCH = range(6)
HORIZON_EVERY = 0.1        # s between two realtime CLOCK "horizon" messages
RESUME_LISTEN = 2.0        # s a resumed coordinator listens for the nodes before it takes over
STOP_DRAIN = 2.0           # s at most the coordinator waits for the last telemetry before "stop"



class Coordinator:
    def __init__(self, session, keys: FleetKeys, fleet, K: int, mode: str, window: int = DEFAULT_WINDOW,
                 timeout: float = DEFAULT_TIMEOUT, stale: int = DEFAULT_STALE, lookahead: int | None = None,
                 recorder=None, faults=None, record_every: int = 1, journal: Journal | None = None,
                 signer=None, report_keys: dict | None = None):
        self.s, self.keys, self.fleet, self.K, self.mode = session, keys, fleet, K, mode
        self.liveness = Liveness(report_keys, timeout)   # secure: tokens are hints (runtime/liveness.py)
        self.journal = journal
        self.signer = signer        # secure fleet: ASSIGN and CLOCK sealed (shared/signing.py)
        sc = fleet.scenario
        self.sc, self.dt, self.ids = sc, sc.dt, list(sc.agent_ids)
        self.window, self.timeout, self.stale = window, timeout, stale
        # a secure fleet signs every grant and every node verifies it: grants go out in
        # quanta of window / 2 steps (grant_due), and the reach is widened by a quantum so
        # that the fleet still runs `window` steps ahead of the slowest node
        self.quantum = max(1, window // 2) if signer is not None else 1
        self.reach = window + self.quantum - 1
        self.ring = ring_length(self.reach, stale)
        self.lookahead = lookahead if lookahead is not None else (window if mode == "lockstep"
                                                                   else max(20, int(round(0.2 / sc.dt))))
        self.rec = recorder
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.nodes = node_ids(self.ids)
        self.alive: set[int] = set()
        self.seen: set[int] = set()
        self.died: list[int] = []
        self.progress = {n: -1 for n in self.nodes}
        self.counters: dict[int, dict] = {}
        self.edges: dict[int, tuple] = {n: NO_REPORT for n in self.nodes}   # shared/edge_slots.py
        self.reports: dict[int, dict] = {}
        self.invalid = 0
        self.late_switches = 0
        self.faults = faults if faults else None
        self.plan = plan_assignments(fleet.schedule, self.ids, K, self.faults)
        self.book = FaultBook(self.faults, K, timeout, self.event)
        self.book.journal = journal
        self.rejoining: dict[int, int] = {}         # node -> J, until it reports step >= J
        self.report_step: dict[int, int] = {}       # node -> the last step its REPORT says it did
        self._last_rejoin_msg = 0.0
        self._realtime_k = 0
        self.ann = Announcements(self.plan, self.ids, self._send_assign, self.edges)
        self.tel = TelemetryStore(fleet, K, recorder, every=record_every)   # joined by step at the end
        self.tel_guard = TelemetryGuard(report_keys, self.tel.have)    # secure: tagged batches only
        A = fleet.agents
        q = self.inbox
        cb = lambda tag: (lambda smp: q.put((tag, str(smp.key_expr), smp.payload.to_bytes())))
        self._subs = [
            session.declare_subscriber(keys.progress_all, self.liveness.wrap(cb(T_PROGRESS))),
            session.declare_subscriber(keys.report_all, self.liveness.wrap(cb(T_REPORT))),
            # history: a resumed coordinator gets what the nodes' caches hold (agent/node.py)
            zext.declare_advanced_subscriber(session, keys.telemetry_all, self.tel_guard.wrap(cb(T_TELEM)),
                                             history=zext.HistoryConfig(detect_late_publishers=True)),
            session.liveliness().declare_subscriber(
                keys.alive_all, lambda smp: q.put((T_LV, str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT)),
                history=True),
            session.declare_subscriber(keys.faults, cb(T_FAULT)),
            session.declare_subscriber(keys.switch, cb(T_SWITCH)),
        ]
        self.live = LiveSwitching(self, session.declare_publisher(keys.switch_decision))
        self._bundles = {i: to_bytes(A[i]) for i in self.ids}
        self._bundles[LEADER_ID] = to_bytes(fleet.leader)
        if signer is not None:          # secure fleet: signed for its node and run (shared/signing.py)
            self._bundles = {n: signer.seal_bundle(keys.bundle(n), b) for n, b in self._bundles.items()}
        # one queryable for every bundle (a Zenoh queryable with a Python callback is a thread of
        # its own: one per node cost 1,001 threads and ~18 s of start-up at 1,000 agents)
        self._bundle_of_key = {keys.bundle(n): self._bundles[n] for n in self.nodes}
        self.bundle_queries_refused = 0         # queries for no node's exact bundle key: no reply
        self._qs = [session.declare_queryable(keys.bundle_all, self._serve)]
        self.pub_clock = session.declare_publisher(keys.clock)
        self.pub_assign = {i: session.declare_publisher(keys.assign(i)) for i in self.ids}
        self.token = session.liveliness().declare_token(keys.alive("coordinator"))
        self.grant = -1
        self.heard: set[int] = set()            # nodes whose PROGRESS arrived
        self.resuming = False
        self._t0_wall = None
        self._last_horizon = 0.0
        if recorder is not None:
            sch = fleet.schedule
            for s, g in sch.switch_steps(K):
                recorder.topology(s, g, self.experienced_edges(s, g))

    def experienced_edges(self, k: int, graph: str | None = None) -> list[tuple[int, int, float]]:
        """(parent, child, weight) of step k: the schedule's graph less the plan's removed edges."""
        from shared.faults import removed_edges
        sch = self.fleet.schedule
        g = graph or sch.graph_at(k)
        cut = removed_edges(self.faults, k) if self.faults else set()
        return [(j, i, a) for i in self.ids for j, a in sch.neighbours_in_graph(g, i)
                if (j, i) not in cut and (j, "*") not in cut]

    def _serve(self, query) -> None:
        data = self._bundle_of_key.get(str(query.key_expr))
        if data is None:
            self.bundle_queries_refused += 1
            return
        query.reply(query.key_expr, data)

    # ------------------------------------------------------------------ inbox
    def pump(self, timeout: float) -> None:
        try:
            item = self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait()
        except queue.Empty:
            item = None
        while item is not None:
            self._handle(item)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        for nid in self.liveness.silent(self.alive, self.reports):     # secure: lost, token or not
            self._lost(nid, f"silent for {self.liveness.silence:g} s (no authenticated PROGRESS)")
            self.publish_clock("lost", max(self.progress.get(nid, -1), 0), {"node": nid})

    def _handle(self, item) -> None:
        tag, key, data = item
        if tag == T_LV:
            a = parse_alive(key)
            if a is None or a[0] == "coordinator":
                return
            role, nid = a
            if nid not in self.progress or (role == "leader") != (nid == LEADER_ID):
                return
            if not self.liveness.token(nid, data):       # secure: a PUT is believed with a report
                return
            if data:
                self._believe(nid)
            else:
                self._lost(nid, "liveliness token gone")
            return
        if tag == T_SWITCH:
            self.live.command(data)
            return
        if tag == T_FAULT:
            try:
                doc = msgpack.unpackb(data)
                if not isinstance(doc, dict) or not isinstance(doc.get("i"), int):
                    raise ValueError
            except Exception:
                self.invalid += 1
                return
            if doc.get("ev") == READY:        # the injector reaches every node (repeated until step 0)
                self.book.injector_ready = True
                return
            if self.journal is not None:
                self.journal.append("fault", data)
            text = self.book.injector_event(doc)
            if text:
                self.event(text, "WARN")
            return
        nid = node_of_key(key)
        if nid is None or nid not in self.progress:
            self.invalid += 1
            return
        try:
            if tag == T_TELEM:
                self.tel.add(nid, data)
                if self.journal is not None:
                    self.journal.append("tel", nid, data)
            elif tag == T_PROGRESS:
                msg = wire.decode_progress(data, nid)
                body = msg.counters
                self.heard.add(nid)
                self.progress[nid] = max(self.progress[nid], msg.step)
                self.counters[nid] = body
                J = self.rejoining.get(nid)
                if J is not None and msg.step >= J - 1 and nid in self.alive:
                    del self.rejoining[nid]
                    self.book.note("rejoined", nid, time.time(), msg.step)
                    self.event(f"{node_label(nid)} is back in step with the fleet "
                               f"(at step {msg.step})")
                self.edges[nid] = parse_report(body)
                if self.liveness.heard(nid, body):
                    self._believe(nid)
                elif self.liveness.reported_back(nid, self.died) and nid not in self.alive:
                    self.event(f"{node_label(nid)} reports again after it was lost (step {msg.step}): "
                               f"believed alive by its PROGRESS, before or without its liveliness token")
                    self._believe(nid)
            elif tag == T_REPORT:
                msg = wire.decode_progress(data, nid, wire.REPORT)
                if nid not in self.reports and stopped_short(self.mode, self.K, msg.step):
                    self.event(f"{node_label(nid)} stopped at step {msg.step} of {self.K}: the run is "
                               f"incomplete", "ERROR")
                self.reports[nid] = msg.counters
                self.report_step[nid] = msg.step
                self.progress[nid] = max(self.progress[nid], msg.step)
                if self.liveness.heard(nid):
                    self._believe(nid)
        except (wire.Invalid, TypeError, ValueError):
            self.invalid += 1

    def _believe(self, nid: int) -> None:
        if nid in self.alive:
            return
        self.alive.add(nid)
        if nid in self.seen and nid in self.died:
            self.rejoin(nid)
        self.seen.add(nid)

    def _lost(self, nid: int, why: str) -> None:
        if nid in self.alive:
            self.alive.discard(nid)
            if nid not in self.reports:
                self.died.append(nid)
                self.book.note("lost", nid, time.time(), self.progress.get(nid, -1))
                self.rejoining.pop(nid, None)
                self.event(f"{node_label(nid)} lost ({why}) after step {self.progress.get(nid, -1)}", "ERROR")

    # ------------------------------------------------------------------ live switching
    def switching_report(self) -> dict:
        """The signal the fleet experienced (trace rows) and the live commands."""
        return self.live.report()

    def event(self, text: str, level: str = "INFO") -> None:
        print(f"cornet coordinator: {text}", file=sys.stderr, flush=True)
        if self.rec is not None:
            best_effort("logging an event to the recording", self.rec.event,
                        max(0, min(self.progress.values())), text, level)

    # ------------------------------------------------------------------ resume (takeover.py)
    def _took_over(self, k: int) -> None:
        if self.resuming:
            self.resuming = False
            self.book.resumed.append((time.time(), int(k)))

    def publish_horizon(self, h: int, force: bool = False) -> None:
        """Realtime: every switch with s <= h has been announced (agent/horizon.py)."""
        now = time.monotonic()
        if force or now - self._last_horizon > HORIZON_EVERY:
            self._last_horizon = now
            self.publish_clock("horizon", h)

    # ------------------------------------------------------------------ barrier
    def wait_nodes(self, wait: float, injector: bool = False) -> None:
        """Every node alive; with `injector` (cornet run's fault injector enacts kills, pauses
        or bad samples of the plan), also the injector's report that it reaches every node:
        it acts on the nodes' PROGRESS and tells this coordinator what it did, so a fleet
        started before its links are up would have a fault enacted late or never (a kill whose
        report is lost holds the fleet 3 x --timeout s). An injector not ready within `wait` s
        is logged (WARN) and the fleet goes on, as a fault hold is released."""
        deadline = time.monotonic() + wait
        while not set(self.nodes) <= self.alive:
            if time.monotonic() > deadline:
                missing = sorted(set(self.nodes) - self.alive)
                raise TimeoutError(f"nodes {missing} (0 = leader) not alive after {wait:g} s")
            self.pump(0.05)
        while injector and not self.book.injector_ready:
            if time.monotonic() > deadline:
                self.event(f"the fault injector did not report every node reached within {wait:g} s: "
                           f"the fleet goes on", "WARN")
                return
            self.pump(0.05)

    def _send_assign(self, i: int, s: int, graph: str, nbrs: tuple) -> None:
        self._put(self.pub_assign[i], self.keys.assign(i),
                  wire.encode(wire.ASSIGN, COORDINATOR_ID, s, graph, [[j, a] for j, a in nbrs]))

    def _put(self, pub, key: str, data: bytes) -> None:
        """Publish a control message, sealed with the coordinator's key in a secure fleet."""
        pub.put(data if self.signer is None else self.signer.seal(key, data))

    def first_unconfirmed(self) -> int | None:
        return self.ann.first_unconfirmed(self.alive, self.liveness.confirmed(self.edges))

    # ------------------------------------------------------------------ rejoin
    def rejoin(self, n: int) -> None:
        """Node n is alive again after it was lost (restarted, or resumed after a pause): it
        continues at step J (lockstep: the first step not granted yet; realtime: a lookahead
        ahead of the clock). It and every agent hearing it get their assignment in force at
        J again, so the readiness barrier re-confirms the edges touching n before J is
        granted; the other nodes treat n as absent for steps < J."""
        J = self.grant + 1 if self.mode == "lockstep" else self._realtime_k + self.lookahead
        self.died.remove(n)
        self.book.note("back", n, time.time(), J)
        self.rejoining[n] = J
        self.progress[n] = max(self.progress[n], J - 1)
        self.ann.rejoin(n, J)
        self.send_rejoin(only=n)
        self.event(f"{node_label(n)} alive again: rejoins at step {J}")

    def send_rejoin(self, only: int | None = None) -> None:
        """The rejoin message of every rejoining node, every 0.2 s; `only`: node n's at once
        (a host of 250 agents back at once is 250 messages, not 250 x 250)."""
        now = time.monotonic()
        if only is None and (not self.rejoining or now - self._last_rejoin_msg < 0.2):
            return
        if only is None:
            self._last_rejoin_msg = now
        for n, J in ([(only, self.rejoining[only])] if only is not None else self.rejoining.items()):
            self.publish_clock("rejoin", J, {**self.start_info(self._t0_wall), "agent": n, "step": J})

    def fault_events(self, k: int) -> None:
        """Log each planned fault boundary once the fleet has reached it (summary + recording)."""
        for step, f, ev in self.book.due(k):
            self.event(f"fault {f.index + 1} {'starts' if ev == 'start' else 'ends'} at step {step}: {f.describe()}",
                       "WARN" if ev == "start" else "INFO")
            if self.rec is not None and f.kind in ("drop_link", "partition", "kill", "pause"):
                best_effort("logging the experienced topology to the recording", self.rec.topology,
                            step, self.fleet.schedule.graph_at(step), self.experienced_edges(step))

    def publish_clock(self, cmd: str, k: int, arg=None) -> None:
        self._put(self.pub_clock, self.keys.clock, wire.encode(wire.CLOCK, COORDINATOR_ID, k, cmd, arg))

    def start_info(self, t0: float | None = None) -> dict:
        return {"mode": self.mode, "steps": self.K, "dt": self.dt, "ring": self.ring, "timeout": self.timeout,
                "stale": self.stale, "t0": t0, "linger": 10.0}

    # ------------------------------------------------------------------ runs
    first_grant_wall = None

    def run_lockstep(self) -> float:
        self.ann.until(self.lookahead)
        if self.journal is not None and not self.resuming:
            self.journal.append("start", {"mode": self.mode, "steps": self.K, "t0": None})
        self.publish_clock("start", 0, self.start_info())
        t_start = None
        last_start = time.monotonic()
        while True:
            live = [n for n in self.nodes if n in self.alive and n not in self.reports]
            if not live and all(n in self.reports or n in self.died for n in self.nodes):
                break
            frontier = min((self.progress[n] for n in live), default=self.K)
            self.ann.until(frontier + self.reach + self.lookahead)
            self.fault_events(frontier)
            self.send_rejoin()
            g = grant_limit(frontier, self.reach, self.K, self.first_unconfirmed(),
                            self.book.hold(frontier, self.died))
            if grant_due(g, self.grant, frontier, self.quantum) or (self.resuming and g >= self.grant):
                if t_start is None and g >= 0:
                    t_start = time.monotonic()
                    self.first_grant_wall = time.time()      # cornet run: launch to first step
                self.grant = g
                self.publish_clock("grant", g)
                self._took_over(g)
                self.ann.forget_before(g + 1)
            now = time.monotonic()
            if now - last_start > 0.25:   # repeated: a late subscriber still gets start and grant
                last_start = now
                if self.grant < self.K - 1:
                    self.publish_clock("start", 0, self.start_info())
                    self.publish_clock("grant", self.grant)
            self.pump(0.01)
        return time.monotonic() - (t_start or time.monotonic())

    def run_realtime(self, lead: float = 0.5) -> float:
        if self.resuming:          # the epoch of the run taken over (from the journal)
            t0_wall = self._t0_wall
            t0 = time.monotonic() + (t0_wall - time.time())
        else:
            self.ann.until(self.lookahead)
            t_conf = time.monotonic() + 10.0
            while self.first_unconfirmed() is not None and time.monotonic() < t_conf:
                self.pump(0.01)
            t0_wall = time.time() + lead
            t0 = time.monotonic() + lead
            self._t0_wall = t0_wall
            if self.journal is not None:
                self.journal.append("start", {"mode": self.mode, "steps": self.K, "t0": t0_wall})
        info = self.start_info(t0_wall)
        if not self.resuming:
            self.publish_clock("start", 0, info)
            self.event(f"realtime run starts: step 0 at wall time {t0_wall:.3f} (epoch time.time())")
        dt, K = self.dt, self.K
        k = self._realtime_k if self.resuming else 0
        end = t0 + K * dt + 10.0
        last_start = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= t0 + k * dt and k < K:
                k = min(K, int((now - t0) / dt) + 1)
                self._realtime_k = k
                # an assignment planned for a step already passed (a stalled or resumed
                # coordinator) comes into force a quarter lookahead ahead, for every agent alike
                self.ann.until(k + self.lookahead, floor=k + max(1, self.lookahead // 4))
                self.publish_horizon(k + self.lookahead, force=self.resuming)
                self._took_over(k)
                self.fault_events(k)
                s = self.first_unconfirmed()
                while s is not None and s <= k:
                    self.late_switches += 1
                    self.event(f"switch at step {s} reached before its edges were confirmed", "WARN")
                    self.ann.give_up(s)
                    s = self.first_unconfirmed()
                self.ann.forget_before(k)
            self.send_rejoin()
            if k < 1 and now - last_start > 0.1:
                last_start = now
                self.publish_clock("start", 0, info)
            if all(n in self.reports or n in self.died or n not in self.alive for n in self.nodes) and k >= K:
                break
            if now > end:
                break
            nxt = t0 + k * dt if k < K else now + 0.05
            self.pump(max(0.0005, min(0.05, nxt - time.monotonic())))
        return K * dt

    def stop(self) -> None:
        """Take in what is still in flight, then tell every node to stop: at least 0.2 s, and
        until the last row of every node that reported has arrived (a node's batches arrive
        in order), at most STOP_DRAIN s - a loaded machine delivers the last batches late."""
        now = time.monotonic()
        t_min, t_end = now + 0.2, now + STOP_DRAIN
        while now < t_end:
            self.pump(0.02)
            now = time.monotonic()
            if now >= t_min and all(self.tel.have[n][self.progress[n]] for n in self.reports
                                    if 0 <= self.progress[n] < self.K):
                break
        for _ in range(3):
            self.publish_clock("stop", self.K)
            time.sleep(0.02)

    # ------------------------------------------------------------------ results
    def results(self, wall: float) -> dict:
        return run_results(self, wall)

    def save(self, path: str) -> None:
        self.tel.save(path)
