"""What a node counts while it runs (reported in PROGRESS and REPORT, docs/runtime.md)."""
from __future__ import annotations

from shared import wire


class Counters:
    """Per-node counters: samples received and dropped (by reason), absent edges, overruns."""
    __slots__ = ("received", "stale", "late", "overruns", "timeouts", "invalid", "absent_dead", "rejoins",
                 "held", "plant_lost", "revived", "resubscribed")

    def __init__(self):
        self.received = 0
        self.stale = 0
        self.late = 0          # realtime: r_j[m] missing, an older step m' within the bound used
        self.overruns = 0
        self.timeouts = 0
        self.absent_dead = 0   # edges absent because the neighbour was dead or not yet rejoined
        self.rejoins = 0       # times this node jumped ahead to rejoin the fleet
        self.held = 0          # realtime: advances past the announced horizon, assignment held (agent/horizon.py)
        self.plant_lost = 0    # steps without a measurement: the on_plant_loss action (docs/plants.md)
        self.revived = 0       # realtime: a node believed dead found alive by a new sample (agent/neighbours.py)
        self.resubscribed = 0  # realtime: a live neighbour silent for QUIET_S subscribed to anew
        self.invalid = dict.fromkeys(wire.REASONS, 0)

    def bad(self, reason: str) -> None:
        self.invalid[reason] = self.invalid.get(reason, 0) + 1

    def as_dict(self) -> dict:
        return {"received": self.received, "invalid": sum(self.invalid.values()),
                "invalid_by_reason": {k: v for k, v in self.invalid.items() if v},
                "stale": self.stale, "late": self.late, "overruns": self.overruns, "timeouts": self.timeouts,
                "absent_dead": self.absent_dead, "rejoins": self.rejoins,
                "held": self.held, "plant_lost": self.plant_lost, "revived": self.revived,
                "resubscribed": self.resubscribed}
