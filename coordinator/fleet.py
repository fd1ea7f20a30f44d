"""`cornet run SCENARIO`: a whole fleet as separate processes on loopback, over Zenoh.

Designs the fleet, writes the bundles to a temporary directory (or, with
``--bundles zenoh``, lets the coordinator serve them through its queryable), and starts
the coordinator, the leader and every agent as child processes: peer mode, multicast
scouting off, each listening on its own free loopback port and connecting to every
other one (Zenoh 1.x peers do not relay, so the mesh is full). It waits, prints the
coordinator's summary (or its JSON document with --json) and exits 0; a child that dies
is reported and the run exits 1. Ctrl-C or SIGTERM is forwarded (SIGINT) to every child,
the coordinator completing its recording, and stops them within 2 s (the coordinator: 10 s
when recording).

With a fault plan (`--faults FILE` and/or the scenario's [[fault]]), the coordinator
enacts the link drops and logs every fault; kill, pause and inject faults are enacted by
`coordinator.injector.FaultInjector` in this process (it owns the children), through its
own Zenoh session in the mesh. A child killed by the plan is not a failure.
"""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from agent.zenoh_io import zenoh_argv
from coordinator.cliutil import add_force, add_time_overrides, check_writable, int_in, load_with_overrides, parser, positive_float
from coordinator.status import FleetStatus, on_terminal
from coordinator.grant import DEFAULT_STALE, DEFAULT_TIMEOUT, DEFAULT_WINDOW
from coordinator.topology import TOPOLOGIES, Topology, agent_groups, check_hosts
from agent.host import format_agent_list
from shared.bundle import to_bytes
from shared.names import bundle_file
from shared.errors import ScenarioError
from shared.keys import FleetKeys
from shared import json_out


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _die_with_parent():
    try:   # Linux: the child gets SIGTERM if cornet run dies (no orphans)
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except Exception as exc:   # not Linux, or no prctl: children may outlive a killed parent
        print(f"cornet run: cannot tie the child to its parent ({exc}); kill it by hand if cornet run dies",
              file=sys.stderr)


class Child:
    def __init__(self, name: str, argv: list[str], logdir: Path):
        self.name = name
        self.out_path = logdir / f"{name}.out"
        self.out = open(self.out_path, "wb")
        self.err_path = logdir / f"{name}.err"
        self.err = open(self.err_path, "wb")
        self.p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", *argv], stdout=self.out,
                                  stderr=self.err, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)

    def tail(self, n: int = 15) -> str:
        self.err.flush()
        try:
            lines = self.err_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join("    " + s for s in lines[-n:])

    def close(self):
        self.out.close()
        self.err.close()


class SharedProcs(dict):
    """node name -> its current process, for the fault injector. The agents of a host share
    one: setting it for one of them (a restarted host) sets it for all of them."""

    def __init__(self, process_of: dict[str, str]):
        super().__init__()
        self._process_of = process_of           # "agent/<i>" -> "agent/<first agent of its process>"

    def __setitem__(self, name, child) -> None:
        key = self._process_of.get(name)
        if key is None:
            super().__setitem__(name, child)
            return
        for other, k in self._process_of.items():
            if k == key:
                super().__setitem__(other, child)


