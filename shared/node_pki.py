"""Least privilege per process: the directory a process of a secure fleet is given holds
the fleet CA certificate (and its revocation list, ca.crl, when there is one), the
coordinator's certificate (what it verifies signed control against) and its own
certificate and key, and nothing else (docs/security.md).

    node_files("agent/3")  -> ("ca.crt", "coordinator.crt", "agent-3.crt", "agent-3.key")
    node_pki_dir(run_pki, "agent/3", run_pki / "agent-3")

`node_pki_dir` copies the certificates and *moves* the key out of the issuing directory, so
that a key exists once, in its process's directory; `remove_keys` deletes every private key
under a directory when a run ends. Standard library only.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from .policy import check_node

CA_CERT = "ca.crt"
COORDINATOR_CERT = "coordinator.crt"
CRL = "ca.crl"          # the CA's revocation list, copied when there is one (shared/pki.py revoke)


def node_files(node: str) -> tuple[str, ...]:
    """The file names of `node`'s directory, in a fixed order (pure)."""
    stem = check_node(node).replace("/", "-")
    return tuple(dict.fromkeys((CA_CERT, COORDINATOR_CERT, f"{stem}.crt", f"{stem}.key")))


def node_pki_dir(run_pki: str | Path, node: str, dest: str | Path) -> Path:
    """Make `dest` hold exactly `node_files(node)`: certificates copied from `run_pki`, the
    key moved (mode 0600 kept). `dest` must be new or empty; returns it."""
    src, d = Path(run_pki), Path(dest)
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    if any(d.iterdir()):
        raise FileExistsError(f"{d}: a node's pki directory must start empty")
    *certs, key = node_files(node)
    if (src / CRL).exists():                   # the fleet's revocation list travels with the CA
        certs.append(CRL)
    for name in certs:
        shutil.copyfile(src / name, d / name)
        os.chmod(d / name, 0o644)
    os.replace(src / key, d / key)
    return d


def private_keys(root: str | Path) -> list[Path]:
    """Every private key file (*.key) under `root`, sorted."""
    return sorted(p for p in Path(root).rglob("*.key") if p.is_file())


def remove_keys(root: str | Path) -> list[Path]:
    """Delete every private key under `root` (a run's pki directory when the run ends);
    returns what was removed."""
    gone = private_keys(root)
    for p in gone:
        p.unlink()
    return gone
