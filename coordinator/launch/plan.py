"""The launch plan of `cornet run`: scenario + options -> every process as data (pure).

`make_plan` starts nothing, opens nothing and writes nothing: given the scenario, the run's
options (`RunOptions`, parsed once by the run command) and the ports and directories the
launcher chose, it says which processes a fleet is, in which order they start, what each
one holds (its agents, its plant binding), how it joins Zenoh (mode, endpoints or its
secure config), its certificate directory, what it runs again when a fault plan kills it,
and where the run's outputs go. The supervisor (coordinator/launch/supervisor.py) starts,
watches and stops what the plan lists; `cornet plan ... --json` prints it.

The plan is the one place a child's command line is written: each argv is what that
node's own parser takes (tests/test_launch_plan.py parses every argv of every combination
with the node's parser).
"""
from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from pathlib import Path

from agent.host import format_agent_list
from agent.zenoh_io import zenoh_argv
from coordinator.launch.topology import Topology, agent_groups, check_hosts
from shared import pki
from shared.cli_args import argv_of
from shared.keys import LEADER_ID
from shared.names import bundle_file
from shared.errors import ScenarioError

# grace (s) a child has between SIGINT and SIGKILL when the fleet stops
GRACE = 1.5
RECORDING_GRACE = 10.0          # the coordinator completing a recording
LOCKSTEP_AGENT_STEP_S = 2e-4        # a launch plan's budget per agent step in lockstep (make_plan)
# lockstep: a put blocked on a full queue (a receiver slower than its senders: a coordinator
# starved of CPU) waits this long before Zenoh closes the link (its default: 5 s; 1,000 agents
# at load 12 lost every host's link to the coordinator, each agent "lost", the run undone);
# a dead or paused peer is still found by the lease (--lease), which does not wait for this
BLOCK_CLOSE_KEY = "transport/link/tx/queue/congestion_control/block/wait_before_close"
LOCKSTEP_BLOCK_CLOSE_S = 60.0

PLAN_VERSION = 1
AGENT_ROLES = ("agent", "c-agent", "host")      # the processes that hold agents


@dataclass(frozen=True)
class RunOptions:
    """The options of `cornet run` that shape the plan, typed (built once from the parsed
    command line by `RunOptions.of`)."""
    scenario: str
    run_mode: str = "lockstep"
    overrides: tuple[tuple[str, str], ...] = ()    # (dt|duration|delay|discretization, value)
    bundles: str = "file"
    window: int = 0
    timeout: float = 0.0
    stale: int = 0
    record_every: int = 1
    rotate_mb: float | None = None
    rotate_seconds: float | None = None
    faults: str | None = None
    save: str | None = None
    rrd: str | None = None
    rerun_connect: str | None = None
    rerun_serve: bool = False
    meas_stale: int | None = None
    plants: str = "agent"
    agents_per_process: int = 1
    topology: str = "mesh"
    routers: int | None = None
    lease_ms: int | None = None
    connect: tuple[str, ...] = ()                   # every child also dials these endpoints
    secure: bool = False
    members: tuple[str, ...] = ()
    c_agents: tuple[int, ...] = ()                  # agents run as the compiled C program (docs/embedded.md)

    @staticmethod
    def of(args) -> "RunOptions":
        ov = tuple((k, str(getattr(args, k))) for k in ("dt", "duration", "delay", "discretization")
                   if getattr(args, k, None) is not None)
        return RunOptions(
            scenario=args.scenario, run_mode=args.run_mode, overrides=ov, bundles=args.bundles,
            window=args.window, timeout=args.timeout, stale=args.stale, record_every=args.record_every,
            rotate_mb=args.rotate_mb, rotate_seconds=args.rotate_seconds, faults=args.faults, save=args.save,
            rrd=args.rrd, rerun_connect=args.rerun_connect, rerun_serve=args.rerun_serve,
            meas_stale=args.meas_stale, plants=args.plants, agents_per_process=args.agents_per_process,
            topology=args.topology, routers=args.hosts, lease_ms=args.lease, connect=tuple(args.connect),
            secure=args.secure, members=tuple(args.member), c_agents=tuple(_c_ids(getattr(args, "c_agents", None))))


