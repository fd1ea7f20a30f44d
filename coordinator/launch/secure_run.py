"""`cornet run --secure`: the certificates and configs of a trusted fleet on loopback.

Under ``<run dir>/pki``: the fleet CA certificate and one certificate and key per process
(coordinator, leader, every agent, and the extra members asked for with ``--member``:
an observer for a viewer, a router allowed to relay, a host for the fault injector).
The CA is ephemeral (made for this run, its key deleted once the certificates are issued:
nobody can mint another member) unless ``--ca DIR`` names an existing fleet CA
(`cornet pki init`), which then issues them. Under ``<run dir>/zenoh``: every process's
config (shared/policy.py via coordinator/launch/secure_config.py): its tls/ listener, tls/
links to the processes it dials, mutual TLS and its access-control policy.

Everything is checked before any process starts (`prepare` raises ScenarioError: the
CA's files, the fleet name, every issued certificate).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from coordinator.cliutil import write_atomic
from coordinator.launch.secure_config import process_config, render, tls_files
from shared import pki
from shared.errors import ScenarioError
from shared.policy import check_node, layout_of


@dataclass(frozen=True)
class SecureRun:
    pki_dir: Path
    configs: dict[str, Path]        # node -> its Zenoh config
    fleet: str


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
            members=(), ca_dir: str | Path | None = None, lease_ms: int | None = None) -> SecureRun:
    """Issue every certificate and write every config; `listen` {node: tcp/ or tls/ endpoint}
    and `dial` {node: endpoints it connects to} for node in coordinator, leader, agent/<i>,
    and the members (dialing only)."""
    d = Path(run_dir) / "pki"
    observers, hosts, routers = member_names(members)
    layout = layout_of(sc, fleet, observers=observers, hosts=hosts, routers=routers)
    d.mkdir(parents=True, exist_ok=True)
    if ca_dir is None:
        pki.init_ca(d, fleet, days=1, force=True)
        src = d
    else:
        src = Path(ca_dir)
        shutil.copyfile(pki.ca_cert_path(src), pki.ca_cert_path(d))
    for node in layout.nodes:
        pki.issue(src, node, days=1 if ca_dir is None else pki.NODE_DAYS, out_dir=d)
    if ca_dir is None:
        pki.ca_key_path(d).unlink()            # ephemeral: nobody mints another member
    for node in layout.nodes:                  # what each process will trust, checked once here
        pki.load_node(d, node, fleet)
    zdir = Path(run_dir) / "zenoh"
    configs = {}
    for node in layout.nodes:
        doc = process_config(layout, node, [listen[node]] if node in listen else [], dial.get(node, []),
                             tls_files(d, node), lease_ms=lease_ms, gossip=False)
        path = zdir / f"{pki.file_stem(node)}.json5"
        write_atomic(path, render(doc, f"cornet run --secure, fleet {fleet!r}: {node}. Generated; see docs/security.md."))
        configs[node] = path
    return SecureRun(d, configs, fleet)
