"""`cornet run --secure`: the certificates and configs of a trusted fleet on loopback.

Under ``<run dir>/pki``: the fleet CA certificate and one certificate and key per process
(coordinator, leader, every agent, and the extra members asked for with ``--member``:
an observer for a viewer, a router allowed to relay, a host for the fault injector).
The CA is ephemeral (made for this run, its key deleted once the certificates are issued:
nobody can mint another member) unless ``--ca DIR`` names an existing fleet CA
(`cornet pki init`), which then issues them. Under ``<run dir>/zenoh``: every process's
config (shared/policy.py via coordinator/launch/secure_config.py): its tls/ listener, tls/
links to the processes it dials, mutual TLS and its access-control policy.

Each process is then given a directory of its own, ``<run dir>/pki/<node>/``
(shared/node_pki.py): the CA certificate, the coordinator's certificate and its own
certificate and key, nothing else; the keys are removed when the run ends (`finish`).
Certificates live `cert_hours` (`cornet run --cert-hours`), from an ephemeral or an
existing CA alike: a certificate of an earlier run is soon useless.

Everything is checked before any process starts (`prepare` raises ScenarioError: the
CA's files, the fleet name, every issued certificate).
"""
from __future__ import annotations

import datetime as dt
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from coordinator.cliutil import write_atomic
from coordinator.launch.secure_config import process_config, render, tls_files
from shared import pki
from shared.errors import ScenarioError
from shared.node_pki import node_pki_dir, remove_keys
from shared.out_mac import KEY_FILE, keys_for, link_keys_for, write_keys
from shared.policy import agents_of_host, check_node, layout_of

CERT_HOURS = 12.0            # default life of a run's certificates (cornet run --cert-hours)


@dataclass(frozen=True)
class SecureRun:
    pki_dir: Path
    configs: dict[str, Path]        # node -> its Zenoh config
    fleet: str
    dirs: dict[str, Path]           # node -> its own pki directory (all it is given)
    modes: dict[str, str] = None    # node -> its Zenoh mode (peer unless routed: client, router)

    def zenoh_mode(self, node: str) -> str:
        return (self.modes or {}).get(node, "peer")


def routed_links(nodes: list[str], group: list[int], router_listen: list[str], members=()):
    """The links of a routed secure fleet (coordinator/launch/topology.py Topology.routed): router
    r<g> listens on router_listen[g] and dials the routers before it; every process (node i
    of `nodes`, in group[i]) and every extra member (group 0) is a client of its group's
    router and talks to it only. Returns (listen, dial, modes, acl peers), each by node."""
    from shared.policy import tls_endpoint
    rs = [f"router/r{g}" for g in range(len(router_listen))]
    ends = [tls_endpoint(e) for e in router_listen]
    listen = dict(zip(rs, ends))
    dial = {r: ends[:g] for g, r in enumerate(rs)}
    modes = dict.fromkeys(rs, "router")
    clients = list(zip(nodes, group)) + [(m, 0) for m in members if m not in nodes]
    peers = {r: tuple(n for n, g2 in clients if g2 == g) + tuple(x for x in rs if x != r) for g, r in enumerate(rs)}
    for n, g in clients:
        dial[n], modes[n], peers[n] = [ends[g]], "client", (rs[g],)
    return listen, dial, modes, peers


def check_cert_hours(hours: float, run_seconds: float) -> None:
    """A run's certificates must outlive it (a link closes when its peer's certificate expires)."""
    if not 0 < hours <= 24 * 366:
        raise ScenarioError(f"--cert-hours {hours:g} must be in (0, 8784]")
    if hours * 3600.0 < run_seconds + 600.0:
        raise ScenarioError(f"--cert-hours {hours:g}: the certificates would expire before the run ends "
                            f"({run_seconds:g} s of run and 10 minutes of start-up); give at least "
                            f"{(run_seconds + 600.0) / 3600.0:.2f}")


def out_senders(layout) -> dict[str, tuple[int, ...]]:
    """The processes that send or hear OUT and the nodes (agent ids, 0 the leader) each runs."""
    from shared.keys import LEADER_ID
    out = {}
    for node in layout.nodes:
        held = agents_of_host(node)
        if node == "leader":
            out[node] = (LEADER_ID,)
        elif node.startswith("agent/"):
            out[node] = (int(node.split("/")[1]),)
        elif held is not None:
            out[node] = held
    return out


