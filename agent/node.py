"""What the agent and the leader processes share: the Zenoh session, one inbox, the
coordinator's clock (start, grant, stop, rejoin), liveliness, the source side of the
readiness barrier (edge tokens seen) and progress reports; fetching a bundle.

Callbacks only queue; the node's own loop handles the inbox. Every inbox item, here and
in the coordinator, has one layout, (tag, source, data): source is where it came from (the
sending node's id, or the key expression), data the payload (liveliness: True for a put,
False for a delete). T_OUT (src node, payload), T_ASSIGN (agent id, payload), T_CLOCK (0, payload),
T_LV (key expression, put?).
"""
from __future__ import annotations

import argparse
import queue
import sys
import time

import zenoh

from shared import wire
from shared.bundle import MAX_BUNDLE_BYTES, BundleError, from_bytes
from shared.reader import read_bytes
from shared.cli_args import positive_float
from shared.errors import ScenarioError
from shared.edge_slots import EdgeSightings
from shared.keys import FleetKeys, node_label, parse_alive, parse_edge_token
from shared.peek import peek_step
from shared.out_mac import COORDINATOR, TELEMETRY, put_tagged
from agent.adapters import network_adapter_refusal
from agent.counters import Counters
from agent.loop import grant_wait_over
from agent.zenoh_io import add_zenoh_args

T_OUT, T_ASSIGN, T_CLOCK, T_LV = range(4)
PROGRESS_EVERY = 0.02        # s between two unforced PROGRESS messages with news (step or edges)
PROGRESS_REPEAT = 0.5        # s between two unforced PROGRESS messages without news (progress_due)
WAIT_REPORT_STEPS = 8        # a hosted node's new step is news this many steps past its last report (has_news)
TELEMETRY_CACHE_STEPS = 1 << 14   # steps of telemetry a node keeps for a resumed coordinator
DEFAULT_WAIT = 30.0          # s to wait for the coordinator (bundle, start, rejoin; and a lost one)


def progress_due(since: float, news: bool, force: bool = False) -> bool:
    """Whether an unforced PROGRESS goes out `since` s after the last one: with news (a new
    step done, or an edge token seen or gone: what the coordinator's frontier and readiness
    barrier wait for) after PROGRESS_EVERY, without news only as a repeat every
    PROGRESS_REPEAT (a sample lost on the way; a secure coordinator's silence rule, >= 2 s).
    A waiting node repeated an unchanged PROGRESS every 20 ms: 1,000 agents waiting for a
    grant sent the coordinator 50,000 a second, its peers' queues to it stayed full for
    Zenoh's 5 s block limit and Zenoh closed their transports (every agent "lost")."""
    return force or since > PROGRESS_REPEAT or (news and since > PROGRESS_EVERY)


def has_news(reported: tuple | None, done: int, version: int, hosted: bool) -> bool:
    """Whether a node's PROGRESS has news for the coordinator (progress_due). `reported`:
    (step, edge sightings version) of its last PROGRESS. New edge sightings: always news (the
    readiness barrier waits for them). A new step: news for a lone node; for a hosted one
    only WAIT_REPORT_STEPS or more past its last report. A host reports every 16 steps
    anyway (agent/host.py), so with the grant window of 32 the slowest host never waits for
    a grant and the frontier never needs a waiting host's report; 500 hosted agents that
    reported at every grant wait sent the coordinator 38,350 PROGRESS in 200 steps. A report
    held back here goes out within PROGRESS_REPEAT all the same."""
    if reported is None or reported[1] != version:
        return True
    return done - reported[0] >= (WAIT_REPORT_STEPS if hosted else 1)


def parse_token(key: str) -> tuple | None:
    """A liveliness key: ("edge", src, dst, slot), ("alive", role, id), or None (not cornet's).
    Parsed once per change (a host hands the result to its agents, agent/host.py)."""
    e = parse_edge_token(key)
    if e is not None:
        return ("edge", *e)
    a = parse_alive(key)
    return None if a is None else ("alive", *a)


