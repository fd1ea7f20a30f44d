"""`cornet run SCENARIO`: a whole fleet as separate processes on loopback, over Zenoh.

Checks every option, designs the fleet, makes the launch plan (coordinator/launch/plan.py:
every process as data), writes the bundles to a temporary directory (or, with ``--bundles
zenoh``, lets the coordinator serve them through its queryable), and has the supervisor
start what the plan lists: routers first, the coordinator, the leader, the plant processes
and the agent processes, each listening on its own free loopback port and dialing the ones
before it (Zenoh 1.x peers do not relay, so the mesh is full), or clients of their group's
router. It waits, prints the coordinator's summary (or its JSON document with --json) and
exits 0; a child that dies is reported and the run exits 1. Ctrl-C or SIGTERM is forwarded
(SIGINT) to every child, the coordinator completing its recording, and stops them within
2 s (the coordinator: 10 s when recording).

With a fault plan (`--faults FILE` and/or the scenario's [[fault]]), the coordinator
enacts the link drops and logs every fault; kill, pause and inject faults are enacted by
`coordinator.launch.injector.FaultInjector` in this process (it owns the children), through its
own Zenoh session in the mesh. A child killed by the plan is not a failure.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

from coordinator.cliutil import (add_force, add_time_overrides, check_writable, int_in, load_with_overrides, parser,
                                 positive_float)
from coordinator.launch.plan import LaunchPlan, RunOptions, groups_of, make_plan, process_count
from coordinator.launch.status import FleetStatus, on_terminal
from coordinator.launch.supervisor import Child, SharedProcs, free_ports, plant_stats, stop_all
from coordinator.launch.topology import TOPOLOGIES
from coordinator.runtime.grant import DEFAULT_STALE, DEFAULT_TIMEOUT, DEFAULT_WINDOW
from shared.bundle import to_bytes
from shared.cli_args import add_rerun_sink, add_run_mode, refuse_renamed
from shared.errors import ScenarioError
from shared.keys import FleetKeys
from shared.names import bundle_file
from shared import json_out


def add_run_arguments(p) -> None:
    """Every option of `cornet run` (also what `cornet plan` takes)."""
    p.add_argument("scenario", help="scenario TOML file")
    add_run_mode(p)
    add_time_overrides(p)
    p.add_argument("--json", action="store_true", help="print the result document as JSON")
    p.add_argument("--rrd", metavar="FILE", help="record the run to a Rerun .rrd file")
    add_rerun_sink(p, what="the run")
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
    p.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh: also connect every child to this endpoint (a monitor or test session)")
    p.add_argument("--logs", metavar="DIR", help="keep the children's stdout/stderr in DIR")
    p.add_argument("--faults", metavar="FILE", help="fault plan: [[fault]] tables (docs/faults.md)")
    p.add_argument("--lease", type=int_in(1, 10 ** 9), metavar="MS", help="Zenoh transport lease of every process in ms "
                   "(transport/link/tx/lease; default Zenoh's 10000): a paused peer is lost within it")
    p.add_argument("--fault-seed", type=int_in(0, 2 ** 63 - 1), default=0, help="seed of the injector's bad samples")
    add_force(p)
    from coordinator.record.options import add_decimation_arguments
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
    from coordinator.launch.secure_run import CERT_HOURS
    p.add_argument("--cert-hours", type=float, default=CERT_HOURS, metavar="H",
                   help=f"with --secure: the run's certificates expire after H hours (default {CERT_HOURS:g})")
    from coordinator.launch.attack_report import DEFAULT_MAX_REJECTED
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
    p.add_argument("--c-agents", metavar="IDS", help="run these agents (e.g. 2,3) as the compiled C program on "
                   "zenoh-pico (cornet codegen; docs/embedded.md)")


def run_parser(prog: str = "cornet run", description: str = "run a whole fleet of processes on loopback over Zenoh"):
    """The parser of `cornet run`'s options (what a sweep job's command line is written from)."""
    p = parser(prog, description)
    add_run_arguments(p)
    return p


def parse_run_args(prog: str, argv: list[str], description: str, more=None):
    """The options of `cornet run` (and `more(parser)`'s), checked together."""
    refuse_renamed(argv, prog)
    p = run_parser(prog, description)
    if more is not None:
        more(p)
    args = p.parse_args(argv)
    if (args.ca or args.member) and not args.secure:
        raise ScenarioError("--ca and --member need --secure")
    if args.hosts is not None and args.topology != "routed":
        raise ScenarioError("--hosts K is for --topology routed")
    return args


def main(argv: list[str]) -> int:
    args = parse_run_args("cornet run", argv, "run a whole fleet of processes on loopback over Zenoh")
    from coordinator.signals import stop_on_signals
    with stop_on_signals():      # SIGTERM like Ctrl-C: forwarded to the children, who are waited for
        return _run(args)


def _check_options(args) -> None:
    """Every option and output path, before anything is designed, written or started."""
    from coordinator.record.options import check_recording_options, rotate_bytes_of
    from shared.keys import check_fleet
    check_recording_options(record_every=args.record_every, rotate_bytes=rotate_bytes_of(args),
                            rotate_seconds=args.rotate_seconds, connect=args.rerun_connect)
    if args.fleet is not None:
        check_fleet(args.fleet)
    check_writable(args.out, "--out", directory=True)
    check_writable(args.logs, "--logs", directory=True)
    check_writable(args.save, "--save")
    check_writable(args.rrd, "--rrd", parent_exists=args.out is None)   # --out creates the directory


def prepare_run(args, *, writes: bool = True):
    """Scenario, fault plan and design of a run, everything checked; the run id, fleet name and
    output directory chosen. -> (scenario, fault plan, fleet design, run id, out dir or None).
    `writes`: create the output directory (cornet run) or not (cornet plan)."""
    _check_options(args)
    sc = load_with_overrides(args.scenario, args)
    from shared.limits import check_memory
    check_memory(sc, sc.steps, stride=args.record_every,        # the coordinator's trajectories
                 hint="; shorten --duration or keep every N-th step with --record-every N", suggest_stride=True)
    from coordinator.runtime.faults import load_plan
    faults = load_plan(sc, args.faults)          # checked here, before anything starts
    if args.secure:                            # the CA and the members too
        from coordinator.launch.secure_run import fleet_of_ca, member_names
        member_names(args.member)
        if args.ca:
            args.fleet = fleet_of_ca(args.ca, args.fleet)
            from shared import pki
            pki.check_ca_key(args.ca)
        from coordinator.launch.secure_run import check_cert_hours
        check_cert_hours(args.cert_hours, sc.steps * sc.dt)
    from shared.design import design_fleet, require_convergent
    fd = design_fleet(sc)
    if not args.force:
        require_convergent(fd)          # before anything starts: exit 2 with the certificate's numbers
    from shared.names import run_id as make_run_id
    run_id = make_run_id(sc.name)             # never a path: safe characters, bounded, hashed
    # what a run leaves behind (a user's first contact: summary, recording and figures)
    out = Path(args.out) if args.out else (None if args.json else Path("runs") / run_id)
    if out is not None:
        if writes:
            out.mkdir(parents=True, exist_ok=True)
        args.rrd = args.rrd or str(out / "run.rrd")
        args.save = args.save or str(out / "trajectories.npz")
    args.fleet = args.fleet or f"run{uuid.uuid4().hex[:8]}"
    return sc, faults, fd, run_id, out


def plan_of(args, sc, faults, run_id: str, work: Path, out: Path | None, show: bool, fd=None) -> LaunchPlan:
    """The launch plan of the parsed options, with free loopback ports (and, with --c-agents,
    the C programs built from `fd`'s bundles)."""
    opts = RunOptions.of(args)
    n, r = process_count(opts, sc, faults, live_status=show)
    programs = None
    if opts.c_agents:
        from coordinator.embedded.c_fleet import build_c_agents, check_c_agents
        check_c_agents(opts, sc)                  # before anything is built
        programs = build_c_agents(fd, opts.c_agents) if fd is not None else {i: f"<C agent {i}>" for i in opts.c_agents}
    return make_plan(opts, sc, faults, fleet=args.fleet, run_id=run_id, work=work, out=out, ports=free_ports(n),
                     router_ports=free_ports(r), live_status=show, c_programs=programs,
                     secure_dir=(out if out is not None else work) if args.secure else None)


def _secure_setup(args, sc, plan: LaunchPlan):
    """Certificates, each process's own certificate directory and its config
    (coordinator/launch/secure_run.py), at the paths the plan names."""
    from coordinator.launch.secure_run import prepare
    links = plan.secure
    listen = {n: v["listen"][0] for n, v in links.items() if v["listen"]}
    dial = {n: v["dial"] for n, v in links.items()}
    modes = {n: v["mode"] for n, v in links.items() if "mode" in v}
    acl = {n: tuple(v["acl"]) for n, v in links.items() if v.get("acl") is not None}
    members = tuple(dict.fromkeys(tuple(args.member) + (("host/injector",) if plan.launcher() else ())))
    run_dir = Path(plan.out_dir) if plan.out_dir is not None else Path(plan.work_dir)
    return prepare(run_dir, sc, plan.fleet, listen, dial, members=members, ca_dir=args.ca, lease_ms=args.lease,
                   cert_hours=args.cert_hours, modes=modes or None, acl_peers=acl or None)


def _run(args) -> int:
    sc, faults, fd, run_id, out = prepare_run(args)
    tmp = tempfile.TemporaryDirectory(prefix="cornet-run-")
    work = Path(tmp.name)
    show = on_terminal(args.json)           # live status (coordinator/launch/status.py): a terminal, no --json
    plan = plan_of(args, sc, faults, run_id, work, out, show, fd)
    logdir = Path(args.logs) if args.logs else work
    logdir.mkdir(parents=True, exist_ok=True)
    for aid, b in fd.agents.items():
        (work / bundle_file(aid)).write_bytes(to_bytes(b))
    (work / bundle_file(0)).write_bytes(to_bytes(fd.leader))
    secure = _secure_setup(args, sc, plan) if args.secure else None
    fleet, K = plan.fleet, plan.steps
    groups = groups_of(plan)
    agent_nodes = plan.agent_processes()
    proc_names = [n.name for n in agent_nodes]
    result_path = Path(plan.result)
    active = faults.of_kind("kill", "pause", "inject")
    children: list[Child] = []
    t_launch, t_launch_wall = time.monotonic(), time.time()
    injector = session = status = None
    try:
        routers = [Child(n.name, list(n.argv), logdir) for n in plan.by_role("router")]
        children += routers                     # routers first: every process attaches to one
        launcher = plan.launcher()
        if launcher is not None:
            from agent.zenoh_io import add_zenoh_args, make_config, open_session
            from coordinator.cliutil import parser as _parser
            zp = _parser("launcher", "")
            add_zenoh_args(zp)
            session = open_session(make_config(zp.parse_args(list(launcher.argv))))
        # every node by its name in the fault plan; procs[name] is its current process (the
        # agents of a host share theirs)
        procs = SharedProcs({f"agent/{aid}": n.node for n in agent_nodes for aid in n.agents})
        by_node = {}
        for n in plan.nodes:
            if n.role in ("router", "launcher"):
                continue
            c = Child(n.name, list(n.argv), logdir)
            c.grace = n.grace
            children.append(c)
            by_node[n.node] = c
            if n.role != "plant":
                procs[n.node] = c
        plant_procs = {n.agents[0]: by_node[n.node] for n in plan.by_role("plant")}
        if show:
            status = FleetStatus(session, FleetKeys(fleet), fd, K, telemetry=not args.secure)
        if active:
            from coordinator.launch.injector import FaultInjector
            restarts = {}
            first_of = {aid: n for n in agent_nodes for aid in n.agents}

            def restart(name):
                """A node killed by the plan, started again: an agent or the leader with --rejoin,
                the coordinator with --resume (it takes the running fleet over)."""
                restarts[name] = k = restarts.get(name, 0) + 1
                node = plan.node(name) if name in ("coordinator", "leader") else first_of[int(name.split("/")[1])]
                label = {"coordinator": f"coordinator-resume{k}"}.get(name, f"{node.name}-restart{k}")
                c = Child(label, list(node.restart_argv), logdir)
                c.grace = node.grace
                children.append(c)
                return c
            injector = FaultInjector(session, FleetKeys(fleet), faults, K, sc.agent_ids, fd.leader.C0.shape[0],
                                     procs, restart, args.run_mode, seed=args.fault_seed,
                                     cohosted={f"agent/{a}": {f"agent/{b}" for b in g} for g in groups for a in g})
            injector.start()
        failed: dict[str, int] = {}
        expected = (lambda c: injector is not None and c.p.pid in injector.expected_exit)

        def note_exit(c, rc):
            if rc not in (None, 0) and c.name not in failed and not expected(c):
                failed[c.name] = rc
                print(f"cornet run: {c.name} exited with status {rc}\n{c.tail()}", file=sys.stderr)
        # the run lasts as long as its coordinator; one killed by the plan is waited for
        # until the injector has started its successor (--resume)
        while procs["coordinator"].p.poll() is None or expected(procs["coordinator"]):
            co = procs["coordinator"]
            for c in children:
                if c is not co:
                    note_exit(c, c.p.poll())
            if time.monotonic() - t_launch > plan.budget_s:
                print(f"cornet run: no result after {plan.budget_s:.0f} s; stopping the fleet", file=sys.stderr)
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
            note_exit(c, rc)
        stop_all(children)
        from coordinator.launch.outputs import recording_pattern, run_certificate, write_outputs
        if co.p.returncode not in (0, 1) or not result_path.exists():
            print(f"cornet run: the coordinator failed (status {co.p.returncode})\n{co.tail()}", file=sys.stderr)
            if args.rrd:                  # a killed coordinator wrote no footer: say so, and complete it
                from coordinator.record.rrd_repair import complete_recordings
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
        from coordinator.launch.topology import cut_off
        res["unreachable"] = {str(n): r for n, r in sorted(cut_off(res["died"], failed, plan_topology(plan),
                                                                   groups, proc_names).items())}
        res["died"] = [n for n in res["died"] if str(n) not in res["unreachable"]]
        if sc.switching.kind != "periodic" and args.save and Path(args.save).exists():
            from shared.besteffort import best_effort
            res["certificate"] = best_effort("certifying the run's switching signal", run_certificate, fd, res, args.save)
        if plant_procs:
            res["plants"] = {str(aid): plant_stats(c) for aid, c in plant_procs.items()}
        from coordinator.launch.attack_report import rejected_control, verdict
        res["rejected_control"] = rejected_control(res)
        attacked = verdict(res["rejected_control"], args.max_rejected)
        from coordinator.runtime.results import summary_table
        print(json_out.dumps(res, indent=1) if args.json else summary_table(res))
        if out is not None:
            write_outputs(fd, res, out, args, quiet=args.json)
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
            from coordinator.launch.secure_run import finish
            print(f"cornet run: {finish(secure)}", file=sys.stderr)
        tmp.cleanup()


def plan_topology(plan: LaunchPlan):
    """What topology.cut_off needs of the plan: its kind, routers and each process's router."""
    from types import SimpleNamespace
    routers = plan.by_role("router")
    index = {r.zenoh["listen"][0]: j for j, r in enumerate(routers)} if routers else {}
    # process index: 0 coordinator, 1 leader, 2.. agent processes (topology.Topology's order)
    order = [plan.node("coordinator"), plan.node("leader")] + plan.agent_processes()
    group = [index.get((n.zenoh.get("connect") or [None])[0], 0) for n in order]
    return SimpleNamespace(kind=plan.topology, routers=routers, group=group)
