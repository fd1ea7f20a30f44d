"""`cornet host --agents LIST`: several agents in one process, one Zenoh session.

Each hosted agent is an `AgentNode` (agent/process.py) with its own keys, publishers,
liveliness token and edge tokens, so the coordinator and remote agents cannot tell it from
a lone `cornet agent`. What the host shares among them:

- one inbox and one dispatcher (items keep the layout (tag, source, data); OUT samples go
  to every hosted agent subscribed to the source, ASSIGN to its agent, CLOCK and
  liveliness to all), one clock subscriber and one liveliness subscriber;
- one subscriber per *remote* source (`allowed_origin=REMOTE`), however many hosted
  agents hear it;
- values between co-hosted agents travel in memory: the encoded OUT sample is handed to
  the co-hosted readers as it is published; every sample (in memory or remote) is decoded
  and validated once (`wire.decode_out`, the same function a lone agent uses) and then
  each reader's table applies its own rules (`NeighbourTable.receive_decoded`: old /
  ahead / duplicate; stale and admissibility at collection), so every receive rule
  applies unchanged; a reader is handed only what it is subscribed to, as Zenoh would;
- the loop. Lockstep: all agents at the same step k run their first half (measure,
  observe, publish) before any runs its second half (collect r_j[k - delay], advance), so
  co-hosted values never wait; agents at different steps (a rejoin at different J) run the
  lowest step first. Realtime: one deadline t0 + k dt for all (agent/loop.py).

The result equals `cornet simulate` bit for bit in lockstep: every agent runs the same
AgentStep on the same values in the same summation order; only the transport differs.
"""
from __future__ import annotations

import queue
import sys
from pathlib import Path

import numpy as np
import zenoh

from shared import wire
from shared.bundle import AgentBundle
from shared.cli_args import check_rerun_sink, int_in
from shared.errors import ScenarioError
from shared.keys import FleetKeys
from agent import loop
from agent.counters import Counters
from agent.node import (T_ASSIGN, T_CLOCK, T_LV, T_OUT, add_node_args, control_sample, fetch_bundle, link_keys, load_bundle_file,
                        out_keys, out_sample, parse_token)
from agent.process import DEFAULT_MEAS_STALE, PLANT_LOST_EXIT, AgentNode, NonFinite, PlantLost, prepare_run
from agent.zenoh_io import make_config, open_session


def parse_agent_list(text: str) -> list[int]:
    """"1,2,5-9" -> [1, 2, 5, 6, 7, 8, 9] (in the order given). An agent listed twice, an
    empty item, a reversed range or a non-positive id is a ScenarioError naming it."""
    out: list[int] = []
    for item in text.split(","):
        item = item.strip()
        lo, sep, hi = item.partition("-")
        try:
            a, b = (int(lo), int(hi)) if sep else (int(item), int(item))
        except ValueError:
            raise ScenarioError(f"--agents {text!r}: {item!r} is not an id or a range A-B") from None
        if a < 1 or b < a:
            raise ScenarioError(f"--agents {text!r}: {item!r} is not a range of agent ids >= 1")
        for i in range(a, b + 1):
            if i in out:
                raise ScenarioError(f"--agents {text!r}: agent {i} is listed twice")
            out.append(i)
    return out


def format_agent_list(ids) -> str:
    """The inverse of parse_agent_list, with runs as ranges: [1, 2, 3, 7] -> "1-3,7"."""
    from shared.names import id_ranges
    return ",".join(id_ranges(ids))


BIG_HOST = 100      # hosted agents from which telemetry goes in 64-step samples (AgentHost)
HOST_REPORT_EVERY = 16   # steps between a lockstep host's reports of every agent (< the grant window, 32)