@dataclass(frozen=True)
class NodePlan:
    """One process of the fleet."""
    name: str                       # child name (logs: <name>.out/.err): coordinator, agent-3, host-1-2, ...
    role: str                       # router | coordinator | leader | agent | c-agent | host | plant | launcher
    node: str                       # its name in fault plans and the policy: agent/3, plant/3, router/0, ...
    agents: tuple[int, ...] = ()    # the agents it holds (agent, host) or serves (plant)
    argv: tuple[str, ...] = ()      # after `cornet` (the launcher: its Zenoh flags only)
    restart_argv: tuple[str, ...] | None = None    # when a fault plan kills it: --rejoin / --resume
    plants: tuple[str, ...] = ()    # what is behind each of its agents' controller (aligned with agents)
    zenoh: dict = field(default_factory=dict)      # mode, listen, connect, config
    pki: str | None = None          # its certificate directory (a secure fleet)
    grace: float = GRACE


@dataclass(frozen=True)
class LaunchPlan:
    version: int
    scenario: str
    fleet: str
    run_id: str
    run_mode: str
    steps: int
    work_dir: str                   # bundles, result, checkpoints, journal (deleted after the run)
    out_dir: str | None             # what the run leaves behind
    result: str                     # the coordinator's result document
    topology: str
    nodes: tuple[NodePlan, ...]     # in start order (routers first); the launcher last, if any
    budget_s: float                 # no result after this long: the fleet is stopped
    secure: dict | None = None      # node -> {"listen": [...], "dial": [...]} for the secure set-up

    def children(self) -> list[NodePlan]:
        return [n for n in self.nodes if n.role != "launcher"]

    def node(self, name: str) -> NodePlan:
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)

    def by_role(self, role: str) -> list[NodePlan]:
        return [n for n in self.nodes if n.role == role]

    def agent_processes(self) -> list[NodePlan]:
        return [n for n in self.nodes if n.role in AGENT_ROLES]

    def launcher(self) -> NodePlan | None:
        got = self.by_role("launcher")
        return got[0] if got else None

    def doc(self) -> dict:
        """The plan as a JSON document (`cornet plan --json`)."""
        d = asdict(self)
        d["nodes"] = [asdict(n) for n in self.nodes]
        return d


@functools.lru_cache(maxsize=None)
def node_parser(role: str):
    """The parser of a node's command (`cornet <role>`): the one place its flags are spelled."""
    import importlib
    from coordinator.cli import COMMANDS
    return importlib.import_module(COMMANDS[role][0]).build_parser()


@functools.lru_cache(maxsize=None)
def launcher_parser():
    """The launcher's own session (fault injector, live status): Zenoh's flags and the fleet's."""
    from agent.zenoh_io import add_zenoh_args
    from shared.cli_args import OneLineParser
    p = OneLineParser(prog="launcher")
    add_zenoh_args(p)
    return p


def _c_ids(text: str | None) -> list[int]:
    if not text:
        return []
    from coordinator.embedded.c_fleet import parse_ids
    return parse_ids(text)


def node_of_child(name: str) -> str:
    """Child name -> policy node: agent-3 -> agent/3, injector -> host/injector, host-1-2 ->
    host/agents-1-2 (a host holds the roles of its agents, shared/policy.py host_node)."""
    if name.startswith("host-"):
        from agent.host import parse_agent_list
        from shared.policy import host_node
        return host_node(parse_agent_list(name[len("host-"):]))
    return "host/injector" if name == "injector" else name.replace("-", "/", 1)


