"""`cornet configs SCENARIO --hosts HOSTS.toml --pki DIR --out DIR`: every process's Zenoh
config (JSON5) of a trusted fleet on real hosts, from one file saying which process runs
on which host (deploy/secure/hosts.toml is an example):

    fleet = "example1"
    pki_path = "/etc/cornet/pki"        # where each host keeps ca.crt and its nodes' files
    [hosts.A]
    address = "192.0.2.1"
    [processes]
    coordinator = { host = "A", port = 7447 }
    "agent/1" = { host = "B", port = 7451 }
    "observer/viewer" = { host = "A" }  # an observer dials every process, listens on nothing

Members without a port (observer/, host/, router/) dial every process. A router/<name> is
trusted to relay (its peers accept from it whatever any member may send) but not to
command: ASSIGN and CLOCK stay signed end to end. The fleet itself is a peer mesh.

Every certificate in --pki is checked first (issued by the CA, for this fleet and node, in
date, its key present and matching): a bad one is one message naming the file, exit 2,
nothing written. Then OUT/<node>.json5 for each process (node '/' written '-'), and
OUT/keys/<host>/out-macs.key (0600) for each host: the link keys of the processes it runs
(their OUT edges and their reports to the coordinator, shared/out_mac.py; the coordinator's
host: every node's report key), made fresh for this fleet, to be copied into pki_path on
that host, where each process finds it beside its certificate (--pki).
"""
from __future__ import annotations

import ipaddress
import re
from pathlib import Path

from coordinator.cliutil import load_with_overrides, parser, write_atomic
from coordinator.launch.secure_config import process_config, render, tls_files
from shared.errors import ScenarioError
from shared.reader import read_toml
from shared.keys import check_fleet
from shared.policy import check_node, common_name, layout_of
from shared.tables import refuse_unknown_keys

_HOST_RE = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9\-.]*[A-Za-z0-9])?$")


def load_hosts(path: str) -> dict:
    """HOSTS.toml -> {"fleet", "pki_path", "processes": {node: (host, address, port|None)}}."""
    doc = read_toml(path, "hosts file")       # regular file, size, UTF-8, TOML line and column
    refuse_unknown_keys(doc, {"fleet", "pki_path", "hosts", "processes"}, f"{path}: top level")
    fleet = doc.get("fleet")
    if not isinstance(fleet, str):
        raise ScenarioError(f"{path}: fleet = \"NAME\" is required")
    check_fleet(fleet)
    pki_path = doc.get("pki_path", "/etc/cornet/pki")
    if not isinstance(pki_path, str) or not pki_path.startswith("/"):
        raise ScenarioError(f"{path}: pki_path = {pki_path!r} must be an absolute path")
    hosts = doc.get("hosts")
    if not isinstance(hosts, dict) or not hosts:
        raise ScenarioError(f"{path}: [hosts.NAME] tables with an address are required")
    addr = {}
    for h, t in hosts.items():
        if isinstance(t, dict):
            refuse_unknown_keys(t, {"address"}, f"{path}: [hosts.{h}]")
        a = t.get("address") if isinstance(t, dict) else None
        if not isinstance(a, str):
            raise ScenarioError(f"{path}: [hosts.{h}] needs address = \"IP or DNS name\"")
        try:
            ipaddress.ip_address(a)
        except ValueError:
            if not _HOST_RE.match(a):
                raise ScenarioError(f"{path}: [hosts.{h}] address {a!r} is neither an IP address nor a host name") \
                    from None
        addr[h] = f"[{a}]" if ":" in a else a
    procs = doc.get("processes")
    if not isinstance(procs, dict) or not procs:
        raise ScenarioError(f"{path}: a [processes] table is required (node = {{ host = ..., port = ... }})")
    out, used = {}, set()
    for node, t in procs.items():
        try:
            check_node(node)
        except ScenarioError as exc:
            raise ScenarioError(f"{path}: [processes] {exc}") from None
        if isinstance(t, dict):
            refuse_unknown_keys(t, {"host", "port"}, f"{path}: [processes] {node!r}")
        if not isinstance(t, dict) or t.get("host") not in addr:
            raise ScenarioError(f"{path}: [processes] {node!r} needs host = one of {sorted(addr)}")
        port = t.get("port")
        observer = node.startswith(("observer/", "host/", "router/"))
        if port is None and not observer:
            raise ScenarioError(f"{path}: [processes] {node!r} needs a port (it listens)")
        if port is not None:
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise ScenarioError(f"{path}: [processes] {node!r} port {port!r} must be 1..65535")
            if (t["host"], port) in used:
                raise ScenarioError(f"{path}: [processes] {node!r}: port {port} of host {t['host']} is taken")
            used.add((t["host"], port))
        out[node] = (t["host"], addr[t["host"]], port)
    return {"fleet": fleet, "pki_path": pki_path, "processes": out}