class AgentHost:
    """The shared session side of several AgentNodes (see the module doc)."""

    def __init__(self, session: zenoh.Session, keys: FleetKeys, bundles: list[AgentBundle], run_mode: str,
                 plant: str | None = None, meas_stale: int = 2, plant_keys: dict | None = None):
        self.s, self.keys = session, keys
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.readers: dict[int, list[AgentNode]] = {}      # source -> hosted agents subscribed to it
        self._remote: dict[int, object] = {}               # remote source -> its one subscriber
        self._buf: dict[int, np.ndarray] = {}               # p2 -> decode buffer (no allocation per sample)
        self.verifier = None        # secure fleet: ASSIGN and CLOCK verified once here (shared/signing.py)
        self.all: list = []
        # a large lockstep host batches 64 steps per telemetry sample (else 16): the coordinator's
        # Zenoh computes each received sample's route against all its resources (docs/runtime.md,
        # "1,000 agents"); not below BIG_HOST agents, where the larger samples cost more memory
        # (+77 MB coordinator, +27 MB a host at 100 agents in hosts of 25) than they save
        self.tel_batch = 4 * wire.TELEMETRY_BATCH if len(bundles) >= BIG_HOST and run_mode == "lockstep" \
            else wire.TELEMETRY_BATCH
        q = self.inbox
        self._subs = [
            session.declare_subscriber(keys.clock, control_sample(self, T_CLOCK, 0, keys.clock, q, self._bad_all)),
            session.liveliness().declare_subscriber(
                keys.alive_all, lambda smp: q.put((T_LV, str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT)),
                history=True),
        ]
        self.local = {b.agent_id for b in bundles}
        self.nodes: dict[int, AgentNode] = {}
        for b in bundles:
            self.nodes[b.agent_id] = AgentNode(session, keys, b, run_mode, plant=plant, meas_stale=meas_stale,
                                               host=self, plant_key=(plant_keys or {}).get(b.agent_id))
        self.all = list(self.nodes.values())

    def _bad_all(self, reason: str) -> None:
        """A refused clock message: each agent counts it, as lone agents do."""
        for n in self.all:
            n.c.bad(reason)

    # ------------------------------------------------------------------ routing
    def dispatch(self, item) -> None:
        tag, src, data = item
        if tag == T_OUT:
            self.deliver(src, data)
        elif tag == T_ASSIGN:
            if self.verifier is not None:    # a secure host verifies once, its agents take the inner message
                try:
                    item = (tag, src, self.verifier.open(self.keys.assign(src), data))
                except wire.Invalid as exc:
                    self.nodes[src].c.bad(exc.reason)
                    return
            self.nodes[src].handle(item)     # decoded as a lone agent does
        elif tag == T_LV:
            # parsed once; an edge token concerns its source only (the agents' own tokens: all)
            tok = parse_token(src)
            if tok is None:
                return
            if tok[0] == "edge":
                n = self.nodes.get(tok[1])
                if n is not None:
                    n.on_token(tok, data)
                return
            for n in self.all:
                n.on_token(tok, data)
        elif tag == T_CLOCK:
            if self.verifier is not None:
                try:
                    item = (tag, src, self.verifier.open(self.keys.clock, data))
                except wire.Invalid as exc:
                    for n in self.all:       # each agent counts it, as lone agents do
                        n.c.bad(exc.reason)
                    return
            try:            # decoded once for all (250 decodes per grant cost a 250-agent host its time)
                msg = wire.decode_clock(item[2])
            except wire.Invalid as exc:
                self._bad_all(exc.reason)
                return
            for n in self.all:
                n.on_clock(msg)

    def subscribe(self, node: AgentNode, j: int) -> None:
        self.readers.setdefault(j, []).append(node)
        if j not in self.local and j not in self._remote:
            self._declare_remote(j, node)

    def _declare_remote(self, j: int, node: AgentNode) -> None:
        # secure fleet: checked against the tag of the agent subscribing first (the key of
        # edge j -> node is known to j and node only, shared/out_mac.py)
        self._remote[j] = self.s.declare_subscriber(
            self.keys.out(j), out_sample(node, j, self.inbox, (node.out_recv or {}).get(j), node.id),
            allowed_origin=zenoh.Locality.REMOTE)         # co-hosted sources come in memory

    def resubscribe(self, j: int) -> None:
        """The one subscription to remote source j declared again (a hosted agent found it
        silent, agent/neighbours.py resubscribe_due); co-hosted sources come in memory."""
        sub = self._remote.pop(j, None)
        if sub is None:
            return
        sub.undeclare()
        self._declare_remote(j, self.readers[j][0])

    def unsubscribe(self, node: AgentNode, j: int) -> None:
        r = self.readers.get(j, [])
        if node in r:
            r.remove(node)
        if not r and j in self._remote:
            self._remote.pop(j).undeclare()

    def deliver(self, src: int, data: bytes) -> None:
        """An OUT sample of `src` (remote, or a hosted agent publishing now) to every hosted
        agent subscribed to it: decoded and validated once per output width p2, then each
        reader's table applies its own rules (old, ahead, duplicate) and counters."""
        readers = self.readers.get(src)
        if not readers:
            return
        done: dict[int, tuple] = {}
        for n in readers:
            p2 = n.nt.p2
            got = done.get(p2)
            if got is None:
                buf = self._buf.get(p2)
                if buf is None:
                    buf = self._buf[p2] = np.zeros(p2)
                try:
                    got = (wire.decode_out(data, src, p2, buf), buf)
                except wire.Invalid as exc:
                    got = (None, exc.reason)
                done[p2] = got
            k, v = got
            if k is None:
                n.c.bad(v)
            else:
                n.nt.receive_decoded(src, k, v)

    def drop(self, node: AgentNode) -> None:
        """A hosted agent stops (its own state non-finite): its tokens go, as its process would."""
        for _, tok in list(node.tokens.values()):
            tok.undeclare()
        node.tokens.clear()
        node.token.undeclare()
        for r in self.readers.values():
            if node in r:
                r.remove(node)

    # ------------------------------------------------------------------ waiting
    def wait(self, rejoin: bool, wait: float) -> None:
        for n in self.all:   # one inbox: the first wait handles everybody's clock too
            peers = [p for p in self.all if p is not n]      # and reports everybody's edges
            n.wait_rejoin(wait, peers) if rejoin else n.wait_start(wait, peers)

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self, K: int, timeout: float, k0: dict[int, int]) -> dict[int, int]:
        """Every hosted agent from its k0 to K - 1; the lowest step first, each step as two
        halves (publish for all, then collect and advance for all). Returns {agent: status}."""
        status = {}
        for n in self.all:
            n.begin_lockstep(timeout, k0[n.id])
        k = {n.id: k0[n.id] for n in self.all}
        active = [n for n in self.all if k[n.id] < K]
        gtimeout = loop.GRANT_TIMEOUTS * timeout
        while active:
            km = min(k[n.id] for n in active)
            batch = [n for n in active if k[n.id] == km]
            lead = batch[0]
            if lead.grant < km and not lead.wait_grant(km, gtimeout, peers=[n for n in active if n is not lead]):
                break                                        # stop, or the coordinator is lost
            run = []
            for n in batch:
                if n.rejoin_to is not None:                  # paused and the fleet went on
                    J, n.rejoin_to = n.rejoin_to, None
                    if J > km:
                        n._jump(km, J)
                        k[n.id] = J
                        continue
                run.append(n)
            for n in list(run):
                try:
                    n.publish_lockstep(km)
                except (NonFinite, PlantLost) as exc:
                    self._fail(n, exc, status, active, run)
            for n in run:
                n.complete_lockstep(km)
                k[n.id] = km + 1
            if km % HOST_REPORT_EVERY == HOST_REPORT_EVERY - 1 and self.all:
                self.all[0].pump(0)
                for n in run:
                    n.progress(force=True)
            active = [n for n in active if k[n.id] < K]
        return status

    def _fail(self, n: AgentNode, exc: Exception, status: dict, *lists) -> None:
        """A lone agent would exit (4: own state non-finite, PLANT_LOST_EXIT: no measurement):
        this one leaves the fleet, its tokens going as its process's would; the others go on."""
        print(f"cornet host: agent {n.id}: error: {exc}", file=sys.stderr, flush=True)
        status[n.id] = 4 if isinstance(exc, NonFinite) else PLANT_LOST_EXIT
        if isinstance(exc, PlantLost):
            n.progress(force=True)
        n.tel.flush()
        n.tel_m.flush()
        self.drop(n)
        self.all.remove(n)
        for lst in lists:
            if n in lst:
                lst.remove(n)

    # ------------------------------------------------------------------ realtime
    def run_realtime(self, K: int, stale: int, k0: dict[int, int]) -> dict[int, int]:
        """One deadline t0 + k dt for every hosted agent (agent/loop.py), from the latest k0."""
        for n in self.all:
            n.begin_realtime(stale, k0[n.id])
        status: dict[int, int] = {}
        group = _Group(self)

        def execute(k):
            for n in list(self.all):
                try:
                    n._execute_realtime(k)
                except (NonFinite, PlantLost) as exc:
                    self._fail(n, exc, status)

        def skip(k, late):
            for n in self.all:
                n._skip_realtime(k, late)
                n.c.overruns += late

        def settle():
            for n in self.all:
                n._settle_realtime()
        if self.all:
            loop.run_realtime(group, K, execute, skip, settle, max(k0.values()))
        return status

    # ------------------------------------------------------------------ end
    def finish(self, wait: float) -> None:
        """REPORT of every hosted agent, repeated until the coordinator says stop (Node.finish)."""
        if self.all:
            self.all[0].finish(wait, peers=self.all[1:])