def link_key_docs(secret: bytes, layout) -> dict[str, dict]:
    """Each process's key file (shared/out_mac.py): its OUT edges; the plant link of each
    of its agents whose plant runs in a process of its own (and a plant process's own); the
    key of each of its nodes' reports to the coordinator (the coordinator: all of them)."""
    from shared.keys import LEADER_ID
    senders = out_senders(layout)
    every = [LEADER_ID] + sorted({i for ids in senders.values() for i in ids if i != LEADER_ID})
    docs = {}
    for node in layout.nodes:
        ids = senders.get(node, ())
        doc = keys_for(secret, layout.hears, ids) if ids else {}
        plants = [i for i in ids if i in layout.plants]
        if node.startswith("plant/"):
            plants = [int(node.split("/")[1])]
        if plants:
            doc["plant"] = link_keys_for(secret, "plant", plants)
        reporting = every if node == "coordinator" else ids
        if reporting:
            doc["progress"] = link_keys_for(secret, "progress", reporting)
        if doc:
            docs[node] = doc
    return docs


def finish(secure: SecureRun | None) -> str | None:
    """At the end of a run: remove every private key of it; the line saying so."""
    if secure is None:
        return None
    gone = remove_keys(secure.pki_dir)
    return f"removed the run's {len(gone)} private keys under {secure.pki_dir}"


def member_names(members) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """--member NODE values -> (observers, hosts, routers) names."""
    obs, hosts, routers = [], [], []
    for m in members:
        check_node(m)
        role, _, name = m.partition("/")
        if role not in ("observer", "host", "router"):
            raise ScenarioError(f"--member {m!r}: extra members are observer/<name>, host/<name> or router/<name>")
        {"observer": obs, "host": hosts, "router": routers}[role].append(name)
    return tuple(obs), tuple(hosts), tuple(routers)


def fleet_of_ca(ca_dir: str | Path, fleet: str | None) -> str:
    """The fleet name of an existing CA, checked against --fleet when given."""
    ca = pki.load_ca(ca_dir)
    if fleet is not None and fleet != ca.fleet:
        raise ScenarioError(f"{ca.path}: the CA of fleet {ca.fleet!r}, but --fleet is {fleet!r}")
    return ca.fleet


def prepare(run_dir: Path, sc, fleet: str, listen: dict[str, str], dial: dict[str, list[str]],
            members=(), ca_dir: str | Path | None = None, lease_ms: int | None = None,
            cert_hours: float = CERT_HOURS, modes: dict | None = None, acl_peers: dict | None = None) -> SecureRun:
    """Issue every certificate and write every config; `listen` {node: tcp/ or tls/ endpoint}
    and `dial` {node: endpoints it connects to} for node in coordinator, leader, agent/<i>,
    and the members (dialing only)."""
    d = Path(run_dir) / "pki"
    observers, hosts, routers = member_names(members)
    routers = tuple(n.split("/", 1)[1] for n in (modes or {}) if n.startswith("router/")) + routers
    procs = list(dict.fromkeys(list(listen) + list(dial)))       # every process of the run
    agent_hosts = tuple(n.split("/", 1)[1] for n in procs if agents_of_host(n) is not None)
    plants = tuple(int(n.split("/")[1]) for n in procs if n.startswith("plant/"))
    layout = layout_of(sc, fleet, observers=observers, hosts=agent_hosts + hosts, routers=routers, plants=plants)
    d.mkdir(parents=True, exist_ok=True)
    if ca_dir is None:
        pki.init_ca(d, fleet, days=1, force=True)
        src = d
    else:
        src = Path(ca_dir)
        shutil.copyfile(pki.ca_cert_path(src), pki.ca_cert_path(d))
        if pki.crl_path(src).exists():         # its revocation list goes wherever ca.crt goes
            shutil.copyfile(pki.crl_path(src), pki.crl_path(d))
    until = dt.datetime.now(dt.timezone.utc) + dt.timedelta(hours=cert_hours)
    for node in layout.nodes:
        pki.issue(src, node, not_after=until, out_dir=d)
    if ca_dir is None:
        pki.ca_key_path(d).unlink()            # ephemeral: nobody mints another member
    dirs = {}
    for node in layout.nodes:                  # what each process will trust, checked once here
        pki.load_node(d, node, fleet)
    for node in layout.nodes:                  # and what it is given: its own key only
        dirs[node] = node_pki_dir(d, node, d / pki.file_stem(node))
    secret = os.urandom(32)                    # OUT, plant and report keys (shared/out_mac.py): this process's only
    for node, doc in link_key_docs(secret, layout).items():
        write_keys(dirs[node] / KEY_FILE, doc)
    zdir = Path(run_dir) / "zenoh"
    configs = {}
    for node in layout.nodes:
        doc = process_config(layout, node, [listen[node]] if node in listen else [], dial.get(node, []),
                             tls_files(dirs[node], node), lease_ms=lease_ms, gossip=False,
                             mode=(modes or {}).get(node, "peer"), peers=(acl_peers or {}).get(node))
        path = zdir / f"{pki.file_stem(node)}.json5"
        write_atomic(path, render(doc, f"cornet run --secure, fleet {fleet!r}: {node}. Generated; see docs/security.md."))
        configs[node] = path
    return SecureRun(d, configs, fleet, dirs, modes)