def _secure_links(names: list[str], ports: list[int], connect) -> dict:
    """Each secure child listens on its own tls/ port and dials the ones before it (and the
    --connect endpoints); the launcher's session (host/injector) and extra members dial all."""
    from shared.policy import tls_endpoint
    nodes = [node_of_child(n) for n in names]
    listen = {n: f"tls/127.0.0.1:{port}" for n, port in zip(nodes, ports) if n != "host/injector"}
    order = [n for n in nodes if n in listen]
    peers = [tls_endpoint(e) for e in connect]
    out = {n: {"listen": [listen[n]], "dial": [listen[m] for m in order[:order.index(n)]] + peers} for n in order}
    return out


@dataclass(frozen=True)
class Placement:
    """Processes on real hosts (`cornet plan --deploy HOSTS.toml`): each node's listen
    endpoint, and where every host keeps its Zenoh configs and certificates. Every process
    then joins Zenoh through its config file (-c), which holds its endpoints."""
    listen: dict                    # node -> "tcp/ADDR:PORT" (members without a port: absent)
    config_dir: str = "/etc/cornet/zenoh"
    pki_dir: str | None = None      # a secure fleet: where each host keeps ca.crt and its nodes' files


def _placed_links(names: list[str], placement: Placement) -> dict:
    """Each placed process listens on its endpoint and dials the ones started before it;
    the members the hosts file names without a port dial every listener."""
    nodes = [node_of_child(n) for n in names]
    missing = [n for n in nodes if n not in placement.listen]
    if missing:
        raise ScenarioError(f"the hosts file places no process for {missing} (each needs host and port)")
    order = [placement.listen[n] for n in nodes]
    return {n: {"listen": [placement.listen[n]], "dial": order[:j]} for j, n in enumerate(nodes)}


def _links(opts: RunOptions, names: list[str], ports: list[int], topo: Topology, launcher: bool,
           placement: Placement | None) -> dict | None:
    """node -> {"listen", "dial"[, "mode", "acl"]} of a fleet whose processes join Zenoh through a
    config file (a secure run, a deployment), None otherwise (flags from the topology)."""
    if placement is not None:
        return _placed_links(names, placement)
    if not opts.secure:
        return None
    if opts.topology == "routed":
        # each process a client of its group's router, whose policy names that router only
        from coordinator.launch.secure_run import routed_links
        members = tuple(dict.fromkeys(tuple(opts.members) + (("host/injector",) if launcher else ())))
        listen, dial, modes, acl = routed_links([node_of_child(n) for n in names], topo.group,
                                                [r[r.index("-l") + 1] for r in topo.routers], members)
        return {n: {"listen": [listen[n]] if n in listen else [], "dial": dial.get(n, []), "mode": modes.get(n, "peer"),
                    "acl": list(acl[n]) if acl.get(n) is not None else None}
                for n in dict.fromkeys(list(listen) + list(dial))}
    links = _secure_links(names, ports, opts.connect)
    for m in opts.members:               # extra members dial every process
        links[m] = {"listen": [], "dial": [v["listen"][0] for v in links.values() if v["listen"]]}
    if launcher:
        links["host/injector"] = {"listen": [], "dial": [v["listen"][0] for k, v in links.items()
                                                         if v["listen"] and k not in opts.members]}
    return links