class _Group:
    """What agent/loop.run_realtime asks of a node, for all agents of a host at once."""

    def __init__(self, host: AgentHost):
        self.h = host
        self.c = Counters()          # overruns are counted per agent by the host's skip()

    @property
    def stopped(self) -> bool:
        return any(n.stopped for n in self.h.all) or not self.h.all

    @property
    def rejoin_to(self):
        return None

    @rejoin_to.setter
    def rejoin_to(self, value) -> None:
        for n in self.h.all:
            n.rejoin_to = value

    def realtime_clock(self):
        return self.h.all[0].realtime_clock()

    def pump(self, timeout: float) -> bool:
        return self.h.all[0].pump(timeout) if self.h.all else False

    def progress(self, force: bool = False) -> None:
        for n in self.h.all:
            n.progress(force)


def _bundles(session, keys: FleetKeys, ids: list[int], bundle_dir: str | None, wait: float,
             verifier=None, refused: dict | None = None) -> list[AgentBundle]:
    """Each agent's bundle, from DIR/agent-<id>.bundle or the coordinator's queryable (signed
    in a secure fleet: `verifier`; refused replies per agent in `refused`). An id the fleet
    does not know is an error naming it."""
    out = []
    for i in ids:
        if bundle_dir:
            path = Path(bundle_dir) / f"agent-{i}.bundle"
            if not path.exists():
                raise ScenarioError(f"--agents: agent {i} is not in the fleet (no {path})")
            b = load_bundle_file(str(path))
        else:
            # once the coordinator has answered for one agent, it answers at once for any:
            # no reply then means the fleet has no such agent
            b = fetch_bundle(session, keys, i, wait if not out else 2.0, missing_ok=bool(out), verifier=verifier,
                             refused=None if refused is None else refused.setdefault(i, []))
            if b is None:
                raise ScenarioError(f"--agents: agent {i} is not in fleet {keys.fleet!r} (the coordinator "
                                    f"serves no bundle for it)")
        if not isinstance(b, AgentBundle) or b.agent_id != i:
            raise ScenarioError(f"bundle for agent {i} is not agent {i}'s")
        out.append(b)
    return out


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    from shared.cli_args import OneLineParser
    p = OneLineParser(prog="cornet host", description="run several agents in one process (one Zenoh session)")
    p.add_argument("--agents", required=True, metavar="LIST", help="agent ids, e.g. 1,2,5-9")
    add_node_args(p)
    p.add_argument("--bundle-dir", metavar="DIR", help="bundles DIR/agent-<id>.bundle (cornet design --bundle "
                   "DIR); default: ask the coordinator's queryable")
    p.add_argument("--checkpoint-dir", metavar="DIR", help="write each agent's plant state to "
                   "DIR/agent-<id>.ckpt every 25 steps; with --rejoin, restore it")
    p.add_argument("--rejoin", action="store_true", help="this process restarts a dead host: every agent waits "
                   "for the coordinator's rejoin step (docs/faults.md)")
    p.add_argument("--plant", choices=("zenoh",), default=None,
                   help="zenoh: each agent's plant is a `cornet plant --id I` process (docs/plants.md); default: "
                        "each agent's scenario adapter, from its bundle file (a served bundle's adapter is refused)")
    p.add_argument("--meas-stale", type=int_in(0, 10 ** 6), default=DEFAULT_MEAS_STALE, metavar="STEPS",
                   help=f"realtime, with --plant zenoh: use a measurement at most this many steps old (default "
                        f"{DEFAULT_MEAS_STALE})")
    p.add_argument("--rerun-connect", metavar="URL", help="log each agent's own entities to a Rerun viewer URL "
                   "or FILE.rrd")
    return p


