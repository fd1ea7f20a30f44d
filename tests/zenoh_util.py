"""Test helpers for sessions outside the fleet (a rogue publisher, a monitor)."""
import socket

import zenoh


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_peer() -> tuple[zenoh.Config, str]:
    """A peer config listening on a free loopback port, no multicast scouting; the fleet
    joins it with `cornet run --connect ENDPOINT`."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["{ep}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf, ep