class Node:
    """Session, inbox, clock messages, liveliness and progress of one node (see module doc)."""

    role = "agent"

    def __init__(self, session: zenoh.Session, keys: FleetKeys, node_id: int, run_mode: str, host=None):
        self.s = session
        self.keys = keys
        self.id = node_id
        self.run_mode = run_mode
        self.lockstep = run_mode == "lockstep"
        self.host = host          # agent/host.py: one session, inbox and clock for several agents
        self.inbox: queue.SimpleQueue = host.inbox if host is not None else queue.SimpleQueue()
        self.handle_item = host.dispatch if host is not None else self.handle
        self.c = Counters()
        self.grant = -1
        self.started = False
        self.stopped = False
        self.start_info: dict = {}
        self.coordinator_alive = False
        self.coordinator_back_at = 0.0      # time.monotonic() its token last came back
        self.out_edges = EdgeSightings()                # (dst, slot) tokens seen, with PUT counts
        self.done = -1                                  # last completed step
        self.rejoin_to: int | None = None               # coordinator: "continue at step J"
        self.horizon: int | None = None                 # realtime: the schedule is announced through here
        # a lost coordinator is waited for this long before a lockstep node gives up (--wait):
        # `cornet coordinator --resume` takes the fleet over meanwhile (docs/faults.md)
        self.coordinator_wait = DEFAULT_WAIT
        self._last_progress = 0.0
        self._progress_mark = None                      # (done, edge sightings version) last reported
        self.hosted = host is not None
        self.verifier = None        # secure fleet: ASSIGN and CLOCK verified (shared/signing.py)
        self.out_send = None        # secure fleet: receiver -> key of its OUT edge (shared/out_mac.py)
        self.out_recv = None        # source -> key of its OUT edge to this node
        self.report_key = None      # secure fleet: key of this node's PROGRESS / REPORT to the coordinator
        self._report_seq = 0
        cc = zenoh.CongestionControl.BLOCK if self.lockstep else zenoh.CongestionControl.DROP
        q = self.inbox
        # subscribers first, liveliness token last: whoever sees the token knows these
        # subscriptions are registered (declarations travel in order on a link)
        self._subs = [] if host is not None else [      # a host subscribes once for all its agents
            session.declare_subscriber(keys.clock, control_sample(self, T_CLOCK, 0, keys.clock, q, self.c.bad)),
            session.liveliness().declare_subscriber(
                keys.alive_all, lambda smp: q.put((T_LV, str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT)),
                history=True),
        ]
        self.pub_out = session.declare_publisher(keys.out(node_id), congestion_control=cc,
                                                 express=not self.lockstep)
        self.tel_batch = getattr(host, "tel_batch", wire.TELEMETRY_BATCH)     # steps a telemetry sample
        self.pub_tel = telemetry_publisher(session, keys.telemetry(node_id), cc, self.tel_batch)
        self.pub_progress = session.declare_publisher(keys.progress(node_id))

    def declare_alive(self) -> None:
        self.token = self.s.liveliness().declare_token(self.keys.alive(self.role, self.id))

    # ------------------------------------------------------------------ messages
    def handle(self, item) -> None:
        tag, src, data = item
        if tag == T_OUT:
            self.on_out(src, data)
        elif tag == T_CLOCK:
            try:
                self.on_clock(wire.decode_clock(self._verified(self.keys.clock, data)))
            except wire.Invalid as exc:
                self.c.bad(exc.reason)
        elif tag == T_LV:
            self.on_liveliness(src, data)
        elif tag == T_ASSIGN:
            try:
                data = self._verified(self.keys.assign(self.id), data)
            except wire.Invalid as exc:
                self.c.bad(exc.reason)
                return
            self.on_assign(data)

    def _verified(self, key: str, data: bytes) -> bytes:
        """The inner message of a signed control message (secure fleet); else `data`."""
        return data if self.verifier is None else self.verifier.open(key, data)

    def on_clock(self, msg: wire.Clock) -> None:
        cmd, val = msg.cmd, msg.arg
        if cmd == "grant":
            if msg.step > self.grant:
                self.grant = msg.step
        elif cmd == "start" and isinstance(val, dict) and not self.started:
            self.start_info = val
            self.started = True
        elif cmd == "stop":
            self.stopped = True
        elif cmd == "horizon":
            if self.horizon is None or msg.step > self.horizon:
                self.horizon = msg.step
        elif cmd == "lost" and isinstance(val, dict):
            n = val.get("node")          # the coordinator's verdict (signed): node n is gone
            if type(n) is not int:
                self.c.bad("decode")
            elif n != self.id:
                self.on_dead(n)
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

    def on_liveliness(self, key: str, put: bool) -> None:
        self.on_token(parse_token(key), put)

    def on_token(self, tok: tuple | None, put: bool) -> None:
        """A liveliness change, parsed once (`parse_token`): an edge token naming this node as
        source (the readiness barrier's report), or a node's own token."""
        if tok is None:
            return
        if tok[0] == "edge":
            _, src, dst, slot = tok
            if src == self.id:
                self.out_edges.seen(dst, slot, put)
            return
        _, role, nid = tok
        if role == "coordinator":
            if put and not self.coordinator_alive:
                self.coordinator_back_at = time.monotonic()     # loop.grant_wait_over
            self.coordinator_alive = put
        elif not put:
            self.on_dead(nid)
        elif self.report_key is None:   # secure: a token is a hint, a node comes back by the signed rejoin
            self.on_alive(nid)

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
        handle = self.handle_item
        handle(item)
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return True
            handle(item)

    def _body(self) -> dict:
        body = self.c.as_dict()
        body["edges"] = self.out_edges.report()
        body["edge_epoch"] = self.out_edges.epoch
        return body

    def news(self) -> bool:
        return has_news(self._progress_mark, self.done, self.out_edges.version, self.hosted)

    def progress(self, force: bool = False) -> None:
        now = time.monotonic()
        if progress_due(now - self._last_progress, self.news(), force):
            self._last_progress, self._progress_mark = now, (self.done, self.out_edges.version)
            self.put_report(self.pub_progress, wire.encode(wire.PROGRESS, self.id, self.done, self._body()))

    def put_report(self, pub, data: bytes) -> None:
        """A PROGRESS or REPORT, tagged for the coordinator in a secure fleet: what it
        believes a node alive and ready by (coordinator/runtime/liveness.py)."""
        if self.report_key is None:
            pub.put(data)
        else:           # numbered (the wall clock in ns, strictly increasing): a replay is refused
            from shared.out_mac import report_attachment
            self._report_seq = max(self._report_seq + 1, time.time_ns())
            pub.put(data, attachment=report_attachment(self.report_key, data, self._report_seq))

    def put_telemetry(self, data: bytes) -> None:
        """A telemetry batch (shared/wire.py TelemetryBatch), tagged for the coordinator under
        this node's report key in a secure fleet: what the coordinator stores and records."""
        put_tagged(self.pub_tel, data, None if self.report_key is None else {COORDINATOR: self.report_key},
                   TELEMETRY)

    def _wait_until(self, ready, wait: float, what: str, peers=()) -> None:
        """Handle messages until `ready()`, reporting PROGRESS (with the confirmed out-edges
        the coordinator's readiness barrier waits for) of this node and of its `peers`: the
        other agents of a host, whose messages this node's pump handles too."""
        deadline = time.monotonic() + wait
        while not ready():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.role} {self.id}: no {what} from the coordinator within {wait:g} s")
            self.pump(0.02)
            self.progress()
            for p in peers:
                p.progress()

    def wait_rejoin(self, wait: float, peers=()) -> None:
        """A restarted node: wait for the coordinator's "rejoin" (step J and the start info)."""
        self._wait_until(lambda: self.rejoin_to is not None, wait, "rejoin", peers)

    def wait_routes(self, wait: float) -> bool:
        """A restarted node, before its rejoin step: wait (at most `wait` s) until its output
        has a route to a subscriber (Zenoh matching status). Its edge tokens may have been
        seen through another peer's liveliness history before the receivers' links to the
        new process are up; a sample published then is lost, and a lockstep receiver would
        wait it out and count the edge absent. True once matched."""
        deadline = time.monotonic() + wait
        while not self.pub_out.matching_status.matching:
            if time.monotonic() > deadline:
                return False
            self.pump(0.01)
            self.progress()
        return True

    def wait_start(self, wait: float, peers=()) -> None:
        self._wait_until(lambda: self.started, wait, "start", peers)

    def wait_grant(self, k: int, timeout: float, peers=()) -> bool:
        """Lockstep: block until the coordinator grants step k. False on stop, after `timeout`
        s without a grant from a coordinator that is alive, or after `coordinator_wait` s
        (--wait) without one: a lost coordinator may be resumed (docs/faults.md).
        `peers`: the other agents of a host (one inbox), whose progress is reported meanwhile."""
        t_last = time.monotonic()
        for n in (self, *peers):       # at once if there is news (has_news)
            n.progress(force=n.news())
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
            for p in peers:
                p.progress()
            now = time.monotonic()
            if self.grant != g:
                t_last = now
            elif grant_wait_over(now, max(t_last, self.coordinator_back_at), timeout, self.coordinator_wait,
                                 self.coordinator_alive):
                print(f"cornet {node_label(self.id)}: no grant of step {k} for {now - t_last:.1f} s "
                      f"(the coordinator {'is there' if self.coordinator_alive else 'is lost'}): stopping",
                      file=sys.stderr, flush=True)
                return False
        return True

    def finish(self, wait: float, peers=()) -> None:
        """Report (REPORT, repeated) until the coordinator says stop, for at most `wait` s
        (the start info's linger) - also while no coordinator is there: a resumed
        coordinator still needs the report (docs/faults.md). `peers`: the other agents of a
        host, reported alongside."""
        reports = []
        for n in (self, *peers):
            n.progress(force=True)
            reports.append((n, n.s.declare_publisher(n.keys.report(n.id)), n._body()))
        now = time.monotonic()
        deadline, last = now + wait, 0.0
        while not self.stopped and now < deadline:
            if now - last > 0.2:     # repeated until the coordinator says stop
                for n, pub, body in reports:
                    n.put_report(pub, wire.encode(wire.REPORT, n.id, n.done, body))
                last = now
            self.pump(0.05)
            now = time.monotonic()

    def realtime_clock(self):
        """(t0 on time.monotonic(), dt) from the start message (wall epoch, NTP across hosts)."""
        t0_wall = float(self.start_info["t0"])
        return time.monotonic() + (t0_wall - time.time()), float(self.start_info["dt"])


