"""Edge tokens on a bounded set of keys: the readiness barrier's rule (docs/runtime.md).

Agent i, told (ASSIGN) that source j is its in-neighbour from step s on, subscribes to j's
output and then declares the liveliness token ``@cornet_lv/<fleet>/edge/<j>/<i>/<slot>``
with ``slot = s mod R`` (`edge_slot`); it undeclares it when s is in force. Source j sees
the token (declarations travel in order on a link: its route to i's subscriber is there)
and reports it in its PROGRESS. Zenoh 1.10 keeps ~1.3 KB of routing state for every token
key it has seen, in every peer, after the token is gone (bench/zenoh_unique_keys.py): a
key per switch grew every process without bound; R keys per edge bound it.

A slot is reused, so a token seen on it may be an old one (switch s - R, or a collision
inside one agent, below). The source therefore reports, per (dst, slot) present, how many
PUTs it has seen of that key since its session began (`EdgeSightings`), with a random
`epoch` naming the session; the coordinator takes, when it announces s, the count it knows
then as the baseline (`baseline`), and the switch is confirmed by j once j reports the key
present with a count above the baseline, or present from another session (`confirms`).

Why a token of switch s - R (or earlier) is never taken as confirmation of s, lockstep:
the coordinator announces s once the frontier F (the least completed step of the live
nodes) has s <= F + reach + lookahead (coordinator/runtime/coordinator.py). With
R > reach + lookahead, s - R < F: every live node has done step s - R, so s - R was granted,
so it was confirmed first (the grant stops before the first unconfirmed switch): the
coordinator had processed a report of j counting the PUT of the old token. The baseline
taken at the announcement therefore already counts it (or a later report shows the key
absent: j saw the old token go, and sees no PUT of it again); a count above the baseline is
a PUT j saw after the announcement was sent, i.e. of a token declared after i received it.
Older tokens on the slot (s - 2R, ...) were counted before s - R's. A source that restarted
(another epoch) sees only the tokens alive when it subscribed, with their subscriptions.

Realtime announces `lookahead` steps ahead of the clock, and an agent may lag it (paused):
then agent i may get switch s while s - R is still pending on the same key. The agent
declares the key anew (undeclare, then declare: a new PUT) and keeps it for s; the release
of s - R leaves it. Safe as well: i stays subscribed to j from the old token on, because the
pending s needs j. The barrier is best effort in realtime anyway (an unconfirmed switch
reached is counted, `late_switches`). R is above the defaults (lockstep window 32:
reach + lookahead 64, secure fleet 79; realtime lookahead max(20, 0.2 s / dt) < R for
dt > 1.6 ms); a wider window only makes such collisions possible, handled as above.
"""
from __future__ import annotations

import os

EDGE_TOKEN_SLOTS = 128     # R: token keys per edge (the C agent: CORNET_EDGE_SLOTS, shared/codegen.py)


def edge_slot(s: int) -> int:
    """The token slot of switch step s."""
    return int(s) % EDGE_TOKEN_SLOTS


def new_epoch() -> int:
    """A random id of one source's session (31 bits: a msgpack int everywhere)."""
    return int.from_bytes(os.urandom(4), "little") & 0x7FFFFFFF


class EdgeSightings:
    """Source side: the edge tokens naming this node as source, as its liveliness
    subscriber sees them; `report()` goes into PROGRESS."""

    def __init__(self):
        self.epoch = new_epoch()
        self.puts: dict[tuple[int, int], int] = {}   # (dst, slot) -> PUTs seen (bounded: R per dst)
        self.present: set[tuple[int, int]] = set()
        self.version = 0                             # changes with every sighting (news to report)

    def seen(self, dst: int, slot: int, put: bool) -> None:
        k = (dst, slot)
        self.version += 1
        if put:
            self.puts[k] = self.puts.get(k, 0) + 1
            self.present.add(k)
        else:
            self.present.discard(k)

    def report(self) -> list[list[int]]:
        """[[dst, slot, puts], ...] of the tokens present, sorted."""
        return [[d, sl, self.puts[(d, sl)]] for d, sl in sorted(self.present)]


# ------------------------------------------------------------------ coordinator side
# A source's report: (epoch or None if never heard, {(dst, slot): puts} of the keys present).
NO_REPORT: tuple = (None, {})
NO_BASE: tuple = (None, 0)      # no baseline (announced before anything was heard of the source)


def parse_report(body: dict) -> tuple:
    """The edge report in a PROGRESS body; TypeError / ValueError if malformed."""
    epoch = body.get("edge_epoch")
    if epoch is not None and type(epoch) is not int:
        raise TypeError("edge_epoch")
    counts = {}
    for d, sl, n in body.get("edges", []):
        counts[(int(d), int(sl))] = int(n)
    return epoch, counts


def baseline(report: tuple, dst: int, s: int) -> tuple:
    """What the coordinator knows of j's tokens to `dst` on s's slot when it announces s."""
    epoch, counts = report
    return epoch, counts.get((dst, edge_slot(s)), 0)


def confirms(base: tuple, report: tuple, dst: int, s: int) -> bool:
    """Has the source's `report` confirmed switch s of agent `dst`, given the `base`line
    taken when s was announced? The key present, with a PUT counted after the baseline or
    seen by another session of the source (see the module doc)."""
    epoch, counts = report
    n = counts.get((dst, edge_slot(s)))
    if n is None or epoch is None:
        return False
    b_epoch, b_n = base
    return epoch != b_epoch or n > b_n