def stop_all(children: list[Child], grace: float = 1.5) -> None:
    for c in children:
        if c.p.poll() is None:
            try:
                c.p.send_signal(signal.SIGCONT)      # a child paused by a fault plan
                c.p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    t = time.monotonic()
    for c in children:
        try:
            c.p.wait(timeout=max(0.0, t + getattr(c, "grace", grace) - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.p.kill()
            c.p.wait()


def _plant_stats(c: Child) -> dict:
    """A plant process's final JSON line (counters, latency; agent/plant_process.py), or
    {"lost": True} when it ended without one (killed, crashed)."""
    c.out.flush()
    try:
        lines = (c.out_path.read_text(errors="replace").strip().splitlines())
        doc = json.loads(lines[-1]) if lines else None
    except (OSError, ValueError):
        doc = None
    if not isinstance(doc, dict):
        return {"lost": True, "exit_status": c.p.returncode}
    doc["lost"] = False
    return doc


def recording_pattern(args) -> str:
    """The run's .rrd file, or FILE-*.rrd when it is rotated (FILE-0000.rrd, ...)."""
    rrd = args.rrd
    if args.rotate_mb is not None or args.rotate_seconds is not None:
        rrd = str(Path(rrd).with_name(f"{Path(rrd).stem}-*{Path(rrd).suffix or '.rrd'}"))
    return rrd


def _write_outputs(fd, res: dict, out: Path, args, quiet: bool) -> None:
    """summary.json and the figures next to the recording and the trajectories."""
    from coordinator.cliutil import write_atomic
    write_atomic(out / "summary.json", json_out.dumps(res, indent=1))
    write_switching(res, fd.scenario.dt, out / "switching.csv")
    from coordinator.trajectories import saved_files
    figs = []
    saved = saved_files(args.save)
    if saved:
        from coordinator.run_outputs import write_figures
        figs = write_figures(fd, args.save, out / "outputs.png")
    rrd = recording_pattern(args)
    if not quiet:
        print(f"outputs in {out}/: summary.json, {Path(rrd).name} (open with `rerun {rrd}`), "
              f"{Path(saved[0]).name if len(saved) == 1 else Path(args.save).stem + '-*.npz' if saved else Path(args.save).name}"
              + "".join(f", {f.name}" for f in figs) + ", switching.csv")


def _certificate(fd, res: dict, npz: str) -> dict:
    """The run against the certificate of its (non-periodic) signal: coordinator/certify.py."""
    import numpy as np

    from coordinator.certify import run_against_certificate
    data = np.load(npz)
    errors = {i: data[f"e_{i}"] for i in fd.scenario.agent_ids}
    return run_against_certificate(fd, errors, res["switching"]["switches"])


def write_switching(res: dict, dt: float, path: Path) -> None:
    """The signal the run experienced, in the trace format (`cornet simulate --switching-trace`)."""
    from coordinator.cliutil import write_atomic
    from shared.trace import format_trace
    sw = res.get("switching")
    if sw:
        write_atomic(path, format_trace([(int(k), g) for k, g in sw["switches"]], dt))
def _node_of(name: str) -> str:
    """Child name -> policy node: agent-3 -> agent/3, injector -> host/injector, host-1-2 ->
    host/agents-1-2 (a host holds the roles of its agents, shared/policy.py host_node)."""
    if name.startswith("host-"):
        from agent.host import parse_agent_list
        from shared.policy import host_node
        return host_node(parse_agent_list(name[len("host-"):]))
    return "host/injector" if name == "injector" else name.replace("-", "/")


def _prepare_secure(args, sc, fleet, names, ports, run_dir: Path, extra=(), topo=None):
    """Certificates and configs of every child (coordinator/secure_run.py): each listens
    on its own tls/ port and dials the ones before it (and --peer endpoints); routed: each
    is a client of its group's router (secure_run.routed_links)."""
    from coordinator.secure_run import prepare, routed_links
    from shared.policy import tls_endpoint
    nodes = [_node_of(n) for n in names]
    members = tuple(dict.fromkeys(tuple(args.member) + tuple(extra)))
    if topo is not None and topo.kind == "routed":
        listen, dial, modes, acl = routed_links(nodes, topo.group, [r[r.index("-l") + 1] for r in topo.routers],
                                                members)
        return prepare(run_dir, sc, fleet, listen, dial, members=members, ca_dir=args.ca, lease_ms=args.lease,
                       cert_hours=args.cert_hours, modes=modes, acl_peers=acl)
    listen = {n: f"tls/127.0.0.1:{port}" for n, port in zip(nodes, ports) if n != "host/injector"}
    peers = [tls_endpoint(e) for e in args.peer]
    order = [n for n in nodes if n in listen]
    dial = {n: [listen[m] for m in order[:order.index(n)]] + peers for n in order}
    for m in members:                # dial every process
        dial[m] = [listen[n] for n in order]
    return prepare(run_dir, sc, fleet, listen, dial, members=members, ca_dir=args.ca, lease_ms=args.lease,
                   cert_hours=args.cert_hours)


def main(argv: list[str]) -> int:
    p = parser("cornet run", "run a whole fleet of processes on loopback over Zenoh")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (deterministic; equals cornet simulate) or realtime (wall clock)")
    add_time_overrides(p)
    p.add_argument("--json", action="store_true", help="print the result document as JSON")
    p.add_argument("--rrd", metavar="FILE", help="record the run to a Rerun .rrd file")
    p.add_argument("--connect", metavar="URL", help="stream the run to a Rerun viewer at URL")
    p.add_argument("--serve", action="store_true", help="serve the recording to Rerun viewers (gRPC)")
    p.add_argument("--bundles", choices=("file", "zenoh"), default="file",
                   help="hand agents their bundle as a file (default) or through the coordinator's queryable")
    p.add_argument("--fleet", default=None, help="fleet name (default: a fresh one per run)")
    p.add_argument("--window", type=int_in(2, 10 ** 6), default=DEFAULT_WINDOW, help="lockstep grant window in steps")
    p.add_argument("--timeout", type=positive_float, default=DEFAULT_TIMEOUT,
                   help="lockstep dead-neighbour timeout in seconds")
    p.add_argument("--stale", type=int_in(0, 10 ** 6), default=DEFAULT_STALE, help="realtime staleness bound in steps")
    p.add_argument("--save", metavar="FILE.npz", help="save the trajectories gathered from telemetry")
    p.add_argument("--out", metavar="DIR", help="write run.rrd, summary.json, trajectories.npz and figures into DIR "
                   "(default without --json: runs/<run id>/; with --json only what --out/--rrd/--save ask for)")
    p.add_argument("--peer", action="append", default=[], metavar="ENDPOINT",
                   help="also connect every child to this Zenoh endpoint (a monitor or test session)")
    p.add_argument("--logs", metavar="DIR", help="keep the children's stdout/stderr in DIR")
    p.add_argument("--faults", metavar="FILE", help="fault plan: [[fault]] tables (docs/faults.md)")
    p.add_argument("--lease", type=int_in(1, 10 ** 9), metavar="MS", help="Zenoh transport lease of every process in ms "
                   "(transport/link/tx/lease; default Zenoh's 10000): a paused peer is lost within it")
    p.add_argument("--fault-seed", type=int_in(0, 2 ** 63 - 1), default=0, help="seed of the injector's bad samples")
    add_force(p)
    from coordinator.recorder import add_decimation_arguments
    add_decimation_arguments(p.add_argument_group("long runs (recording and trajectories)"))
    p.add_argument("--plants", choices=("agent", "process"), default="agent",
                   help="agent: each agent runs its plant (the scenario's adapter) itself; process: one "
                        "`cornet plant` process per agent, the agents use --plant zenoh (docs/plants.md)")
    p.add_argument("--meas-stale", type=int, default=None, metavar="STEPS",
                   help="realtime: the agents use a measurement at most STEPS old (cornet agent --meas-stale)")
    p.add_argument("--secure", action="store_true", help="a trusted fleet (docs/security.md): certificates under "
                   "<out>/pki, every link TLS with mutual authentication, an access-control policy per process "
                   "(default deny), ASSIGN and CLOCK signed by the coordinator")
    p.add_argument("--ca", metavar="DIR", help="with --secure: issue the certificates from this fleet CA "
                   "(cornet pki init) instead of an ephemeral one; the fleet name is the CA's")
    from coordinator.secure_run import CERT_HOURS
    p.add_argument("--cert-hours", type=float, default=CERT_HOURS, metavar="H",
                   help=f"with --secure: the run's certificates expire after H hours (default {CERT_HOURS:g})")
    from coordinator.attack_report import DEFAULT_MAX_REJECTED
    p.add_argument("--max-rejected", type=int_in(0, 10 ** 12), default=DEFAULT_MAX_REJECTED, metavar="N",
                   help="a run whose nodes refused more than N control messages (forged, replayed, rate-limited, "
                   f"rogue bundles) and forged outputs fails with exit 1 (default {DEFAULT_MAX_REJECTED})")
    p.add_argument("--member", action="append", default=[], metavar="NODE",
                   help="with --secure: an extra member of the policy with its certificate, e.g. observer/viewer "
                   "(receives telemetry), router/<name>, host/<name>; its config is <out>/zenoh/<node>.json5")
    p.add_argument("--agents-per-process", type=int_in(1, 10 ** 6), default=1, metavar="N",
                   help="agents per process (`cornet host`, one Zenoh session each; default 1: `cornet agent`)")
    p.add_argument("--topology", choices=TOPOLOGIES, default="mesh", help="mesh: every process linked to every "
                   "other (default); routed: --hosts K routers, each process a client of its group's router")
    p.add_argument("--hosts", type=int, default=None, metavar="K", help="routed: number of routers (simulated "
                   "hosts) the agent processes are split over (default 1)")
    args = p.parse_args(argv)
    if (args.ca or args.member) and not args.secure:
        raise ScenarioError("--ca and --member need --secure")
    if args.hosts is not None and args.topology != "routed":
        raise ScenarioError("--hosts K is for --topology routed")
    if args.plants == "process" and args.agents_per_process > 1:
        raise ScenarioError("--plants process needs one process per agent (cornet host runs simulated plants)")
    from coordinator.recorder import stop_on_signals
    with stop_on_signals():      # SIGTERM like Ctrl-C: forwarded to the children, who are waited for
        return _run(args)


def _check_options(args) -> None:
    """Every option and output path, before anything is designed, written or started."""
    from coordinator.recorder import check_recording_options, rotate_bytes_of
    from shared.keys import check_fleet
    check_recording_options(record_every=args.record_every, rotate_bytes=rotate_bytes_of(args),
                            rotate_seconds=args.rotate_seconds, connect=args.connect)
    if args.fleet is not None:
        check_fleet(args.fleet)
    check_writable(args.out, "--out", directory=True)
    check_writable(args.logs, "--logs", directory=True)
    check_writable(args.save, "--save")
    check_writable(args.rrd, "--rrd", parent_exists=args.out is None)   # --out creates the directory


def _run(args) -> int:
    _check_options(args)
    sc = load_with_overrides(args.scenario, args)
    groups = agent_groups(sc.agent_ids, args.agents_per_process)
    if args.topology == "routed":
        check_hosts(args.hosts or 1, len(groups))      # before anything is designed or started
    from shared.limits import check_memory
    check_memory(sc, sc.steps, stride=args.record_every,        # the coordinator's trajectories
                 hint="; shorten --duration or keep every N-th step with --record-every N", suggest_stride=True)
    from coordinator.faults import load_plan
    plan = load_plan(sc, args.faults)          # checked here, before anything starts
    if args.secure:                            # the CA and the members too
        from coordinator.secure_run import fleet_of_ca, member_names
        member_names(args.member)
        if args.ca:
            args.fleet = fleet_of_ca(args.ca, args.fleet)
            from shared import pki
            pki.check_ca_key(args.ca)
        from coordinator.secure_run import check_cert_hours
        check_cert_hours(args.cert_hours, sc.steps * sc.dt)
    from shared.design import design_fleet, require_convergent
    fd = design_fleet(sc)
    if not args.force:
        require_convergent(fd)          # before anything starts: exit 2 with the certificate's numbers
    from shared.names import run_id as make_run_id
    run_id = make_run_id(sc.name)             # never a path: safe characters, bounded, hashed
    K = sc.steps
    # what a run leaves behind (a user's first contact: summary, recording and figures)
    out = Path(args.out) if args.out else (None if args.json else Path("runs") / run_id)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        args.rrd = args.rrd or str(out / "run.rrd")
        args.save = args.save or str(out / "trajectories.npz")
    fleet = args.fleet or f"run{uuid.uuid4().hex[:8]}"
    tmp = tempfile.TemporaryDirectory(prefix="cornet-run-")
    work = Path(tmp.name)
    logdir = Path(args.logs) if args.logs else work
    logdir.mkdir(parents=True, exist_ok=True)
    for aid, b in fd.agents.items():
        (work / bundle_file(aid)).write_bytes(to_bytes(b))
    (work / bundle_file(0)).write_bytes(to_bytes(fd.leader))

    active = plan.of_kind("kill", "pause", "inject")
    hosted = args.agents_per_process > 1
    proc_names = [f"host-{format_agent_list(g)}" if hosted else f"agent-{g[0]}" for g in groups]
    plants = args.plants == "process"
    show = on_terminal(args.json)           # live status (coordinator/status.py): a terminal, no --json
    # the launcher's own session (fault injector, live status) is one more node of the mesh
    names = (["coordinator", "leader"] + proc_names + ([f"plant-{i}" for i in sc.agent_ids] if plants else [])
             + (["injector"] if active or show else []))
    ports = free_ports(len(names))
    cfg = [f"transport/link/tx/lease:{args.lease}"] if args.lease else []
    if args.topology == "routed":
        topo = Topology.routed(len(names), len(groups), free_ports(args.hosts or 1), args.peer, cfg)
    else:
        topo = Topology.mesh(ports, args.peer, cfg)

    secure = None
    if args.secure:
        secure = _prepare_secure(args, sc, fleet, names, ports, out if out is not None else work,
                                 ("host/injector",) if active or show else (), topo)

    def zargs(idx: int) -> list[str]:
        if secure is not None:       # endpoints, TLS and policy are in the generated config
            node = _node_of(names[idx])
            return zenoh_argv(mode=secure.zenoh_mode(node), config=str(secure.configs[node])) + [
                "--fleet", fleet, "--run-mode", args.mode, "--pki", str(secure.dirs[node]),
                "--run-id", run_id]
        return topo.flags[idx] + ["--fleet", fleet, "--run-mode", args.mode]

    overrides = []
    for key in ("dt", "duration", "delay", "discretization"):
        v = getattr(args, key, None)
        if v is not None:
            overrides += [f"--{key}", str(v)]
    result_path = work / "result.json"
    co_argv = ["coordinator", args.scenario, *overrides, *zargs(0), "--bundle-dir", str(work),
               "--window", str(args.window), "--timeout", str(args.timeout), "--stale", str(args.stale),
               "--result", str(result_path), "--run-id", run_id, "--record-every", str(args.record_every)]
    if args.rotate_mb is not None:
        co_argv += ["--rotate-mb", repr(args.rotate_mb)]
    if args.rotate_seconds is not None:
        co_argv += ["--rotate-seconds", repr(args.rotate_seconds)]
    if args.faults:
        co_argv += ["--faults", args.faults]
    if args.save:
        co_argv += ["--save", args.save]
    if args.rrd:
        co_argv += ["--rrd", args.rrd]
    if args.connect:
        co_argv += ["--rerun-connect", args.connect]
    if args.serve:
        co_argv += ["--rerun-serve"]
    if any(f.agent is None for f in plan.of_kind("kill", "pause")):
        co_argv += ["--journal", str(work / "coordinator.journal")]    # what --resume takes over from
    children: list[Child] = []
    bundle_arg = lambda node: [] if args.bundles == "zenoh" else ["--bundle", str(work / bundle_file(node))]
    agent_argv = {}      # first agent of each process -> its argv
    for j, g in enumerate(groups):
        if hosted:
            a = ["host", "--agents", format_agent_list(g), *zargs(2 + j)]
            a += [] if args.bundles == "zenoh" else ["--bundle-dir", str(work)]
            a += ["--checkpoint-dir", str(work)] if plan.of_kind("kill") else []
        else:
            a = ["agent", "--id", str(g[0]), *zargs(2 + j), *bundle_arg(g[0])]
            a += ["--checkpoint", str(work / f"agent-{g[0]}.ckpt")] if plan.of_kind("kill") else []
            if plants:
                a += ["--plant", "zenoh"]
            elif args.bundles == "zenoh" and fd.agents[g[0]].adapter not in ("sim", ""):
                # a bundle served over the network never chooses code or files (agent/adapters.py
                # network_adapter_refusal): the launcher names the scenario's adapter itself
                a += ["--plant", fd.agents[g[0]].adapter]
        if args.connect:     # the agents log their own entities into the same recording
            a += ["--rerun", args.connect, "--run-id", run_id]
        if args.meas_stale is not None:
            a += ["--meas-stale", str(args.meas_stale)]
        agent_argv[g[0]] = a
    proc_of = {aid: g[0] for g in groups for aid in g}     # agent -> first agent of its process
    plant_argv = {aid: ["plant", "--id", str(aid), *zargs(2 + len(groups) + j), *bundle_arg(aid),
                        *(["--plant", fd.agents[aid].adapter] if args.bundles == "zenoh" else []),
                        "--json"] for j, aid in enumerate(sc.agent_ids)} if plants else {}
    t_launch, t_launch_wall = time.monotonic(), time.time()
    injector = session = status = None
    try:
        for r, rargv in enumerate(topo.routers):     # routers first: every process attaches to one
            if secure is not None:                   # its TLS and access control are its config
                rargv = zenoh_argv(mode="router", config=str(secure.configs[f"router/r{r}"]))
            children.append(Child(f"router-{r}", ["router", *rargv], logdir))
        routers = list(children)
        if active or show:
            from agent.zenoh_io import add_zenoh_args, make_config, open_session
            from coordinator.cliutil import parser as _parser
            zp = _parser("launcher", "")
            add_zenoh_args(zp)
            session = open_session(make_config(zp.parse_args(zargs(len(names) - 1))))
        co_grace = 10.0 if (args.rrd or args.connect or args.serve) else 1.5
        leader_argv = ["leader", *zargs(1), *bundle_arg(0)]
        # every node by its name in the fault plan; procs[name] is its current process (the
        # agents of a host share theirs)
        procs = SharedProcs({f"agent/{aid}": f"agent/{first}" for aid, first in proc_of.items()})
        procs["coordinator"] = Child("coordinator", co_argv, logdir)
        procs["coordinator"].grace = co_grace
        procs["leader"] = Child("leader", leader_argv, logdir)
        children.extend([procs["coordinator"], procs["leader"]])
        plant_procs = {aid: Child(f"plant-{aid}", argv, logdir) for aid, argv in plant_argv.items()}
        children += plant_procs.values()
        for j, g in enumerate(groups):
            procs[f"agent/{g[0]}"] = Child(proc_names[j], agent_argv[g[0]], logdir)
            children.append(procs[f"agent/{g[0]}"])
        if show:
            status = FleetStatus(session, FleetKeys(fleet), fd, K)
        if active:
            from coordinator.injector import FaultInjector
            restarts = {}

            def restart(name):
                """A node killed by the plan, started again: an agent or the leader with --rejoin,
                the coordinator with --resume (it takes the running fleet over)."""
                restarts[name] = n = restarts.get(name, 0) + 1
                if name == "coordinator":
                    c = Child(f"coordinator-resume{n}", co_argv + ["--resume"], logdir)
                    c.grace = co_grace
                elif name == "leader":
                    c = Child(f"leader-restart{n}", leader_argv + ["--rejoin"], logdir)
                else:
                    first = proc_of[int(name.split("/")[1])]       # a host restarts all its agents
                    c = Child(f"{proc_names[[g[0] for g in groups].index(first)]}-restart{n}",
                              agent_argv[first] + ["--rejoin"], logdir)
                children.append(c)
                return c
            injector = FaultInjector(session, FleetKeys(fleet), plan, K, sc.agent_ids, fd.leader.C0.shape[0],
                                     procs, restart, args.mode, seed=args.fault_seed,
                                     cohosted={f"agent/{a}": {f"agent/{b}" for b in g} for g in groups for a in g})
            injector.start()
        budget = 60.0 + (K * sc.dt if args.mode == "realtime" else K / 200.0) + 0.5 * len(names)   # start-up
        budget += sum(10.0 for f in plan.faults if f.kind in ("kill", "pause"))
        failed: dict[str, int] = {}
        expected = (lambda c: injector is not None and c.p.pid in injector.expected_exit)
        # the run lasts as long as its coordinator; one killed by the plan is waited for
        # until the injector has started its successor (--resume)
        while procs["coordinator"].p.poll() is None or expected(procs["coordinator"]):
            co = procs["coordinator"]
            for c in children:
                if c is co:
                    continue
                rc = c.p.poll()
                if rc not in (None, 0) and c.name not in failed and not expected(c):
                    failed[c.name] = rc
                    print(f"cornet run: {c.name} exited with status {rc}\n{c.tail()}", file=sys.stderr)
            if time.monotonic() - t_launch > budget:
                print(f"cornet run: no result after {budget:.0f} s; stopping the fleet", file=sys.stderr)
                stop_all(children)
                return 1
            if status is not None:
                status.refresh()
            time.sleep(0.05)
        if status is not None:
            status.close()
        co = procs["coordinator"]
        deadline = time.monotonic() + 3.0
        for c in children:
            if c is co or c in routers:       # routers run until they are stopped
                continue
            try:
                rc = c.p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                rc = None
            if rc not in (None, 0) and c.name not in failed and not expected(c):
                failed[c.name] = rc
                print(f"cornet run: {c.name} exited with status {rc}\n{c.tail()}", file=sys.stderr)
        stop_all(children)
        if co.p.returncode not in (0, 1) or not result_path.exists():
            print(f"cornet run: the coordinator failed (status {co.p.returncode})\n{co.tail()}", file=sys.stderr)
            if args.rrd:                  # a killed coordinator wrote no footer: say so, and complete it
                from coordinator.rrd_repair import complete_recordings
                for line in complete_recordings(recording_pattern(args)):
                    print(f"cornet run: {line}", file=sys.stderr)
            return 1
        res = json.loads(result_path.read_text())
        res["wall_total_s"] = time.monotonic() - t_launch
        first = res.pop("first_step_wall", None)
        res["launch_to_first_step_s"] = None if first is None else first - t_launch_wall
        if injector is not None:
            res["injector"] = {"events": injector.log, "bad_samples_sent": injector.sent,
                               "invalid_received": injector.invalid}
        res["failed"] = failed
        from coordinator.topology import cut_off
        res["unreachable"] = {str(n): r for n, r in sorted(cut_off(res["died"], failed, topo, groups, proc_names).items())}
        res["died"] = [n for n in res["died"] if str(n) not in res["unreachable"]]
        if sc.switching.kind != "periodic" and args.save and Path(args.save).exists():
            from shared.besteffort import best_effort
            res["certificate"] = best_effort("certifying the run's switching signal", _certificate, fd, res, args.save)
        if plants:
            res["plants"] = {str(aid): _plant_stats(c) for aid, c in plant_procs.items()}
        from coordinator.attack_report import rejected_control, verdict
        res["rejected_control"] = rejected_control(res)
        attacked = verdict(res["rejected_control"], args.max_rejected)
        from coordinator.results import summary_table
        print(json_out.dumps(res, indent=1) if args.json else summary_table(res))
        if out is not None:
            _write_outputs(fd, res, out, args, quiet=args.json)
        if attacked:
            print(f"cornet run: {attacked}", file=sys.stderr)
            return 1
        if failed or res["died"] or res["unreachable"]:
            print(f"cornet run: children failed, died or were cut off: {failed or res['died'] or res['unreachable']}",
                  file=sys.stderr)
            return 1
        if co.p.returncode != 0:      # the coordinator's verdict: e.g. nodes that never sent telemetry
            print(f"cornet run: the coordinator reported a failed run (status {co.p.returncode})\n{co.tail()}",
                  file=sys.stderr)
            return 1
        return 0
    except KeyboardInterrupt:
        stop_all(children)
        print("cornet run: interrupted; every child stopped", file=sys.stderr)
        return 130
    finally:
        if injector is not None:
            injector.stop()
        stop_all(children, grace=0.5)
        if status is not None:
            status.close()
        if session is not None:
            session.close()
        for c in children:
            c.close()
        if secure is not None:
            from coordinator.secure_run import finish
            print(f"cornet run: {finish(secure)}", file=sys.stderr)
        tmp.cleanup()
