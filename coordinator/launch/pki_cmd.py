"""`cornet pki`: a fleet CA and node certificates (shared/pki.py).

    cornet pki init DIR --fleet NAME [--days D] [--force]
    cornet pki issue DIR NODE [--days D] [--san ADDR ...]
    cornet pki check DIR NODE
    cornet pki revoke DIR NODE [--cert FILE]

NODE is coordinator, leader, agent/<i>, host/<name>, router/<name> or observer/<name>;
its files are DIR/<NODE>.crt and DIR/<NODE>.key with '/' written '-'.
"""
from __future__ import annotations

from coordinator.cliutil import parser


def main(argv: list[str]) -> int:
    p = parser("cornet pki", "a fleet CA and its node certificates (Ed25519, X.509)")
    sub = p.add_subparsers(dest="cmd", required=True)
    i = sub.add_parser("init", help="write a fleet CA: DIR/ca.crt and DIR/ca.key")
    i.add_argument("dir")
    i.add_argument("--fleet", required=True, help="fleet name (the key root cornet/<fleet>)")
    i.add_argument("--days", type=int, default=None, help="validity in days (default 3650)")
    i.add_argument("--force", action="store_true", help="replace an existing CA (its certificates stop verifying)")
    s = sub.add_parser("issue", help="issue DIR/<NODE>.crt and DIR/<NODE>.key from the CA in DIR")
    s.add_argument("dir")
    s.add_argument("node", help="coordinator, leader, agent/<i>, host/<name>, router/<name> or observer/<name>")
    s.add_argument("--days", type=int, default=None, help="validity in days (default 365)")
    s.add_argument("--san", action="append", default=[], metavar="ADDR",
                   help="subject alternative name (IP address or DNS name), repeatable")
    c = sub.add_parser("check", help="check NODE's certificate and key against the CA in DIR")
    c.add_argument("dir")
    c.add_argument("node")
    r = sub.add_parser("revoke", help="add NODE's certificate (DIR/<NODE>.crt, or --cert FILE) to the fleet's "
                       "revocation list DIR/ca.crl (signed by the CA); every process refuses it from then on")
    r.add_argument("dir")
    r.add_argument("node")
    r.add_argument("--cert", metavar="FILE", help="the certificate to revoke (default DIR/<NODE>.crt): e.g. one "
                   "issued to a run or a host and lost")
    for q in (i, s, c, r):
        q.error = p.error          # bad arguments: one message, exit 2
    args = p.parse_args(argv)
    from shared import pki
    if args.cmd == "init":
        path = pki.init_ca(args.dir, args.fleet, days=args.days or pki.CA_DAYS, force=args.force)
        print(f"fleet CA of {args.fleet!r}: {path} (key {pki.ca_key_path(args.dir)}, mode 0600)")
    elif args.cmd == "issue":
        cp, kp = pki.issue(args.dir, args.node, days=args.days or pki.NODE_DAYS, sans=tuple(args.san))
        ident = pki.load_node(args.dir, args.node)
        print(f"{ident.common_name}: {cp} (key {kp}, mode 0600), valid to "
              f"{ident.cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")
    elif args.cmd == "revoke":
        serial, node = pki.revoke(args.dir, args.cert or pki.cert_path(args.dir, args.node), args.node)
        print(f"{node}: certificate serial {serial:x} revoked in {pki.crl_path(args.dir)}; copy it beside ca.crt "
              "in every process's pki directory (cornet configs and cornet run --ca do)")
    else:
        ident = pki.load_node(args.dir, args.node)
        print(f"{ident.common_name}: {ident.cert_path} and {ident.key_path} verify against {ident.ca.path}")
    return 0
