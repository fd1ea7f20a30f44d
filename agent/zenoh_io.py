"""Zenoh session configuration from the command line, the same flags in every process
(the zenoh-python examples' convention):

    -m/--mode peer|client|router   -e/--connect ENDPOINT   -l/--listen ENDPOINT
    -c/--config FILE (JSON5; else $ZENOH_CONFIG)   --no-multicast-scouting   --cfg KEY:VALUE

plus cornet's own `--fleet NAME`, `--run-mode lockstep|realtime` and `--pki DIR` (a
secure fleet, agent/secure_io.py). Imports zenoh and the
standard library only.
"""
from __future__ import annotations

import argparse
import json
import os
import re

import zenoh

from shared.errors import ScenarioError

RUN_MODES = ("lockstep", "realtime")
CLIENT_CONNECT_WAIT = 30.0      # s a client waits in open() for its router


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("-m", "--mode", choices=("peer", "client", "router"), default=None,
                   help="zenoh session mode (default: the config file's, else peer)")
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable)")
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    g.add_argument("-c", "--config", metavar="FILE",
                   help="zenoh JSON5 configuration file (default: $ZENOH_CONFIG if set)")
    g.add_argument("--no-multicast-scouting", action="store_true", help="disable multicast scouting")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="any zenoh config path and JSON5 value, e.g. --cfg 'scouting/gossip/enabled:false'")
    c = p.add_argument_group("fleet")
    c.add_argument("--fleet", default="default", help="fleet name: the key root is cornet/<fleet>")
    c.add_argument("--run-mode", choices=RUN_MODES, default="lockstep",
                   help="lockstep (deterministic, waits for neighbours) or realtime (wall clock)")
    c.add_argument("--pki", metavar="DIR", help="secure fleet: DIR holds ca.crt, this node's certificate and key, "
                   "and coordinator.crt (docs/security.md); the config must carry the node's access control")
    c.add_argument("--run-id", default=None, help="the run's id: the Rerun recording id (with --rerun-connect) and, in a "
                   "secure fleet, part of every signature (the same on every process of the run; default none)")


# the commands that have no use for --pki, and why: each refuses it rather than ignore it
PKI_NOT_HONOURED = {
    "cornet router": "a router's TLS and access control are its Zenoh config: give it with -c FILE "
                     "(`cornet configs --pki DIR` writes one for each router/<name> of the hosts file, docs/security.md)",
    "cornet switch": "a switch command is not signed; in a secure fleet run it with a host member's Zenoh "
                     "config (-c FILE: TLS and the host/<name> role, which may put on switch; docs/security.md)",
}


def refuse_pki(prog: str, args) -> None:
    """`prog` does not honour --pki: refuse it (ScenarioError, exit 2) with the reason."""
    if getattr(args, "pki", None):
        raise ScenarioError(f"--pki is not used by {prog}: {PKI_NOT_HONOURED[prog]}")


_RUST_AT = re.compile(r"\s+at /\S+\.rs:\d+\.?")
_MSG = re.compile(r'msg: "((?:[^"\\]|\\.)*)"')
_LOC = re.compile(r"line: (\d+), column: (\d+)")
_PEST = re.compile(r"-->\s*(\d+):(\d+).*?=\s*(.+)$", re.S)
MAX_CONFIG_BYTES = 1024 * 1024


def zenoh_error_text(exc: BaseException) -> str:
    """A Zenoh error as one short line: the message and its line/column, without the Rust
    build paths (``at /root/.cargo/...rs:1484``) and debug wrappers (``Json5Err(Message {``)."""
    raw = _RUST_AT.sub("", str(exc))
    m = _MSG.search(raw)
    loc = _LOC.search(raw)
    if m:
        text = m.group(1).encode().decode("unicode_escape", errors="replace")
        text = _RUST_AT.sub("", text)
    else:
        text = raw
    pest = _PEST.search(text)
    if pest:                      # the JSON5 parser's picture of the error: keep where and what
        text = f"line {pest.group(1)}, column {pest.group(2)}: {pest.group(3).strip()}"
        loc = None
    text = re.sub(r'^Str\("(.*)"\)$', r"\1", text.strip())
    text = " ".join(text.split())
    if loc and not text.startswith("line "):
        text = f"line {loc.group(1)}, column {loc.group(2)}: {text}"
    return text[:300] or type(exc).__name__


