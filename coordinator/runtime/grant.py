"""How far a lockstep fleet may be granted: the pure rule of the coordinator's pacing.

    G = min(frontier + window, K - 1, s - 1, h)

frontier: the least last completed step over the live nodes; window: how far the fastest
node may run ahead of the slowest (each ring holds 2 window + stale + 16 steps, so no
sample can be ahead of its receiver's ring); s: the first announced switch whose new edges
are not all confirmed routable (readiness barrier, docs/runtime.md: a switch takes effect
only when every receiver's subscriber is seen by its source); h: the step a fault hold
stops at (a kill or pause not enacted yet, or an agent not back yet: docs/faults.md).
"""
from __future__ import annotations

DEFAULT_WINDOW = 32        # lockstep grant window, steps
DEFAULT_TIMEOUT = 5.0      # lockstep: s a silent neighbour is waited for
DEFAULT_STALE = 2          # realtime staleness bound, steps


def ring_length(window: int, stale: int) -> int:
    """Slots of every neighbour ring: a sample is at most `window` steps ahead of its receiver."""
    return 2 * window + stale + 16


def grant_limit(frontier: int, window: int, K: int, first_unconfirmed: int | None = None,
                hold: int | None = None) -> int:
    """The highest step the coordinator may grant (module doc). -1: nothing yet."""
    g = min(frontier + window, K - 1)
    if first_unconfirmed is not None:
        g = min(g, first_unconfirmed - 1)
    if hold is not None:
        g = min(g, hold)
    return g


def grant_due(g: int, granted: int, frontier: int, quantum: int) -> bool:
    """Whether to publish grant `g` now (last published: `granted`). A grant that moves by
    less than `quantum` steps waits while the slowest node is more than `quantum` steps
    from the last grant (nobody waits for it yet); with quantum 1 every increase goes out.
    A secure fleet signs every grant and every node verifies it: a quantum of window / 2
    publishes one grant per window / 2 steps of the slowest node instead of one per few
    steps, and never leaves a node waiting that a grant could release."""
    return g > granted and (g - granted >= quantum or frontier + quantum >= granted)
