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
from coordinator.cliutil import add_time_overrides, load_with_overrides, parser
from coordinator.grant import DEFAULT_STALE, DEFAULT_TIMEOUT, DEFAULT_WINDOW
from shared.bundle import to_bytes
from shared.errors import ScenarioError
from shared.keys import FleetKeys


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
        self.out = open(logdir / f"{name}.out", "wb")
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


def _write_outputs(fd, res: dict, out: Path, args, quiet: bool) -> None:
    """summary.json and the figures next to the recording and the trajectories."""
    from coordinator.cliutil import write_atomic
    write_atomic(out / "summary.json", json.dumps(res, indent=1))
    figs = []
    if Path(args.save).exists():
        from coordinator.run_outputs import write_figures
        figs = write_figures(fd, args.save, out / "outputs.png")
    if not quiet:
        print(f"outputs in {out}/: summary.json, {Path(args.rrd).name} (open with `rerun {args.rrd}`), "
              f"{Path(args.save).name}" + "".join(f", {f.name}" for f in figs))


def _node_of(name: str) -> str:
    """Child name -> policy node: agent-3 -> agent/3, injector -> host/injector."""
    return "host/injector" if name == "injector" else name.replace("-", "/")


def _prepare_secure(args, sc, fleet, names, ports, run_dir: Path, extra=()):
    """Certificates and configs of every child (coordinator/secure_run.py): each listens
    on its own tls/ port and dials the ones before it (and --peer endpoints)."""
    from coordinator.secure_run import prepare
    from shared.policy import tls_endpoint
    nodes = [_node_of(n) for n in names]
    listen = {n: f"tls/127.0.0.1:{port}" for n, port in zip(nodes, ports) if n != "host/injector"}
    peers = [tls_endpoint(e) for e in args.peer]
    order = [n for n in nodes if n in listen]
    dial = {n: [listen[m] for m in order[:order.index(n)]] + peers for n in order}
    members = tuple(dict.fromkeys(tuple(args.member) + tuple(extra)))
    for m in members:                # dial every process
        dial[m] = [listen[n] for n in order]
    return prepare(run_dir, sc, fleet, listen, dial, members=members, ca_dir=args.ca, lease_ms=args.lease)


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
    p.add_argument("--window", type=int, default=DEFAULT_WINDOW, help="lockstep grant window in steps")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, help="lockstep dead-neighbour timeout in seconds")
    p.add_argument("--stale", type=int, default=DEFAULT_STALE, help="realtime staleness bound in steps")
    p.add_argument("--save", metavar="FILE.npz", help="save the trajectories gathered from telemetry")
    p.add_argument("--out", metavar="DIR", help="write run.rrd, summary.json, trajectories.npz and figures into DIR "
                   "(default without --json: runs/<run id>/; with --json only what --out/--rrd/--save ask for)")
    p.add_argument("--peer", action="append", default=[], metavar="ENDPOINT",
                   help="also connect every child to this Zenoh endpoint (a monitor or test session)")
    p.add_argument("--logs", metavar="DIR", help="keep the children's stdout/stderr in DIR")
    p.add_argument("--faults", metavar="FILE", help="fault plan: [[fault]] tables (docs/faults.md)")
    p.add_argument("--lease", type=int, metavar="MS", help="Zenoh transport lease of every process in ms "
                   "(transport/link/tx/lease; default Zenoh's 10000): a paused peer is lost within it")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the injector's bad samples")
    p.add_argument("--secure", action="store_true", help="a trusted fleet (docs/security.md): certificates under "
                   "<out>/pki, every link TLS with mutual authentication, an access-control policy per process "
                   "(default deny), ASSIGN and CLOCK signed by the coordinator")
    p.add_argument("--ca", metavar="DIR", help="with --secure: issue the certificates from this fleet CA "
                   "(cornet pki init) instead of an ephemeral one; the fleet name is the CA's")
    p.add_argument("--member", action="append", default=[], metavar="NODE",
                   help="with --secure: an extra member of the policy with its certificate, e.g. observer/viewer "
                   "(receives telemetry), router/<name>, host/<name>; its config is <out>/zenoh/<node>.json5")
    args = p.parse_args(argv)
    if (args.ca or args.member) and not args.secure:
        raise ScenarioError("--ca and --member need --secure")
    from coordinator.recorder import stop_on_signals
    with stop_on_signals():      # SIGTERM like Ctrl-C: forwarded to the children, who are waited for
        return _run(args)