def _config_from_file(path: str) -> zenoh.Config:
    """The JSON5 file, checked as outside data: readable, bounded, UTF-8; a Zenoh error in it
    as one short line naming the file."""
    from shared.reader import decode_utf8, read_bytes
    data = read_bytes(path, "zenoh config", MAX_CONFIG_BYTES)
    decode_utf8(data, f"zenoh config {path}")
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        raise ScenarioError(f"zenoh config {path}: {zenoh_error_text(exc)}") from None


def make_config(args: argparse.Namespace) -> zenoh.Config:
    """Build the session config: file first, then flags, then --cfg (last word wins)."""
    path = args.config or os.environ.get("ZENOH_CONFIG")
    conf = _config_from_file(path) if path else zenoh.Config()
    try:
        if args.mode is not None or conf.get_json("mode") in ("null", ""):
            args.mode = args.mode or "peer"
            conf.insert_json5("mode", json.dumps(args.mode))
        else:
            args.mode = json.loads(conf.get_json("mode"))
        if args.connect:
            conf.insert_json5("connect/endpoints", json.dumps(args.connect))
        if args.listen:
            conf.insert_json5("listen/endpoints", json.dumps(args.listen))
        if args.no_multicast_scouting:
            conf.insert_json5("scouting/multicast/enabled", "false")
        # start fast: do not wait in open() for scouted peers (the readiness barrier waits
        # for what this process actually needs), and retry connections quickly
        if conf.get_json("open/return_conditions/connect_scouted") == "null":
            conf.insert_json5("open/return_conditions/connect_scouted", "false")
        # a client waits in open() for its router (started at the same time, or restarting)
        # instead of failing at once; afterwards it reconnects by itself (connect/retry)
        if args.mode == "client" and conf.get_json("connect/timeout_ms") == "null":
            conf.insert_json5("connect/timeout_ms", str(int(CLIENT_CONNECT_WAIT * 1000)))
        if conf.get_json("connect/retry") == "null":
            conf.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}")
    except zenoh.ZError as exc:
        raise ScenarioError(f"invalid zenoh option (-m/-e/-l): {zenoh_error_text(exc)}") from None
    for item in args.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ScenarioError(f"--cfg {item!r}: expected KEY:VALUE, e.g. 'scouting/gossip/enabled:false'")
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ScenarioError(f"--cfg {item!r}: {zenoh_error_text(exc)}") from None
    return with_timestamping(conf)


def with_timestamping(conf: zenoh.Config) -> zenoh.Config:
    """Timestamps on this session's samples (Zenoh's `timestamping/enabled`), unless the
    config says otherwise: what an advanced publisher's cache needs (the telemetry of a
    node, fetched again by a resumed coordinator, docs/faults.md)."""
    if isinstance(json.loads(conf.get_json("timestamping/enabled") or "null"), (dict, type(None))):
        conf.insert_json5("timestamping/enabled", "true")
    return conf


def zenoh_argv(mode: str = "peer", connect=(), listen=(), config: str | None = None,
               no_multicast: bool = True, cfg=()) -> list[str]:
    """The inverse of add_zenoh_args, for spawning child processes."""
    out = ["-m", mode]
    for e in connect:
        out += ["-e", e]
    for e in listen:
        out += ["-l", e]
    if config:
        out += ["-c", config]
    if no_multicast:
        out.append("--no-multicast-scouting")
    for c in cfg:
        out += ["--cfg", c]
    return out


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """zenoh.open, a failure (an endpoint that cannot be bound, a router not reachable)
    as one message naming it (ScenarioError: exit status 2), zenoh's source locations cut."""
    import re
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        why = re.sub(r"\s*at /\S+?:\d+\.?", "", str(exc)).strip()
        raise ScenarioError(f"cannot open the zenoh session: {why}") from None
