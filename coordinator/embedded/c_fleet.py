"""`cornet run --c-agents 2,3`: those agents run as the compiled C program (agent/c/,
coordinator/embedded/c_build.py) beside the Python processes of the fleet.

zenoh-pico is a client (or a peer that does not route), so a C agent attaches to a Zenoh
router: in the default mesh the launch plan (coordinator/launch/plan.py) has one `cornet
router` more, which every Python process also dials, and every C agent is its client; in a
routed topology the C agent is a client of its group's router like every other process.
Everything else (coordinator, leader, recorder, fault plans) is unchanged: a C agent speaks
the same keys and messages. This module checks the option, builds the programs and writes a
C agent's command line (the C program's own flags, agent/c/cornet_agent.c).
"""
from __future__ import annotations

from shared.errors import ScenarioError


def parse_ids(text: str) -> list[int]:
    """'2,3' or '2-4' -> [2, 3] / [2, 3, 4] (the --agents syntax of cornet host)."""
    from agent.host import parse_agent_list
    return parse_agent_list(text)


def check_c_agents(opts, sc) -> None:
    """--c-agents against the scenario and the other options (RunOptions)."""
    ids = list(opts.c_agents)
    unknown = [i for i in ids if i not in sc.agent_ids]
    if unknown:
        raise ScenarioError(f"--c-agents {','.join(map(str, ids))}: no agent {unknown} in the scenario "
                            f"(agents {list(sc.agent_ids)})")
    for flag, bad in (("--secure", opts.secure), ("--agents-per-process N > 1", opts.agents_per_process > 1),
                      ("--plants process", opts.plants == "process"), ("--rerun-connect", bool(opts.rerun_connect))):
        if bad:
            raise ScenarioError(f"--c-agents with {flag}: a C agent has no TLS, host, plant-process or Rerun "
                                f"client yet (docs/embedded.md)")


def build_c_agents(fd, ids) -> dict[int, str]:
    """Each agent's program, built (or reused from the cache) from its bundle."""
    from coordinator.embedded import c_build
    from shared.codegen import CodegenError
    try:
        return {i: str(c_build.c_agent(fd.agents[i])) for i in ids}
    except CodegenError as exc:
        raise ScenarioError(f"--c-agents: {exc}") from None


def c_zenoh_flags(zflags: list[str]) -> list[str]:
    """The Zenoh flags zenoh-pico's agent takes (-m, -e, -l, --no-multicast-scouting) of a
    Python process's flags; --cfg KEY:VALUE is a zenoh-python setting, not zenoh-pico's."""
    z, i = [], 0
    while i < len(zflags):
        if zflags[i] in ("-e", "-l"):
            z += [zflags[i], numeric_endpoint(zflags[i + 1])]
            i += 2
        elif zflags[i] == "-m":
            z += zflags[i:i + 2]
            i += 2
        elif zflags[i] == "--no-multicast-scouting":
            z.append(zflags[i])
            i += 1
        else:
            i += 2
    return z


def numeric_endpoint(ep: str) -> str:
    """`tcp/HOST:PORT[...]` with HOST as an IP address: the statically linked C agent does not
    resolve names (agent/c/cornet_resolve.c), so the launcher does, as the Python process
    would at the same moment."""
    import ipaddress
    import socket
    proto, sep, rest = ep.partition("/")
    addr, tail = rest, ""
    for mark in ("?", "#"):
        if mark in addr:
            addr, tail = addr[:addr.index(mark)], addr[addr.index(mark):] + tail
    host, _, port = addr.rpartition(":")
    if not sep or not host or not port.isdigit():
        return ep
    bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        ipaddress.ip_address(bare)
        return ep
    except ValueError:
        pass
    try:
        ip = socket.getaddrinfo(bare, int(port), type=socket.SOCK_STREAM)[0][4][0]
    except OSError as exc:
        raise ScenarioError(f"--c-agents: cannot resolve the host of endpoint {ep} ({exc})") from None
    return f"{proto}/{'[' + ip + ']' if ':' in ip else ip}:{port}{tail}"


def c_agent_argv(program: str, aid: int, zflags: list[str], fleet: str, run_mode: str) -> list[str]:
    """The C agent's command line (an absolute program path: the supervisor runs it as it is)."""
    import os
    argv = [program, "--id", str(aid), *c_zenoh_flags(zflags), "--fleet", fleet, "--run-mode", run_mode]
    prio = os.environ.get("CORNET_C_RT_PRIORITY", "")      # SCHED_FIFO for realtime C agents (opt-in)
    if prio and run_mode == "realtime":
        if not (prio.isdigit() and 1 <= int(prio) <= 99):
            raise ScenarioError(f"CORNET_C_RT_PRIORITY={prio}: a SCHED_FIFO priority is 1..99")
        argv += ["--priority", prio]
    return argv
