"""Who may say what in a trusted fleet: each role's capabilities, derived from the key
layout (shared/keys.py), and the Zenoh access-control and TLS configuration of every
process derived from them (docs/security.md). Pure functions: no I/O, no zenoh import.

A capability set says what a node *emits* and what it may *receive*:

    put         keys it publishes                  (ACL message "put")
    sub         keys it subscribes to              ("declare_subscriber")
    token       liveliness tokens it declares      ("liveliness_token")
    lv_sub      liveliness it watches              ("declare_liveliness_subscriber", "liveliness_query")
    query       keys it queries                    ("query"; the replies come back as "reply")
    queryable   keys it serves                     ("declare_queryable", "reply")

Roles (node names of shared/pki.py):

    agent/<i>       put its own out, telemetry, progress, report; tokens: its own alive token
                    and the edge tokens it declares as a receiver; subscribes to the outputs of
                    the nodes it may hear (any graph of the scenario), to its own assign and to
                    the clock; queries its own bundle
    leader          put its own out, telemetry, progress, report; its alive token; the clock
    coordinator     put every assign, the clock and switch decisions; subscribes to progress,
                    reports, telemetry, faults and switch commands; serves every bundle; its
                    alive token
    plant/<i>       agent i's plant in its own process (`cornet plant`): puts its measurements
                    and its final stats, subscribes to agent i's commands and the clock, its
                    liveliness token; queries agent i's bundle (agent i, in turn, puts the
                    commands and subscribes to the measurements of its own plant only)
    observer/<n>    subscribes to telemetry, nothing else (a recorder, a viewer bridge)
    host/agents-<list>  a process running several agents (`cornet host --agents LIST`, `host_node`):
                    exactly the union of the roles of the agents it runs, nothing else
    host/<n>        (any other name) the launcher's own session (fault injector) or an operator (`cornet switch`):
                    put on the faults and switch keys, reads switch decisions; reads
                    progress, the clock, liveliness and the agents' outputs (it never puts on them: its bad
                    samples of an "inject" fault are dropped by the policy)
    router/<n>      relays for its clients: every message any member may send (the clients'
                    own ACL is enforced by the router, whose ingress from each client is the
                    client's capability set)

A process's Zenoh ACL (`acl_config`) is default deny, one subject per peer common name,
and for each peer R: ingress = what R emits (R's put, token, queries, ...) plus R's
declarations of what it may receive; egress = samples on the keys R may receive, and this
process's own declarations and tokens to peers that can receive them at all. So a member can only put on its own keys, declare its
own tokens and subscribe to what its role may hear, whatever its own config says: every
honest receiver enforces it. Zenoh 1.x peers do not relay, so the subject of a message is
its origin; through a router it is the router, and the router enforces the origin's rules.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from .errors import ScenarioError
from .keys import LEADER_ID, FleetKeys, check_fleet, node_ids

# ACL message names of Zenoh 1.x (DEFAULT_CONFIG.json5, access_control.rules[].messages)
_ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


@dataclass(frozen=True)
class Capabilities:
    put: tuple[str, ...] = ()
    sub: tuple[str, ...] = ()
    token: tuple[str, ...] = ()
    lv_sub: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    queryable: tuple[str, ...] = ()

    def union(self, other: "Capabilities") -> "Capabilities":
        u = lambda a, b: tuple(dict.fromkeys(a + b))
        return Capabilities(*(u(getattr(self, f), getattr(other, f)) for f in _FIELDS))


_FIELDS = ("put", "sub", "token", "lv_sub", "query", "queryable")


@dataclass(frozen=True)
class FleetLayout:
    """What a policy needs to know of a fleet: its name, agent ids, which nodes each agent
    may hear (union over the scenario's graphs; 0 is the leader), and the extra members."""
    fleet: str
    agents: tuple[int, ...]
    hears: dict[int, tuple[int, ...]]
    observers: tuple[str, ...] = ()
    hosts: tuple[str, ...] = ()
    routers: tuple[str, ...] = ()
    plants: tuple[int, ...] = ()            # agents whose plant runs in a process of its own
    keys: FleetKeys = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "keys", FleetKeys(self.fleet))

    @property
    def hosted(self) -> dict[int, str]:
        """Agent id -> the host node running it (a host/agents-<list> of `hosts`)."""
        return {i: f"host/{n}" for n in self.hosts for i in (agents_of_host(f"host/{n}") or ())}

    @property
    def nodes(self) -> tuple[str, ...]:
        """Every member's node name (shared/pki.py), in a fixed order; an agent run by a host
        is no node of its own (its host is)."""
        held = self.hosted
        return (("coordinator", "leader") + tuple(f"agent/{i}" for i in self.agents if i not in held)
                + tuple(f"observer/{n}" for n in self.observers) + tuple(f"host/{n}" for n in self.hosts)
                + tuple(f"router/{n}" for n in self.routers) + tuple(f"plant/{i}" for i in self.plants))