def main(argv: list[str]) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    check_rerun_sink(args.rerun_connect)
    if args.bundle:
        raise ScenarioError("cornet host takes --bundle-dir DIR (one bundle per agent), not --bundle")
    ids = parse_agent_list(args.agents)
    keys = FleetKeys(args.fleet)
    conf = make_config(args)
    from agent.secure_io import setup as setup_secure
    from shared.policy import host_node
    # a secure host holds the roles of the agents it runs: its certificate is host/agents-<list>'s
    secure = setup_secure(args, host_node(ids), conf)
    refused: dict = {}
    with open_session(conf) as session:
        host = AgentHost(session, keys, _bundles(session, keys, ids, args.bundle_dir, args.wait,
                                                 secure and secure.verifier, refused), args.run_mode,
                         plant=args.plant, meas_stale=args.meas_stale, plant_keys=link_keys(args, "plant"))
        host.verifier = secure and secure.verifier
        keyed = out_keys(args, ids)
        reports = link_keys(args, "progress")      # keys of each agent's reports to the coordinator
        for n in host.all:
            ready = getattr(n.plant, "wait_ready", None)
            if ready is not None and not ready(args.wait):   # plant processes: alive before their agents are
                print(f"cornet host: no plant process (cornet plant --id {n.id}) within {args.wait:g} s",
                      file=sys.stderr)
                return 3
            for _ in refused.get(n.id, ()):      # served bundles refused (invalid "bundle")
                n.c.bad("bundle")
            if n.id in keyed:                    # OUT authenticated end to end (shared/out_mac.py)
                n.out_send, n.out_recv = keyed[n.id]
            n.report_key = reports.get(n.id)
            if args.checkpoint_dir:
                n.ckpt_path = str(Path(args.checkpoint_dir) / f"agent-{n.id}.ckpt")
            n.coordinator_wait = args.wait
            n.declare_alive()
        try:
            host.wait(args.rejoin, args.wait)
        except TimeoutError as exc:
            print(f"cornet host: {exc}", file=sys.stderr)
            return 3
        info = host.all[0].start_info
        K = int(info["steps"])
        k0 = {n.id: prepare_run(n, args.run_mode, args.rejoin, args.rerun_connect, args.run_id or args.fleet)
              for n in host.all}
        print(f"cornet host: agents {format_agent_list(ids)} {'rejoin' if args.rejoin else 'start'} "
              f"({args.run_mode}, {K} steps)", file=sys.stderr, flush=True)
        try:
            if host.all[0].lockstep:
                status = host.run_lockstep(K, float(info["timeout"]), k0)
            else:
                status = host.run_realtime(K, int(info["stale"]), k0)
        finally:
            for n in host.all:
                n.tel.flush()            # the last rows of telemetry, also after a failure
                n.tel_m.flush()
                n.plant.close()
                if n.log is not None:
                    n.log.close()
        host.finish(float(info.get("linger", 10.0)))
    return max(status.values(), default=0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