def plan_configs(sc, hosts: dict, pki_dir: str) -> dict[str, str]:
    """{file name: JSON5 text} for every process; checks every certificate first."""
    from shared import pki
    fleet, procs = hosts["fleet"], hosts["processes"]
    need = {"coordinator", "leader"} | {f"agent/{i}" for i in sc.agent_ids}
    missing = sorted(need - set(procs))
    if missing:
        raise ScenarioError(f"the hosts file places no process for {missing} (scenario {sc.name!r})")
    extra = sorted(n for n in procs if n.startswith("agent/") and n not in need)
    if extra:
        raise ScenarioError(f"the hosts file places {extra}, which scenario {sc.name!r} does not have "
                            f"(agents {list(sc.agent_ids)})")
    for node in procs:               # every file checked before anything is written
        pki.load_node(pki_dir, node, fleet)
    layout = layout_of_hosts(sc, hosts)
    listeners = [n for n in layout.nodes if procs.get(n, (None, None, None))[2] is not None]
    ep = {n: f"tls/{procs[n][1]}:{procs[n][2]}" for n in listeners}
    files = {}
    for node in layout.nodes:
        if node not in procs:
            continue
        host, _, port = procs[node]
        rank = listeners.index(node) if node in listeners else len(listeners)
        connect = [ep[n] for n in listeners[:rank]]
        listen = [f"tls/{procs[node][1]}:{port}"] if port is not None else []
        doc = process_config(layout, node, listen, connect, tls_files(hosts["pki_path"], node))
        stem = node.replace("/", "-")
        header = (f"cornet fleet {fleet!r}: {node} on host {host} ({common_name(fleet, node)}).\n"
                  f"Generated by `cornet configs {sc.source or sc.name}`: do not edit, regenerate.\n"
                  f"TLS with mutual authentication against {hosts['pki_path']}/ca.crt; access control default\n"
                  "deny, every permission bound to a peer's certificate common name (docs/security.md).\n"
                  + ("Links: " + ", ".join(connect) + " (dialed by this process)" if connect else
                     "Links: dialed by the processes after it") + ".\n" + DIAL_ORDER_NOTE)
        files[f"{stem}.json5"] = render(doc, header)
    return files


def layout_of_hosts(sc, hosts: dict):
    """The fleet layout (shared/policy.py) of the processes a hosts file places."""
    procs = hosts["processes"]
    observers = tuple(n.split("/", 1)[1] for n in procs if n.startswith("observer/"))
    hostnodes = tuple(n.split("/", 1)[1] for n in procs if n.startswith("host/"))
    routers = tuple(n.split("/", 1)[1] for n in procs if n.startswith("router/"))
    return layout_of(sc, hosts["fleet"], observers=observers, hosts=hostnodes, routers=routers)


def link_key_files(sc, hosts: dict) -> dict[str, bytes]:
    """{host: its out-macs.key} from a fresh secret: the union of the key files of the
    processes it runs (coordinator/launch/secure_run.py link_key_docs; a host holds what its
    processes hold, nothing of another host's)."""
    import json
    import os
    from coordinator.launch.secure_run import link_key_docs
    docs = link_key_docs(os.urandom(32), layout_of_hosts(sc, hosts))
    out: dict[str, dict] = {}
    for node, (host, _, _) in hosts["processes"].items():
        merged = out.setdefault(host, {})
        for part, val in docs.get(node, {}).items():
            dst = merged.setdefault(part, {})
            for n, v in val.items():
                dst[n] = {**dst.get(n, {}), **v} if isinstance(v, dict) else v
    return {h: json.dumps(d, sort_keys=True).encode() for h, d in sorted(out.items()) if d}


DIAL_ORDER_NOTE = ("Each pair is dialed by one side only (coordinator, leader, agents in order; "
                   "observers dial everyone).")


def main(argv: list[str]) -> int:
    p = parser("cornet configs", "every process's Zenoh config of a secure fleet on real hosts")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--hosts", required=True, metavar="HOSTS.toml", help="which process runs on which host")
    p.add_argument("--pki", required=True, metavar="DIR", help="the fleet's CA and node certificates (cornet pki)")
    p.add_argument("--out", required=True, metavar="DIR", help="where to write <node>.json5")
    args = p.parse_args(argv)
    sc = load_with_overrides(args.scenario, args)
    hosts = load_hosts(args.hosts)
    files = plan_configs(sc, hosts, args.pki)
    out = Path(args.out)
    for name, text in files.items():
        write_atomic(out / name, text)
    print(f"{len(files)} configs in {out}/: " + ", ".join(files))
    from shared.out_mac import KEY_FILE
    keys = link_key_files(sc, hosts)
    for host, data in keys.items():
        write_atomic(out / "keys" / host / KEY_FILE, data, 0o600)
    print(f"link keys (OUT edges, reports) in {out}/keys/<host>/{KEY_FILE} for {', '.join(keys)}: copy each to "
          f"{hosts['pki_path']}/ on its host (0600)")
    return 0