def hears_from_scenario(sc) -> dict[int, tuple[int, ...]]:
    """Agent id -> node ids it hears in at least one graph (adjacency rows/columns: 0 the
    leader, then the agents in file order, shared/scenario.py GraphSpec)."""
    ids = node_ids(sc.agent_ids)
    out: dict[int, set[int]] = {i: set() for i in sc.agent_ids}
    for g in sc.graphs.values():
        A = g.adjacency
        for r, i in enumerate(ids[1:], start=1):
            out[i].update(ids[c] for c in range(len(ids)) if c != r and A[r, c] > 0)
    return {i: tuple(sorted(v)) for i, v in out.items()}


def layout_of(sc, fleet: str, observers=(), hosts=(), routers=(), plants=()) -> FleetLayout:
    return FleetLayout(fleet, tuple(sc.agent_ids), hears_from_scenario(sc), tuple(observers), tuple(hosts),
                       tuple(routers), tuple(plants))


def capabilities(layout: FleetLayout, node: str) -> Capabilities:
    """What `node` may emit and receive in `layout` (see the module doc)."""
    k = layout.keys
    role = node.split("/", 1)[0]
    if role == "agent":
        i = int(node.split("/", 1)[1])
        if i not in layout.agents:
            raise ValueError(f"agent {i} is not in fleet {layout.fleet!r} (agents {list(layout.agents)})")
        own_plant = i in layout.plants
        return Capabilities(
            put=(k.out(i), k.telemetry(i), k.progress(i), k.report(i)) + ((k.plant_cmd(i),) if own_plant else ()),
            sub=tuple(k.out(j) for j in layout.hears.get(i, ())) + (k.assign(i), k.clock)
            + ((k.plant_meas(i),) if own_plant else ()),
            token=(k.alive("agent", i), k.edge_token_of(i)),
            lv_sub=(k.alive_all,),
            query=(k.bundle(i),))
    if role == "leader":
        return Capabilities(
            put=(k.out(LEADER_ID), k.telemetry(LEADER_ID), k.progress(LEADER_ID), k.report(LEADER_ID)),
            sub=(k.clock,), token=(k.alive("leader", LEADER_ID),), lv_sub=(k.alive_all,),
            query=(k.bundle(LEADER_ID),))
    if role == "coordinator":
        return Capabilities(
            put=tuple(k.assign(i) for i in layout.agents) + (k.clock, k.switch_decision),
            sub=(k.progress_all, k.report_all, k.telemetry_all, k.faults, k.switch),
            token=(k.alive("coordinator"),), lv_sub=(k.alive_all,),
            queryable=(k.bundle_all,))
    if role == "plant":
        i = int(node.split("/", 1)[1])
        if i not in layout.plants:
            raise ValueError(f"agent {i}'s plant is not a process of fleet {layout.fleet!r}")
        return Capabilities(put=(k.plant_meas(i), k.plant_stats(i)), sub=(k.plant_cmd(i), k.clock),
                            token=(k.plant_alive(i),), query=(k.bundle(i),))
    if role == "observer":
        return Capabilities(sub=(k.telemetry_all,))
    if role == "host" and agents_of_host(node) is not None:
        caps = Capabilities()
        for i in agents_of_host(node):
            caps = caps.union(capabilities(layout, f"agent/{i}"))
        return caps
    if role == "host":
        return Capabilities(put=(k.faults, k.switch),
                            sub=(k.progress_all, k.clock, k.switch_decision) + tuple(k.out(i) for i in layout.agents),
                            lv_sub=(k.alive_all,))
    if role == "router":
        caps = Capabilities()
        for n in layout.nodes:
            if not n.startswith("router/"):
                caps = caps.union(capabilities(layout, n))
        return caps
    raise ValueError(f"unknown node {node!r}")


def _rules_for(prefix: str, flow: str, pairs) -> list[dict]:
    rules = []
    for n, (messages, key_exprs) in enumerate(pairs):
        if key_exprs:
            rules.append({"id": f"{prefix}-{flow}-{n}", "messages": list(messages), "flows": [flow],
                          "permission": "allow", "key_exprs": list(key_exprs)})
    return rules


def _ingress(r: Capabilities) -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """What a peer with capabilities r may send to us."""
    return [(("put",), r.put), (("declare_subscriber",), r.sub), (("liveliness_token",), r.token),
            (("declare_liveliness_subscriber", "liveliness_query"), r.lv_sub), (("query",), r.query),
            (("declare_queryable", "reply"), r.queryable)]


