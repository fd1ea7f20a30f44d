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

import zenoh

from shared.errors import ScenarioError

RUN_MODES = ("lockstep", "realtime")


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("-m", "--mode", choices=("peer", "client", "router"), default="peer",
                   help="zenoh session mode (default: peer)")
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


def make_config(args: argparse.Namespace) -> zenoh.Config:
    """Build the session config: file first, then flags, then --cfg (last word wins)."""
    path = args.config or os.environ.get("ZENOH_CONFIG")
    try:
        conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    except Exception as exc:
        raise ScenarioError(f"cannot load zenoh config {path}: {exc}") from None
    try:
        conf.insert_json5("mode", json.dumps(args.mode))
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
        if conf.get_json("connect/retry") == "null":
            conf.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}")
    except zenoh.ZError as exc:
        raise ScenarioError(f"invalid zenoh option: {exc}") from None
    for item in args.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ScenarioError(f"--cfg {item!r}: expected KEY:VALUE, e.g. 'scouting/gossip/enabled:false'")
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError as exc:
            raise ScenarioError(f"--cfg {item!r}: {exc}") from None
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
