"""`cornet run --c-agents 2,3`: those agents run as the compiled C program (agent/c/,
coordinator/c_build.py) beside the Python processes of the fleet.

zenoh-pico is a client (or a peer that does not route), so a C agent attaches to a Zenoh
router: in the default mesh the launcher starts one `cornet router` more, every Python
process also dials it (an extra --peer endpoint) and every C agent is its client; in a
routed topology the C agent is a client of its group's router like every other process.
Everything else (coordinator, leader, recorder, fault plans) is unchanged: a C agent speaks
the same keys and messages. coordinator/fleet.py calls `prepare` and `CFleet.argv`.
"""
from __future__ import annotations

from shared.errors import ScenarioError


def parse_ids(text: str) -> list[int]:
    """'2,3' or '2-4' -> [2, 3] / [2, 3, 4] (the --agents syntax of cornet host)."""
    from agent.host import parse_agent_list
    return parse_agent_list(text)


class CFleet:
    def __init__(self, ids, programs: dict, router_endpoint: str | None, peers=()):
        self.ids = set(ids)
        self.programs = programs
        self.endpoint = router_endpoint
        # the router dials the --peer endpoints too (a monitor or test session): what they
        # publish reaches the C agents through it, as it reaches every Python peer directly
        self.router_argv = (["router", "-l", router_endpoint, "--no-multicast-scouting",
                             *[x for e in peers for x in ("-e", e)]] if router_endpoint else None)

    def argv(self, aid: int, fleet: str, run_mode: str, zflags: list[str]) -> list[str]:
        """The C agent's command line (an absolute program path: coordinator/fleet.py Child
        runs it as it is). Mesh: a client of the launcher's router; routed: the client flags
        of its group (`zflags`)."""
        if self.endpoint:
            z = ["-m", "client", "-e", self.endpoint]
        else:
            z, i = [], 0
            while i < len(zflags):
                if zflags[i] in ("-m", "-e", "-l"):
                    z += zflags[i:i + 2]
                    i += 2
                elif zflags[i] == "--no-multicast-scouting":
                    z.append(zflags[i])
                    i += 1
                else:
                    i += 2            # --cfg KEY:VALUE: a zenoh-python setting, not zenoh-pico's
        return [str(self.programs[aid]), "--id", str(aid), *z, "--fleet", fleet, "--run-mode", run_mode]


def prepare(args, fd) -> CFleet | None:
    """Check --c-agents against the scenario and the other options, build (or reuse) each
    program, and in a mesh pick the router's endpoint (added to args.peer)."""
    if not args.c_agents:
        return None
    ids = parse_ids(args.c_agents)
    sc = fd.scenario
    unknown = [i for i in ids if i not in sc.agent_ids]
    if unknown:
        raise ScenarioError(f"--c-agents {args.c_agents}: no agent {unknown} in the scenario (agents {list(sc.agent_ids)})")
    for flag, bad in (("--secure", args.secure), ("--agents-per-process N > 1", args.agents_per_process > 1),
                      ("--plants process", args.plants == "process"), ("--rerun connect", bool(args.connect))):
        if bad:
            raise ScenarioError(f"--c-agents with {flag}: a C agent has no TLS, host, plant-process or Rerun "
                                f"client yet (docs/embedded.md)")
    from coordinator import c_build
    from shared.codegen import CodegenError
    try:
        programs = {i: c_build.c_agent(fd.agents[i]) for i in ids}
    except CodegenError as exc:
        raise ScenarioError(f"--c-agents: {exc}") from None
    endpoint, peers = None, list(args.peer)
    if args.topology == "mesh":
        from coordinator.fleet import free_ports
        from coordinator.topology import endpoint as ep
        endpoint = ep(free_ports(1)[0])
        args.peer = peers + [endpoint]
    return CFleet(ids, programs, endpoint, peers)