def _egress(me: Capabilities, r: Capabilities) -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """What we send to a peer with capabilities r: samples only on keys r may subscribe to
    (an observer gets telemetry, never an assignment or the clock), our declarations and
    tokens to a peer that may receive that kind of message at all."""
    return [(("put",), r.sub if me.put else ()), (("declare_subscriber",), me.sub if r.put else ()),
            (("liveliness_token",), me.token if r.lv_sub else ()),
            (("declare_liveliness_subscriber", "liveliness_query"), me.lv_sub if r.token else ()),
            (("query",), me.query if r.queryable else ()),
            (("declare_queryable",), me.queryable if r.query else ()), (("reply",), r.query if me.queryable else ())]


def acl_config(layout: FleetLayout, node: str, peers: tuple[str, ...] | None = None) -> dict:
    """The `access_control` section of `node`'s Zenoh config: default deny, one subject per
    peer certificate common name (`common_name`), rules as in the module doc. `peers`
    (default: every other member) are the node names it may talk to; a client of a router
    lists only its router."""
    me = capabilities(layout, node)
    peers = tuple(n for n in layout.nodes if n != node) if peers is None else tuple(peers)
    rules, subjects, policies = [], [], []
    for r in peers:
        rc = capabilities(layout, r)
        sid = r.replace("/", "-")
        mine = _rules_for(sid, "ingress", _ingress(rc)) + _rules_for(sid, "egress", _egress(me, rc))
        if not mine:
            continue
        rules += mine
        subjects.append({"id": sid, "cert_common_names": [common_name(layout.fleet, r)]})
        policies.append({"id": f"{sid}-policy", "rules": [x["id"] for x in mine], "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --------------------------------------------------------------------------- node names
_NODE_RE = re.compile(r"^(coordinator|leader|(agent|plant)/[1-9][0-9]*|(host|router|observer)/[A-Za-z0-9_\-]+)$")


def check_node(node: str) -> str:
    """A node name: coordinator, leader, agent/<i> (i >= 1), plant/<i>, host/<name>,
    router/<name>, observer/<name> (names of letters, digits, '_' and '-')."""
    if not isinstance(node, str) or not _NODE_RE.match(node):
        raise ScenarioError(f"node {node!r} must be one of coordinator, leader, agent/<i> (i >= 1), plant/<i>, "
                            "host/<name>, router/<name>, observer/<name> (names: letters, digits, '_', '-')")
    return node


_HOST_PREFIX = "host/agents-"


def host_node(ids) -> str:
    """The node of a process running agents `ids`: host/agents-1-3_7 for [1, 2, 3, 7]
    (runs as ranges, '_' between them)."""
    from .names import id_ranges
    return check_node(_HOST_PREFIX + "_".join(id_ranges(sorted(int(i) for i in ids))))


def agents_of_host(node: str) -> tuple[int, ...] | None:
    """The agents a host/agents-<list> node runs (None for any other node)."""
    if not node.startswith(_HOST_PREFIX):
        return None
    out = []
    for part in node[len(_HOST_PREFIX):].split("_"):
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            return None
        out += range(int(lo), int(hi or lo) + 1)
    return tuple(out)


def common_name(fleet: str, node: str) -> str:
    """The certificate common name of `node` in `fleet`: cornet/<fleet>/<node>, the node's
    own key root (shared/keys.py)."""
    return f"cornet/{check_fleet(fleet)}/{check_node(node)}"


def parse_common_name(cn: str) -> tuple[str, str] | None:
    """'cornet/<fleet>/<node>' -> (fleet, node); None if it is not a cornet node name."""
    parts = str(cn).split("/", 2)
    if len(parts) != 3 or parts[0] != "cornet":
        return None
    try:
        return check_fleet(parts[1]), check_node(parts[2])
    except ScenarioError:
        return None


# --------------------------------------------------------------------------- TLS
def tls_config(ca: str, cert: str, key: str) -> dict:
    """`transport/link/tls` of a process: mutual authentication against the fleet CA, the
    node's certificate on both the listening and the dialing side.

    ``verify_name_on_connect`` is off: permissions are bound to the certificate's common
    name (every link is authenticated both ways against the fleet CA), not to the address
    a listener is reached at, so a node's certificate need not name its host.
    ``close_link_on_expiration``: a link closes when the peer's certificate expires."""
    return {"root_ca_certificate": ca, "enable_mtls": True, "verify_name_on_connect": False,
            "close_link_on_expiration": True,
            "listen_private_key": key, "listen_certificate": cert,
            "connect_private_key": key, "connect_certificate": cert}


def tls_endpoint(endpoint: str) -> str:
    """'tcp/H:P' -> 'tls/H:P' (a 'tls/' endpoint unchanged); anything else is refused."""
    proto, sep, rest = str(endpoint).partition("/")
    if not sep or proto not in ("tcp", "tls") or not rest:
        raise ScenarioError(f"endpoint {endpoint!r}: a secure fleet uses tcp/HOST:PORT or tls/HOST:PORT endpoints")
    return f"tls/{rest}"
