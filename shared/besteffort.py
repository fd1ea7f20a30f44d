"""Best-effort side work (a recording, an event published to a lost peer): a failure must
not stop the run, and is not silent either: the first failure of each kind is logged once
on stderr, with what was given up."""
from __future__ import annotations

import sys

_said: set[str] = set()


def best_effort(what: str, fn, *args, **kwargs):
    """fn(*args, **kwargs), or None if it raises; the first failure of `what` is logged."""
    try:
        return fn(*args, **kwargs)
    except Exception as exc:      # best effort by contract: logged once, then given up quietly
        if what not in _said:
            _said.add(what)
            print(f"cornet: {what} failed ({type(exc).__name__}: {exc}); given up (logged once)",
                  file=sys.stderr, flush=True)
        return None
