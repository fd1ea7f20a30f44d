"""Bisection switches for bench/bench_memory.py --bisect, and a profiler (not used by cornet itself).

Put on PYTHONPATH ahead of the project by the bench, this module patches one part of every
cornet process of the run, chosen by the environment variable CORNET_BISECT (comma list):

    plain_telemetry   telemetry on a plain publisher instead of the advanced one with its
                      cache (agent/node.py telemetry_publisher)
    plain_history     the coordinator's telemetry subscriber plain instead of advanced with
                      history and late-publisher detection (coordinator/runtime/coordinator.py)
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

# CORNET_PROFILE_DIR=DIR: every process of the run profiles itself (cProfile) and writes
# DIR/<role>-<pid>.prof at exit (docs/runtime.md, "Where a hosted step goes")
_prof_dir = os.environ.get("CORNET_PROFILE_DIR")
if _prof_dir:
    import atexit
    import cProfile
    import sys as _sys

    _argv = _sys.argv
    _role = "-".join(a for a in _argv[1:3] if not a.startswith("-"))[:40] or "python"
    _p = cProfile.Profile()
    _p.enable()

    def _dump():
        _p.disable()
        _p.dump_stats(os.path.join(_prof_dir, f"{os.path.basename(_role)}-{os.getpid()}.prof"))

    atexit.register(_dump)
