"""Stop signals for every long-running command: the first SIGINT or SIGTERM becomes a
KeyboardInterrupt in the main thread (so recordings complete and children are stopped),
deferred while a critical section (a recorder batch) runs."""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

_CRITICAL = 0        # depth of recorder sections in which a stop signal is deferred
_PENDING = None      # the signal that arrived meanwhile


@contextlib.contextmanager
def _critical():
    global _CRITICAL, _PENDING
    _CRITICAL += 1
    try:
        yield
    finally:
        _CRITICAL -= 1
        if _CRITICAL == 0 and _PENDING is not None:
            signum, _PENDING = _PENDING, None
            raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


@contextlib.contextmanager
def stop_on_signals(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Within the block, the first SIGINT or SIGTERM raises KeyboardInterrupt in the main
    thread, so that ``finally`` blocks and ``with FleetRecorder(...)`` run and the .rrd is
    completed; further signals are ignored while it is being completed. Handlers are
    restored on exit. Only usable from the main thread (a no-op elsewhere).

        with stop_on_signals(), FleetRecorder(fleet, run_id, rrd="run.rrd") as rec:
            ...   # the run
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping = False

    def handler(signum, frame):
        nonlocal stopping
        global _PENDING
        if stopping:
            return
        stopping = True
        if _CRITICAL:                 # inside the recorder: raise when the section ends
            _PENDING = signum
            return
        raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")

    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