def telemetry_publisher(session: zenoh.Session, key: str, cc, batch: int = wire.TELEMETRY_BATCH):
    """The telemetry publisher: a Zenoh advanced publisher whose cache keeps the last
    TELEMETRY_CACHE_STEPS steps of batches, so that a coordinator started with --resume
    (whose advanced subscriber asks for history) gets what was sent while no coordinator
    listened (docs/faults.md). Needs timestamping (agent.zenoh_io.make_config turns it on);
    a session configured without it gets a plain publisher, and says so."""
    import zenoh.ext as zext
    n = -(-TELEMETRY_CACHE_STEPS // batch)          # samples of `batch` steps each
    try:
        return zext.declare_advanced_publisher(session, key, congestion_control=cc,
                                               cache=zext.CacheConfig(max_samples=n), publisher_detection=True)
    except zenoh.ZError as exc:
        import sys
        print(f"cornet: telemetry without a cache ({exc}); a resumed coordinator misses what it did not hear",
              file=sys.stderr)
        return session.declare_publisher(key, congestion_control=cc)


# --------------------------------------------------------------------------- bundles
def fetch_bundle(session: zenoh.Session, keys: FleetKeys, node: int, wait: float, missing_ok: bool = False,
                 plant: str | None = None, verifier=None, refused: list | None = None):
    """Ask the coordinator's queryable for a bundle, retrying until `wait` s have passed
    (then an error, or None with `missing_ok`). `plant`: this node's own --plant; a served
    bundle naming another adapter than the built-in ones is refused without it
    (agent/adapters.py network_adapter_refusal).

    `verifier` (a secure fleet's shared/signing.py Verifier): every reply must be the
    coordinator's signature of this node's bundle in this run; any other reply (a member or a
    router answering the query) is refused, appended to `refused` once per distinct reply
    (the caller counts it as invalid "bundle"), said on stderr, and the node keeps waiting
    for the genuine one. Every
    queryable is asked and every reply read (no consolidation), so a rogue reply neither
    hides the genuine one nor is taken for it."""
    deadline = time.monotonic() + wait
    key = keys.bundle(node)
    refused = [] if refused is None else refused
    told: set = set()
    while True:
        genuine = None
        for reply in session.get(key, timeout=1.0, target=zenoh.QueryTarget.ALL,
                                 consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is None:
                continue
            data = reply.ok.payload.to_bytes()
            if verifier is not None:
                try:
                    data = verifier.open_bundle(key, data)
                except wire.Invalid as exc:
                    rid = reply.replier_id
                    who = f"zenoh id {getattr(rid, 'zid', rid)}" if rid is not None else "an unknown replier"
                    seen = (who, exc.reason, hash(data))
                    if seen not in told:          # the same reply again at a retry is not counted again
                        told.add(seen)
                        refused.append((who, exc.reason))
                        print(f"cornet node {node}: refused a bundle served at {key} by {who}: {exc.reason} "
                              f"({exc}); waiting for the coordinator's", file=sys.stderr)
                    continue
            if genuine is not None:               # the genuine one again (another path): read once
                continue
            try:
                b = from_bytes(data)
            except BundleError as exc:
                raise ScenarioError(f"bundle from {key} does not decode: {exc}") from None
            why = network_adapter_refusal(getattr(b, "adapter", None), plant, f"node {node}: the bundle served at {key}")
            if why:
                raise ScenarioError(why)
            genuine = b
        if genuine is not None:
            return genuine
        if time.monotonic() > deadline:
            if missing_ok:
                return None
            more = f" ({len(refused)} refused replies)" if refused else ""
            raise ScenarioError(f"no bundle at {key} within {wait:g} s{more}: is the coordinator "
                                f"of fleet {keys.fleet!r} running and reachable?")
        time.sleep(0.1)


def control_sample(holder, tag: int, src, key: str, q, count):
    """The subscriber callback of a signed control key (CLOCK, ASSIGN): in a secure fleet
    (`holder.verifier`, read at each sample) a replayed envelope is refused here, in the
    Zenoh thread, by its sequence number alone (shared/signing.py Verifier.stale: no decode,
    no signature, not queued) and counted with `count("replay")`; anything else is queued
    as (tag, src, payload) for the full check."""
    def cb(smp):
        data = smp.payload.to_bytes()
        v = holder.verifier
        if v is not None and v.stale(key, data):
            count("replay")
            return
        q.put((tag, src, data))
    return cb


def out_keys(args, nodes) -> dict:
    """{node: (send keys, recv keys)} for the nodes this process runs, from --out-keys FILE
    or, in a secure process, the key file of its --pki directory when there is one ({}
    without either: OUT is then bound to its sender by TLS and the ACL only); an unreadable
    file is a ScenarioError."""
    from shared.out_mac import load_keys
    path = key_file(args)
    if not path:
        return {}
    try:
        send, recv = load_keys(path)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return {n: (send.get(n, {}), recv.get(n, {})) for n in nodes}


def key_file(args) -> str | None:
    """This process's link key file: --out-keys FILE, else out-macs.key of its --pki
    directory when there is one (shared/out_mac.py), else None."""
    from pathlib import Path
    from shared.out_mac import KEY_FILE
    path = getattr(args, "out_keys", None)
    if not path and getattr(args, "pki", None) and (Path(args.pki) / KEY_FILE).exists():
        path = str(Path(args.pki) / KEY_FILE)
    return path or None


def link_keys(args, kind: str) -> dict[int, bytes]:
    """Part `kind` ("plant", "progress") of this process's key file ({} without one): the
    plant links of its agents, the keys of its nodes' reports (shared/out_mac.py)."""
    from shared.out_mac import load_link_keys
    path = key_file(args)
    if not path:
        return {}
    try:
        return load_link_keys(path, kind)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def out_sample(node, j: int, q, key: bytes | None, me: int):
    """The subscriber callback of node's OUT subscription to j: with an edge key, a sample
    whose tag for `me` does not verify is counted ("mac") and dropped here, in the Zenoh
    thread, before it is queued."""
    if node.out_recv is None:
        return lambda smp: q.put((T_OUT, j, smp.payload.to_bytes()))
    from shared.out_mac import attachment_of, verify
    seen = SeenSteps()

    def cb(smp):
        data = smp.payload.to_bytes()
        k = peek_step(data)
        why = seen.refuse(k)              # cheapest first: a step already taken (a replay)
        if why is None and (key is None or not verify(attachment_of(smp), me, key, data)):
            why = "mac"
        if why is not None:
            node.c.bad(why)
            return
        seen.took(k)
        q.put((T_OUT, j, data))
    return cb


class SeenSteps:
    """The steps lately taken from one source (a ring of `size`), for refusing a replayed
    sample by its step alone (shared/peek.py), before its tag is checked and before it is
    decoded: a source publishes each step once (a rejoin goes on at a later step), so a
    step taken already, or older than the ring, is a replay ("replay": refused control, a
    run above --max-rejected fails). A sample whose step does not peek goes the full way."""

    def __init__(self, size: int = 64):
        self.ring = [-1] * size
        self.hi = -1

    def refuse(self, k: int | None) -> str | None:
        """The reason to refuse a sample of step k (shared/peek.py peek_step), or None."""
        if k is None or k < 0:
            return None
        if k <= self.hi - len(self.ring) or self.ring[k % len(self.ring)] == k:
            return "replay"
        return None

    def took(self, k: int | None) -> None:
        if k is not None and k >= 0:
            self.ring[k % len(self.ring)] = k
            self.hi = max(self.hi, k)


def load_bundle_file(path: str):
    """A bundle file (outside data: size, then shapes and values checked by from_bytes)."""
    data = read_bytes(path, "bundle file", MAX_BUNDLE_BYTES)
    try:
        return from_bytes(data)
    except BundleError as exc:
        raise ScenarioError(f"bundle file {path} does not decode: {exc}") from None


def add_node_args(p: argparse.ArgumentParser) -> None:
    add_zenoh_args(p)
    p.add_argument("--bundle", metavar="FILE", help="bundle file (cornet design --bundle DIR); "
                   "default: ask the coordinator's queryable cornet/<fleet>/bundle/...")
    p.add_argument("--wait", type=positive_float, default=DEFAULT_WAIT,
                   help=f"seconds to wait for the coordinator (default {DEFAULT_WAIT:g})")
    p.add_argument("--out-keys", metavar="FILE", help="secure fleet: this process's OUT edge keys "
                   "(shared/out_mac.py; default: out-macs.key of the --pki directory, which cornet run --secure "
                   "writes): every OUT sent carries a tag per receiver, every OUT heard must carry one for this node")
