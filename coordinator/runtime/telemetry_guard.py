"""Telemetry a secure coordinator stores (docs/security.md, "telemetry"): only batches its
nodes tagged.

A telemetry batch (shared/wire.py TelemetryBatch) is what the coordinator stores, records,
journals and sums into the run's result (e_i, the tail, trajectories.npz): the store keeps
the first row of each step it gets, so a router member that put agent i's batch before
agent i's own would choose what the run reports. In a secure fleet every batch carries a tag
for the coordinator under its node's report key (the key of its PROGRESS, held by the node's
process and the coordinator only; shared/out_mac.py TELEMETRY), and the coordinator's
subscriber callback judges each batch, cheapest first (`refusal`):

- a batch whose last step (read at its fixed place, shared/peek.py peek_step) the store holds
  already for that node is refused before its tag is checked, "telemetry_repeats": a node's
  batches follow each other in step (a rejoin goes on at a later step), so a genuine one can
  only repeat what is stored (the first row of a step is kept), and a resumed coordinator
  hears its journal's batches again from the nodes' caches, so a repeat is not an attack by
  itself and is not refused control;
- a batch without a valid tag of its node's key is refused, "telemetry_mac": a forgery,
  refused control (coordinator/launch/attack_report.py), a run with more than --max-rejected
  fails.

Without report keys (a plain fleet) the callback is the store's own, unchanged.
"""
from __future__ import annotations

from shared.keys import node_of_key
from shared.out_mac import attachment_of, verify_telemetry
from shared.peek import peek_step

REPEAT, MAC = "telemetry_repeats", "telemetry_mac"


def refusal(keys: dict, have: dict, nid: int | None, data: bytes, attachment: bytes | None) -> str | None:
    """Why a secure coordinator refuses the telemetry batch `data` heard on node `nid`'s key
    (None: it goes on to be decoded and stored). `keys`: node -> report key; `have`: node ->
    the store's per-step "row arrived" flags (coordinator/runtime/telemetry.py)."""
    h = have.get(nid)
    k = peek_step(data)
    if h is not None and k is not None and 0 <= k < len(h) and h[k]:
        return REPEAT
    key = keys.get(nid)
    if key is None or not verify_telemetry(attachment, key, data):
        return MAC
    return None


class TelemetryGuard:
    """The coordinator's telemetry callback in a secure fleet (see the module doc); `refused`
    counts by reason (the run's coordinator_invalid_by_reason)."""

    def __init__(self, report_keys: dict[int, bytes] | None, have: dict):
        self.keys = report_keys or None
        self.have = have
        self.refused: dict[str, int] = {}

    def wrap(self, cb):
        if self.keys is None:
            return cb
        keys, have, refused = self.keys, self.have, self.refused

        def checked(smp):
            why = refusal(keys, have, node_of_key(str(smp.key_expr)), smp.payload.to_bytes(), attachment_of(smp))
            if why is None:
                cb(smp)
            else:
                refused[why] = refused.get(why, 0) + 1
        return checked
