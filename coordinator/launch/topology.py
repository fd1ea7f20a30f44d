"""How `cornet run` places a fleet's processes and links them (pure: no processes, no I/O).

    agent_groups(ids, N)      the agents of each agent process (`--agents-per-process N`)
    Topology.mesh(n)          every process listens on its own port and dials every one
                              started before it (Zenoh 1.x peers do not relay: a full mesh)
    Topology.routed(n, P, K)  K routers linked to each other (one dialer per pair); the P
                              agent processes split into K contiguous groups, each attached
                              to its group's router only; coordinator, leader (and the
                              injector) attached to router 0. No process needs another's endpoint.

Attached processes run in **client** mode. A router forwards everything for its clients
(a Zenoh 1.x peer expects a direct link to every peer it talks to and is not relayed),
declares their subscriptions and liveliness tokens onward, and retracts them when the
client's session goes; a client whose router dies keeps retrying it (`connect/retry`), so
a restarted router gets its group back. Peers would either need the full mesh again or
gossip to discover each other, which is what the routers are there to avoid.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from agent.zenoh_io import zenoh_argv
from shared.errors import ScenarioError

TOPOLOGIES = ("mesh", "routed")


def agent_groups(ids, per_process: int) -> list[list[int]]:
    """The scenario's agents in order, `per_process` to a process (the last may hold fewer)."""
    if per_process < 1:
        raise ScenarioError(f"--agents-per-process {per_process}: must be at least 1")
    ids = list(ids)
    return [ids[i:i + per_process] for i in range(0, len(ids), per_process)]


def check_hosts(K: int, n_agent_procs: int) -> None:
    if K < 1:
        raise ScenarioError(f"--hosts {K}: must be at least 1")
    if K > n_agent_procs:
        raise ScenarioError(f"--hosts {K} is larger than the number of agent processes ({n_agent_procs}; "
                            f"--agents-per-process sets how many agents share one)")


def split(n: int, k: int) -> list[int]:
    """Group index of each of n items, k contiguous groups whose sizes differ by at most one."""
    base, extra = divmod(n, k)
    out = []
    for g in range(k):
        out += [g] * (base + (1 if g < extra else 0))
    return out


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@dataclass
class Topology:
    """Zenoh flags of each process (index: 0 coordinator, 1 leader, 2.. agent processes,
    then extras such as the injector) and the routers to start first."""
    kind: str
    flags: list[list[str]]
    routers: list[list[str]] = field(default_factory=list)    # argv after `cornet router`
    group: list[int] = field(default_factory=list)            # router of each process (routed)

    @staticmethod
    def mesh(ports: list[int], peer=(), cfg=()) -> "Topology":
        ends = [endpoint(p) for p in ports]
        # each pair dialed by one side only (the later process dials the earlier): two peers
        # dialing each other can stay split after a partition (zenoh issue #2806)
        flags = [zenoh_argv(listen=[ends[i]], connect=ends[:i] + list(peer), cfg=cfg) for i in range(len(ports))]
        return Topology("mesh", flags)

    @staticmethod
    def routed(n_procs: int, n_agent_procs: int, router_ports: list[int], peer=(), cfg=(),
               first_agent: int = 2) -> "Topology":
        K = len(router_ports)
        check_hosts(K, n_agent_procs)
        ends = [endpoint(p) for p in router_ports]
        routers = [zenoh_argv(mode="router", listen=[ends[g]], connect=ends[:g] + (list(peer) if g == 0 else []),
                              cfg=cfg) for g in range(K)]
        agent_group = split(n_agent_procs, K)
        # the agent processes from index `first_agent` on; everything else on router 0
        group = [0] * first_agent + agent_group + [0] * (n_procs - first_agent - n_agent_procs)
        flags = [zenoh_argv(mode="client", connect=[ends[g]], cfg=cfg) for g in group]
        return Topology("routed", flags, routers, group)


def cut_off(died, failed, topo: Topology, groups: list[list[int]], proc_names: list[str]) -> dict[int, str]:
    """Nodes the coordinator lost whose own process did not fail, behind a router that did:
    node id -> that router's name. They are unreachable (cut off), not dead: a routed
    topology's client talks to its group's router only. `failed`: child name -> exit status
    of the children that failed; process 1 is the leader, 2.. the agent processes (`groups`:
    the agent ids of each, `proc_names` their child names)."""
    if topo.kind != "routed":
        return {}
    gone = {r for r in range(len(topo.routers)) if f"router-{r}" in failed}
    out: dict[int, str] = {}
    members = [(1, "leader", [0])] + [(2 + j, proc_names[j], g) for j, g in enumerate(groups)]
    for idx, name, nodes in members:
        r = topo.group[idx]
        if r in gone and name not in failed:
            out.update({n: f"router-{r}" for n in nodes if n in died})
    return out
