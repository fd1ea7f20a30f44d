"""Bisection switches for bench/bench_memory.py --bisect (not used by cornet itself).

Put on PYTHONPATH ahead of the project by the bench, this module patches one part of every
cornet process of the run, chosen by the environment variable CORNET_BISECT (comma list):

    plain_telemetry   telemetry on a plain publisher instead of the advanced one with its
                      cache (agent/node.py telemetry_publisher)
    plain_history     the coordinator's telemetry subscriber plain instead of advanced with
                      history and late-publisher detection (coordinator/switcher.py)
"""
import os

_what = {w for w in os.environ.get("CORNET_BISECT", "").split(",") if w}

if "plain_telemetry" in _what:
    import agent.node as _node

    def _plain(session, key, cc):
        return session.declare_publisher(key, congestion_control=cc)

    _node.telemetry_publisher = _plain

if "plain_history" in _what:
    import zenoh.ext as _zext

    def _adv_sub(session, key, handler, **_kw):
        return session.declare_subscriber(key, handler)

    _zext.declare_advanced_subscriber = _adv_sub
