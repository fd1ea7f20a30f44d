"""Who the coordinator of a secure fleet believes alive and ready (docs/security.md,
"tokens are hints").

Zenoh's liveliness tokens carry nothing to sign, a router relays every member's tokens
under its own name (its access control cannot tell a relayed token from one it declares),
and tokens of the same key from two sessions are one token to a subscriber: a router that
declares agent 3's token makes agent 3 look alive, and keeps it alive after agent 3 died
(the DELETE never comes while the router's copy stands). So in a secure fleet the
coordinator acts on a token only together with what the node itself says under its own key:

- every PROGRESS and REPORT carries a tag of its node's key to the coordinator and a
  strictly increasing number under it (shared/out_mac.py report_attachment; keys only in
  the node's and the coordinator's directories); in the subscriber callback a report not
  newer than the last accepted on its key is refused ("replay": a router replaying a dead
  node's last report would otherwise keep it alive), one without a valid tag too ("mac"),
  both counted (`refused`, the run's summary);
- a node is believed alive when its token is present *and* an authenticated report of it
  arrives after the token did (`token`, `heard`);
- a node believed alive that has sent no authenticated report for `silence` s is lost,
  token or not (`silent`): the coordinator treats it as a lost token and tells the fleet
  in a signed CLOCK "lost" message (agent/node.py), so no node waits on it;
- an edge j -> i of an assignment is ready when the source j saw i's edge token (its
  report) *and* the receiver i reports it declared it (`confirmed`): a token the router
  declares for i does not make the edge ready.

Without report keys (a plain fleet) every method answers as the token alone would, but
for one rule (`reported_back`): a node believed lost whose PROGRESS arrives after the loss
is alive. Its token's DELETE came when the coordinator's transport to it closed, and on one
transport samples come before its close, so that PROGRESS came over a new transport, from
the node running again; its token's PUT should have come first, and once in a CI rehearsal
did not (a paused leader's: the fleet waited for it, it gave up, docs/faults.md).
"""
from __future__ import annotations

import time

from shared.keys import node_of_key

# a node silent for this many --timeout (at least MIN_SILENCE s) is lost: fewer than the
# GRANT_TIMEOUTS x --timeout a lockstep agent waits for a grant before it gives up
# (agent/loop.py), so that a dead neighbour whose token a router keeps is found lost (and
# the fleet told) before its neighbours give the run up (tests/test_liveness_trust.py);
# a live node reports every PROGRESS_EVERY s while it waits (agent/node.py)
SILENCE_TIMEOUTS = 2
MIN_SILENCE = 2.0


class Liveness:
    def __init__(self, report_keys: dict[int, bytes] | None, timeout: float, clock=time.monotonic):
        self.keys = report_keys or None
        self.silence = max(MIN_SILENCE, SILENCE_TIMEOUTS * timeout)
        self.clock = clock
        self.tokens: set[int] = set()
        self.last: dict[int, float] = {}
        self.recv: dict[int, set] = {}          # receiver i -> the (src, switch step) tokens it reports
        self.refused: dict[str, int] = {}
        self.seq: dict[str, int] = {}           # key expression -> last accepted report number
        self._next_check = 0.0

    @property
    def secure(self) -> bool:
        return self.keys is not None

    def _refuse(self, why: str) -> None:
        self.refused[why] = self.refused.get(why, 0) + 1

    def wrap(self, cb):
        """The subscriber callback of PROGRESS / REPORT, cheapest first: a report whose
        number is not newer than the last accepted on its key is a replay, refused by its
        number alone ("replay"); one without a valid tag of its node's key is refused
        ("mac"); the number moves only after the tag verified; then `cb` queues it."""
        if self.keys is None:
            return cb
        from shared.out_mac import attachment_of, report_seq, verify_report
        keys, seen = self.keys, self.seq

        def checked(smp):
            ke = str(smp.key_expr)
            att = attachment_of(smp)
            seq = report_seq(att)
            if seq is not None and seq <= seen.get(ke, 0):
                self._refuse("replay")
                return
            key = keys.get(node_of_key(ke))
            if key is None or not verify_report(att, key, smp.payload.to_bytes()):
                self._refuse("mac")
                return
            seen[ke] = seq
            cb(smp)
        return checked

    def token(self, nid: int, put: bool) -> bool:
        """A token PUT or DELETE of node nid: whether to act on it now (a plain fleet: always;
        a secure one: a DELETE only, a PUT waits for the node's next authenticated report)."""
        if not self.secure:
            return True
        (self.tokens.add if put else self.tokens.discard)(nid)
        return not put

    def heard(self, nid: int, body: dict | None = None) -> bool:
        """An authenticated report of nid was handled: whether nid may now be believed alive
        (its token is present). `body`: a PROGRESS's counters (the edges it confirmed)."""
        if not self.secure:
            return False
        self.last[nid] = self.clock()
        if body is not None and "confirmed" in body:
            self.recv[nid] = {(int(s), int(w)) for s, w in body["confirmed"]}
        return nid in self.tokens

    def reported_back(self, nid: int, lost) -> bool:
        """A PROGRESS of nid was handled in a plain fleet: whether it makes nid, believed lost
        (`lost`: lost and not back), alive again without its token (see the module doc). A
        secure fleet has its own rule (`heard`: the token and an authenticated report)."""
        return not self.secure and nid in lost

    def silent(self, alive: set, done) -> list[int]:
        """The nodes believed alive, not finished (`done`), silent for more than `silence` s."""
        if not self.secure:
            return []
        now = self.clock()
        if now < self._next_check:
            return []
        self._next_check = now + 0.1
        return [n for n in sorted(alive) if n not in done and now - self.last.setdefault(n, now) > self.silence]

    def confirmed(self, edges: dict) -> dict:
        """`edges[j]`, source j's edge report (epoch, {(dst, slot): PUTs seen}, shared/
        edge_slots.py), less the tokens receiver dst does not report holding itself, as
        (source, slot) (a secure fleet; else unchanged)."""
        if not self.secure:
            return edges
        return {j: (epoch, {(d, sl): n for (d, sl), n in counts.items() if (j, sl) in self.recv.get(d, ())})
                for j, (epoch, counts) in edges.items()}
