"""A process of a secure fleet (docs/security.md): `--pki DIR` checks the node's files and
its Zenoh config before anything starts, puts the node's certificate into the session's
TLS config, and gives the process its side of the signed control messages.

    DIR/ca.crt             the fleet CA
    DIR/<node>.crt|.key    this node's certificate and key ('/' written '-')
    DIR/coordinator.crt    the coordinator's certificate (leader and agents verify ASSIGN
                           and CLOCK against it)

The access-control policy comes with the config (`cornet configs`, `cornet run --secure`);
a config without it, with a plain `tcp/` endpoint or without mutual TLS is refused.
Imports zenoh and the standard library; cryptography only when --pki is given.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import zenoh

from shared.errors import ScenarioError


@dataclass(frozen=True)
class Secure:
    """A secure process's identity (shared/pki.py NodeIdentity) and its signing
    (coordinator) or verifying side (shared/signing.py Signer, Verifier)."""
    identity: object
    signer: object = None
    verifier: object = None


def _json(conf: zenoh.Config, path: str):
    try:
        return json.loads(conf.get_json(path))
    except (zenoh.ZError, ValueError):
        return None


def check_config(conf: zenoh.Config, source: str) -> None:
    """TLS only, mutual TLS, access control on with default deny (raises ScenarioError)."""
    eps = (_json(conf, "listen/endpoints") or []) + (_json(conf, "connect/endpoints") or [])
    plain = [e for e in eps if not str(e).startswith("tls/")]
    if plain:
        raise ScenarioError(f"{source}: endpoints {plain} are not tls/ (a secure node speaks TLS only)")
    if _json(conf, "access_control/enabled") is not True or _json(conf, "access_control/default_permission") != "deny":
        raise ScenarioError(f"{source}: access_control must be enabled with default_permission \"deny\" "
                            "(generate the config with `cornet configs`)")


def setup(args, node: str, conf: zenoh.Config) -> Secure | None:
    """None for a plain process (no --pki). Else check the files and the config, and put
    the node's certificate into `conf` (the files checked are the files used)."""
    if not getattr(args, "pki", None):
        return None
    # cryptography is loaded only by a secure process
    from shared import pki
    from shared.keys import COORDINATOR_ID
    from shared.policy import tls_config
    from shared.signing import Signer, Verifier
    ident = pki.load_node(args.pki, node, fleet=args.fleet)
    check_config(conf, args.config or "the zenoh config")
    conf.insert_json5("transport/link/tls", json.dumps(tls_config(
        str(ident.ca.path), str(ident.cert_path), str(ident.key_path))))
    run = getattr(args, "run_id", None) or ""          # part of every signature (shared/signing.py)
    if node == "coordinator":
        return Secure(ident, signer=Signer(ident.key, COORDINATOR_ID, run=run))
    co = pki.load_node(args.pki, "coordinator", fleet=args.fleet, with_key=False)
    return Secure(ident, verifier=Verifier(pki.public_key_of(co), COORDINATOR_ID, run=run))