def make_plan(opts: RunOptions, sc, faults, *, fleet: str, run_id: str, work: Path, out: Path | None,
              ports: list[int], router_ports: list[int], live_status: bool = False,
              secure_dir: Path | None = None, placement: Placement | None = None,
              c_programs: dict[int, str] | None = None) -> LaunchPlan:
    """The fleet of `opts` for scenario `sc` and fault plan `faults` (coordinator/runtime/
    faults.py FaultPlan). `ports`: one free loopback port per process of the mesh (see
    `process_count`); `router_ports`: one per router of a routed topology (and, for C agents
    in a mesh, one more: the router they are clients of). `c_programs`: the built program of
    each of `opts.c_agents` (coordinator/embedded/c_fleet.py). `live_status`:
    the launcher keeps a session of its own for the status line. `secure_dir`: where the
    secure set-up writes pki/ and zenoh/ (a secure run)."""
    if opts.routers is not None and opts.topology != "routed":
        raise ScenarioError("--hosts K is for --topology routed")
    groups = agent_groups(sc.agent_ids, opts.agents_per_process)
    hosted = opts.agents_per_process > 1
    plants = opts.plants == "process"
    if opts.topology == "routed":
        check_hosts(opts.routers or 1, len(groups))
    adapters = {a.id: a.plant.adapter for a in sc.agents}
    if opts.c_agents:
        from coordinator.embedded.c_fleet import check_c_agents
        check_c_agents(opts, sc)
        if set(opts.c_agents) - set(c_programs or {}):
            raise ValueError("make_plan: a program is needed for every C agent")
    if hosted and opts.bundles == "zenoh" and not plants:
        named = {i: s for i, s in adapters.items() if s not in ("sim", "")}
        if named:
            raise ScenarioError(f"--bundles zenoh with --agents-per-process: agents {sorted(named)} name plant "
                                f"adapters ({', '.join(sorted(set(named.values())))}), and a bundle served over the "
                                f"network never chooses code; hosts read them from bundle files (--bundles file)")
    active = faults.of_kind("kill", "pause", "inject")
    kills = bool(faults.of_kind("kill"))
    launcher = bool(active) or live_status
    proc_names = [f"host-{format_agent_list(g)}" if hosted else f"agent-{g[0]}" for g in groups]
    plant_names = [f"plant-{i}" for i in sc.agent_ids] if plants else []
    # process index = start order: each process dials the ones before it
    names = ["coordinator", "leader"] + plant_names + proc_names + (["injector"] if launcher else [])
    first_agent = 2 + len(plant_names)
    if len(ports) != len(names):
        raise ValueError(f"make_plan: {len(names)} ports needed, {len(ports)} given")
    cfg = [f"transport/link/tx/lease:{opts.lease_ms}"] if opts.lease_ms else []
    if opts.run_mode == "lockstep":     # back-pressure, not a closed link (LOCKSTEP_BLOCK_CLOSE_S)
        cfg.append(f"{BLOCK_CLOSE_KEY}:{int(LOCKSTEP_BLOCK_CLOSE_S * 1e6)}")
    c_router = None
    n_routers = (opts.routers or 1) if opts.topology == "routed" else 0
    if len(router_ports) != n_routers + (1 if opts.c_agents and opts.topology == "mesh" else 0):
        raise ValueError(f"make_plan: {n_routers} router ports needed (+1 for C agents in a mesh), "
                         f"{len(router_ports)} given")
    connect = tuple(opts.connect)
    if opts.c_agents and opts.topology == "mesh":
        # zenoh-pico is a client: the C agents' router, dialed by every Python process too
        from coordinator.launch.topology import endpoint
        c_router = endpoint(router_ports[-1])
        connect += (c_router,)
    if opts.topology == "routed":
        topo = Topology.routed(len(names), len(groups), router_ports, connect, cfg, first_agent)
    else:
        topo = Topology.mesh(ports, connect, cfg)
    secure = _links(opts, names, ports, topo, launcher, placement)
    run = {"fleet": fleet, "run_mode": opts.run_mode}

    def zflags(idx: int) -> tuple[list[str], dict, dict]:
        """(Zenoh flags, zenoh description, the node's fleet options) of process `idx` of `names`."""
        if placement is not None:
            node = node_of_child(names[idx])
            conf = f"{placement.config_dir}/{pki.file_stem(node)}.json5"
            # a secure fleet's signatures cover the run id: every process is told it
            return zenoh_argv(config=conf), {"config": conf, **secure[node]}, {
                **run, "pki": placement.pki_dir, "run_id": run_id if placement.pki_dir else None}
        if secure is not None:      # its own certificate directory; signatures cover the run id
            node = node_of_child(names[idx])
            conf = str(secure_dir / "zenoh" / f"{pki.file_stem(node)}.json5")
            own = str(secure_dir / "pki" / pki.file_stem(node))
            mode = secure[node].get("mode", "peer")
            return (zenoh_argv(mode=mode, config=conf), {"config": conf, **secure[node]},
                    {**run, "pki": own, "run_id": run_id})
        f = topo.flags[idx]
        return f, _describe(f), dict(run)

    def node(name, role, node_name, z, zd, values, restart=None, **kw) -> NodePlan:
        """A process whose command line its own parser writes (shared.cli_args.argv_of)."""
        p = node_parser(role)
        argv = (role, *argv_of(p, **values), *z)           # its own options first: `agent --id 3 ...`
        again = None if restart is None else (role, *argv_of(p, **values, **restart), *z)
        return NodePlan(name, role, node_name, argv=argv, restart_argv=again, zenoh=zd, pki=values.get("pki"), **kw)

    work = Path(work)
    bundle = (lambda n: None) if opts.bundles == "zenoh" else (lambda n: str(work / bundle_file(n)))
    result = str(work / "result.json")
    recording = bool(opts.rrd or opts.rerun_connect or opts.rerun_serve)
    nodes: list[NodePlan] = []
    for r, rargv in enumerate(topo.routers):        # routers first: every process attaches to one
        if secure is not None:                      # its TLS and access control are its config
            conf = str(secure_dir / "zenoh" / f"{pki.file_stem(f'router/r{r}')}.json5")
            nodes.append(NodePlan(f"router-{r}", "router", f"router/r{r}", argv=("router", *zenoh_argv(
                mode="router", config=conf)), zenoh={"config": conf, **secure[f"router/r{r}"]}))
            continue
        nodes.append(NodePlan(f"router-{r}", "router", f"router/r{r}", argv=("router", *rargv), zenoh=_describe(rargv)))
    if c_router is not None:      # it dials the --connect endpoints too: what they publish reaches the C agents
        rargv = zenoh_argv(mode="router", listen=[c_router], connect=list(opts.connect))
        nodes.append(NodePlan("router-c", "router", "router/c", argv=("router", *rargv), zenoh=_describe(rargv)))

    z, zd, v = zflags(0)
    v.update(scenario=opts.scenario, **dict(opts.overrides), window=opts.window, timeout=opts.timeout,
             stale=opts.stale, result=result, run_id=run_id, record_every=opts.record_every, rotate_mb=opts.rotate_mb,
             rotate_seconds=opts.rotate_seconds, faults=opts.faults, save=opts.save, rrd=opts.rrd,
             rerun_connect=opts.rerun_connect, rerun_serve=opts.rerun_serve,
             # the launcher's fault injector must reach every node before step 0 (runtime/coordinator.py)
             await_injector=bool(active) and placement is None,
             # on loopback the launcher has designed the fleet into work/; a deployed coordinator designs it
             bundle_dir=str(work) if placement is None else None,
             # what --resume takes over from
             journal=str(work / "coordinator.runtime.journal") if any(f.agent is None for f in faults.of_kind("kill", "pause"))
             else None)
    nodes.append(node("coordinator", "coordinator", "coordinator", z, zd, v, {"resume": True},
                      grace=RECORDING_GRACE if recording else GRACE))
    z, zd, v = zflags(1)
    nodes.append(node("leader", "leader", "leader", z, zd, {**v, "bundle": bundle(LEADER_ID)}, {"rejoin": True}))
    if plants:
        for j, aid in enumerate(sc.agent_ids):
            z, zd, v = zflags(2 + j)
            v.update(id=aid, bundle=bundle(aid), json=True, plant=adapters[aid] if opts.bundles == "zenoh" else None)
            nodes.append(node(f"plant-{aid}", "plant", f"plant/{aid}", z, zd, v, agents=(aid,), plants=(adapters[aid],)))
    for j, g in enumerate(groups):
        z, zd, v = zflags(first_agent + j)
        if g[0] in opts.c_agents:
            from coordinator.embedded.c_fleet import c_agent_argv
            cz = zenoh_argv(mode="client", connect=[c_router]) if c_router is not None else z
            argv = tuple(c_agent_argv(c_programs[g[0]], g[0], cz, fleet, opts.run_mode))
            nodes.append(NodePlan(proc_names[j], "c-agent", f"agent/{g[0]}", agents=(g[0],), argv=argv,
                                  restart_argv=argv + ("--rejoin",), plants=("c",), zenoh=_describe(cz)))
            continue
        # the agents log their own entities into the same recording
        v.update(rerun_connect=opts.rerun_connect, meas_stale=opts.meas_stale)
        if opts.rerun_connect:
            v["run_id"] = run_id
        if hosted:
            v.update(agents=format_agent_list(g), bundle_dir=None if opts.bundles == "zenoh" else str(work),
                     checkpoint_dir=str(work) if kills else None, plant="zenoh" if plants else None)
            held = tuple("zenoh" if plants else adapters[i] for i in g)
        else:
            held = ("zenoh" if plants else adapters[g[0]],)
            # a bundle served over the network never chooses code or files (agent/adapters.py
            # network_adapter_refusal): the launcher names the scenario's adapter itself
            named = adapters[g[0]] if opts.bundles == "zenoh" and adapters[g[0]] not in ("sim", "") else None
            v.update(id=g[0], bundle=bundle(g[0]), checkpoint=str(work / f"agent-{g[0]}.ckpt") if kills else None,
                     plant="zenoh" if plants else named)
        nodes.append(node(proc_names[j], "host" if hosted else "agent", f"agent/{g[0]}", z, zd, v, {"rejoin": True},
                          agents=tuple(g), plants=held))
    if launcher:
        z, zd, v = zflags(len(names) - 1)
        nodes.append(NodePlan("injector", "launcher", "host/injector", argv=tuple(z + argv_of(launcher_parser(), **v)),
                              zenoh=zd, pki=v.get("pki")))
    K = sc.steps
    budget = 60.0 + (K * sc.dt if opts.run_mode == "realtime" else K / 200.0) + 0.5 * len(names)   # start-up
    # lockstep: the work, 0.2 ms an agent step (1,000 hosted agents ran 0.14 ms at load 10 on 2 cores)
    budget += 0 if opts.run_mode == "realtime" else K * len(sc.agent_ids) * LOCKSTEP_AGENT_STEP_S
    budget += sum(10.0 for f in faults.faults if f.kind in ("kill", "pause"))
    return LaunchPlan(PLAN_VERSION, opts.scenario, fleet, run_id, opts.run_mode, K, str(work),
                      None if out is None else str(out), result, opts.topology, tuple(nodes), budget, secure)


