"""`cornet router`: a Zenoh router, an eclipse-zenoh session in router mode and nothing
else (zenohd is not packaged for Python; a zenoh-python router session is a router).

The usual flags (`-l`, `-e`, `-c`, `--cfg`, `--no-multicast-scouting`; `-m` is always
router). It runs until SIGINT or SIGTERM. An endpoint it cannot listen on is one message
and exit status 2. In a routed fleet (docs/runtime.md) every process of a host attaches
to its host's router as a client and routers dial each other.
"""
from __future__ import annotations

import signal
import sys
import threading

from agent.zenoh_io import add_zenoh_args, make_config, open_session, refuse_pki
from shared.errors import ScenarioError


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    from coordinator.cliutil import parser
    p = parser("cornet router", "run a Zenoh router (no application logic)")
    add_zenoh_args(p)
    return p


def main(argv: list[str]) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    refuse_pki("cornet router", args)
    args.mode = "router"
    conf = make_config(args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(conf)
    except ScenarioError as exc:
        what = ", ".join(args.listen) or "its configured endpoints"
        raise ScenarioError(f"cannot start the router listening on {what}: {exc}") from None
    with session:
        print(f"cornet router: {session.zid()} listening on {', '.join(args.listen) or 'the configured endpoints'}",
              file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
