"""Zenoh configs of a trusted fleet: one per process, generated from the fleet's policy
(shared/policy.py), never written by hand. Used by `cornet configs` (real hosts) and by
`cornet run --secure` (loopback).

A process's config: peer mode, its own `tls/` listener, `tls/` links to the processes it
dials, mutual TLS with its node certificate (`transport/link/tls`), and its access-control
policy (`access_control`, default deny). Scouting, retry and lease settings are those of
the plain deployment (deploy/zenoh/*.json5, docs/runtime.md).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from shared.policy import FleetLayout, acl_config, tls_config, tls_endpoint

@dataclass(frozen=True)
class TlsFiles:
    """Where a process finds its CA, certificate and key (paths on its own host)."""
    ca: str
    cert: str
    key: str


def tls_files(pki_dir: str | Path, node: str) -> TlsFiles:
    from shared.pki import ca_cert_path, cert_path, key_path
    return TlsFiles(str(ca_cert_path(pki_dir)), str(cert_path(pki_dir, node)), str(key_path(pki_dir, node)))


def process_config(layout: FleetLayout, node: str, listen: list[str], connect: list[str], files: TlsFiles,
                   lease_ms: int | None = 3000, gossip: bool = True, mode: str = "peer",
                   peers: tuple[str, ...] | None = None) -> dict:
    """The whole Zenoh config (a JSON document, valid JSON5) of `node`; `peers`: the nodes
    its policy names (default every other member; a router's client: its router only)."""
    doc: dict = {
        "mode": mode,
        "listen": {"endpoints": [tls_endpoint(e) for e in listen]},
        "connect": {"endpoints": [tls_endpoint(e) for e in connect], "timeout_ms": -1,
                    "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}},
        "open": {"return_conditions": {"connect_scouted": False}},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": tls_config(files.ca, files.cert, files.key)}},
        "access_control": acl_config(layout, node, peers),
    }
    if gossip:
        doc["scouting"]["gossip"] = {
            "enabled": True, "multihop": False,
            "target": {"router": ["router", "peer"], "peer": ["router", "peer"]},
            "autoconnect": {"router": [], "peer": ["router", "peer"]},
            "autoconnect_strategy": {"peer": {"to_router": "always", "to_peer": "greater-zid"}}}
    else:
        doc["scouting"]["gossip"] = {"enabled": False}
    if lease_ms:
        doc["transport"]["link"]["tx"] = {"lease": int(lease_ms), "keep_alive": 4}
    return doc


def render(doc: dict, header: str) -> str:
    """JSON5 text: a comment header, then the document (JSON is JSON5)."""
    lines = [f"// {s}" if s else "//" for s in header.strip().splitlines()]
    return "\n".join(lines) + "\n" + json.dumps(doc, indent=2) + "\n"