def process_count(opts: RunOptions, sc, faults, live_status: bool = False) -> tuple[int, int]:
    """(ports for the processes of the mesh, ports for the routers) `make_plan` needs."""
    n = 2 + len(agent_groups(sc.agent_ids, opts.agents_per_process))
    n += len(sc.agent_ids) if opts.plants == "process" else 0
    n += 1 if (faults.of_kind("kill", "pause", "inject") or live_status) else 0
    routers = (opts.routers or 1) if opts.topology == "routed" else 0
    return n, routers + (1 if opts.c_agents and opts.topology == "mesh" else 0)


def _describe(flags: list[str]) -> dict:
    """Zenoh flags -> {"mode", "listen", "connect", "cfg"} (the plan's description)."""
    d = {"mode": "peer", "listen": [], "connect": [], "cfg": []}
    it = iter(flags)
    for f in it:
        if f in ("-m", "--mode"):
            d["mode"] = next(it)
        elif f in ("-l", "--listen"):
            d["listen"].append(next(it))
        elif f in ("-e", "--connect"):
            d["connect"].append(next(it))
        elif f == "--cfg":
            d["cfg"].append(next(it))
        elif f in ("-c", "--config"):
            d["config"] = next(it)
    return d


def groups_of(plan: LaunchPlan) -> list[list[int]]:
    """The agents of each agent process, in order."""
    return [list(n.agents) for n in plan.agent_processes()]
