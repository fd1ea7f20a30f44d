"""`cornet switch GRAPH --fleet F [zenoh flags] [--timeout S]`: switch a live fleet.

Puts {"graph": GRAPH, "id": ...} on cornet/<fleet>/switch and waits for the coordinator's
decision on cornet/<fleet>/switch/decision: the step the switch takes effect (a command
that comes before the dwell time has passed is deferred to it), or why it was refused.
Exit status 0 when accepted, 2 when refused, 1 when no coordinator answered.
"""
from __future__ import annotations

import json
import queue
import sys
import time
import uuid

import zenoh

from agent.zenoh_io import add_zenoh_args, make_config, refuse_pki
from shared.cli_args import positive_float
from shared.keys import FleetKeys
from shared.switching import check_graph_name

from coordinator.cliutil import parser
from shared import json_out


def send_switch(session, keys: FleetKeys, graph: str, timeout: float) -> dict | None:
    """Send one command and return the coordinator's decision (None: no answer in time)."""
    return send_switches(session, keys, [graph], timeout)[0]


def send_switches(session, keys: FleetKeys, graphs: list[str], timeout: float) -> list[dict | None]:
    """Send commands back to back (in this order) and return the coordinator's decision of
    each (None: no answer in time). The commands go out once a subscriber (the
    coordinator's) matches them; the decision subscriber is declared first, and
    declarations and data share the ordered link, so the coordinator knows it before it
    answers."""
    ids = [uuid.uuid4().hex for _ in graphs]
    got: dict[str, dict] = {}
    q: queue.SimpleQueue = queue.SimpleQueue()
    deadline = time.monotonic() + timeout
    sub = session.declare_subscriber(keys.switch_decision, lambda smp: q.put(smp.payload.to_bytes()))
    pub = session.declare_publisher(keys.switch)
    try:
        while not pub.matching_status.matching:
            if time.monotonic() > deadline:
                return [None] * len(graphs)
            time.sleep(0.02)
        for g, cid in zip(graphs, ids):
            pub.put(json.dumps({"graph": g, "id": cid}))
        while len(got) < len(ids) and time.monotonic() < deadline:
            try:
                data = q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            try:
                d = json.loads(data)
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue                      # not a decision document: not ours
            if isinstance(d, dict) and d.get("id") in ids:
                got[d["id"]] = d
        return [got.get(cid) for cid in ids]
    finally:
        pub.undeclare()
        sub.undeclare()


def main(argv: list[str]) -> int:
    p = parser("cornet switch", "switch a fleet whose [switching] kind is \"live\" to another graph")
    p.add_argument("graph", help="name of the graph to switch to")
    add_zenoh_args(p)
    p.add_argument("--timeout", type=positive_float, default=5.0,
                   help="seconds to wait for the coordinator's decision (a positive finite number)")
    p.add_argument("--json", action="store_true", help="print the decision document")
    args = p.parse_args(argv)
    refuse_pki("cornet switch", args)
    why = check_graph_name(args.graph)       # the coordinator's own rule, before anything is sent
    if why is not None:
        print(f"cornet switch: error: {why}", file=sys.stderr)
        return 2
    keys = FleetKeys(args.fleet)
    with zenoh.open(make_config(args)) as session:
        d = send_switch(session, keys, args.graph, args.timeout)
    if d is None:
        print(f"cornet switch: no coordinator answered on {keys.switch} within {args.timeout:g} s "
              f"(is fleet {args.fleet!r} running, with a live switching signal, and reachable?)", file=sys.stderr)
        return 1
    if args.json:
        print(json_out.dumps(d))
    elif d["accepted"]:
        print(f"cornet switch: {d['message']}")
    else:
        print(f"cornet switch: {d['message']}", file=sys.stderr)
    return 0 if d["accepted"] else 2