def _run(args) -> int:

    sc = load_with_overrides(args.scenario, args)
    from coordinator.faults import load_plan
    plan = load_plan(sc, args.faults)          # checked here, before anything starts
    if args.secure:                            # the CA and the members too
        from coordinator.secure_run import fleet_of_ca, member_names
        member_names(args.member)
        if args.ca:
            args.fleet = fleet_of_ca(args.ca, args.fleet)
            from shared import pki
            pki.check_ca_key(args.ca)
    from shared.design import design_fleet
    fd = design_fleet(sc)
    run_id = f"{sc.name}-{uuid.uuid4().hex[:8]}"
    K = int(round(sc.duration / sc.dt))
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
        (work / f"agent-{aid}.bundle").write_bytes(to_bytes(b))
    (work / "leader.bundle").write_bytes(to_bytes(fd.leader))

    active = plan.of_kind("kill", "pause", "inject")
    names = ["coordinator", "leader"] + [f"agent-{i}" for i in sc.agent_ids] + (["injector"] if active else [])
    ports = free_ports(len(names))
    ends = [f"tcp/127.0.0.1:{port}" for port in ports]
    cfg = [f"transport/link/tx/lease:{args.lease}"] if args.lease else []

    secure = None
    if args.secure:
        secure = _prepare_secure(args, sc, fleet, names, ports, out if out is not None else work,
                                 ("host/injector",) if active else ())

    def zargs(idx: int) -> list[str]:
        # full mesh, each pair dialed by one side only (the later process dials the earlier):
        # two peers dialing each other can stay split after a partition (zenoh issue #2806)
        if secure is not None:       # endpoints, TLS and policy are in the generated config
            return zenoh_argv(config=str(secure.configs[_node_of(names[idx])])) + [
                "--fleet", fleet, "--run-mode", args.mode, "--pki", str(secure.pki_dir)]
        return zenoh_argv(listen=[ends[idx]], connect=[e for j, e in enumerate(ends) if j < idx] + args.peer,
                          cfg=cfg) + ["--fleet", fleet, "--run-mode", args.mode]

    overrides = []
    for key in ("dt", "duration", "delay", "discretization"):
        v = getattr(args, key, None)
        if v is not None:
            overrides += [f"--{key}", str(v)]
    result_path = work / "result.json"
    co_argv = ["coordinator", args.scenario, *overrides, *zargs(0), "--bundle-dir", str(work),
               "--window", str(args.window), "--timeout", str(args.timeout), "--stale", str(args.stale),
               "--result", str(result_path), "--run-id", run_id]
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
    children: list[Child] = []
    bundle_arg = lambda name: [] if args.bundles == "zenoh" else ["--bundle", str(work / f"{name}.bundle")]
    agent_argv = {}
    for j, aid in enumerate(sc.agent_ids):
        agent_argv[aid] = ["agent", "--id", str(aid), *zargs(2 + j), *bundle_arg(f"agent-{aid}")]
        if plan.of_kind("kill"):
            agent_argv[aid] += ["--checkpoint", str(work / f"agent-{aid}.ckpt")]
        if args.connect:     # the agents log their own entities into the same recording
            agent_argv[aid] += ["--rerun", args.connect, "--run-id", run_id]
    t_launch = time.monotonic()
    injector = session = None
    try:
        if active:
            import zenoh
            from agent.zenoh_io import add_zenoh_args, make_config
            from coordinator.cliutil import parser as _parser
            zp = _parser("injector", "")
            add_zenoh_args(zp)
            session = zenoh.open(make_config(zp.parse_args(zargs(len(names) - 1))))
        children.append(Child("coordinator", co_argv, logdir))
        children[0].grace = 10.0 if (args.rrd or args.connect or args.serve) else 1.5
        children.append(Child("leader", ["leader", *zargs(1), *bundle_arg("leader")], logdir))
        procs = {}
        for aid in sc.agent_ids:
            procs[aid] = Child(f"agent-{aid}", agent_argv[aid], logdir)
            children.append(procs[aid])
        if active:
            from coordinator.injector import FaultInjector
            restarts = {}

            def restart(aid):
                restarts[aid] = restarts.get(aid, 0) + 1
                c = Child(f"agent-{aid}-restart{restarts[aid]}", agent_argv[aid] + ["--rejoin"], logdir)
                children.append(c)
                return c
            injector = FaultInjector(session, FleetKeys(fleet), plan, K, sc.agent_ids, fd.leader.C0.shape[0],
                                     procs, restart, args.mode, seed=args.fault_seed)
            injector.start()
        budget = 60.0 + (K * sc.dt if args.mode == "realtime" else K / 200.0)
        budget += sum(10.0 for f in plan.faults if f.kind in ("kill", "pause"))
        failed: dict[str, int] = {}
        co = children[0]
        expected = (lambda c: injector is not None and c.p.pid in injector.expected_exit)
        while co.p.poll() is None:
            for c in children[1:]:
                rc = c.p.poll()
                if rc not in (None, 0) and c.name not in failed and not expected(c):
                    failed[c.name] = rc
                    print(f"cornet run: {c.name} exited with status {rc}\n{c.tail()}", file=sys.stderr)
            if time.monotonic() - t_launch > budget:
                print(f"cornet run: no result after {budget:.0f} s; stopping the fleet", file=sys.stderr)
                stop_all(children)
                return 1
            time.sleep(0.05)
        deadline = time.monotonic() + 3.0
        for c in children[1:]:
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
            return 1
        res = json.loads(result_path.read_text())
        res["wall_total_s"] = time.monotonic() - t_launch
        if injector is not None:
            res["injector"] = {"events": injector.log, "bad_samples_sent": injector.sent}
        res["failed"] = failed
        from coordinator.results import summary_table
        print(json.dumps(res, indent=1) if args.json else summary_table(res))
        if out is not None:
            _write_outputs(fd, res, out, args, quiet=args.json)
        if failed or res["died"]:
            print(f"cornet run: children failed or died: {failed or res['died']}", file=sys.stderr)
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
        if session is not None:
            session.close()
        for c in children:
            c.close()
        tmp.cleanup()
