"""Live switching (`[switching] kind = "live"`): a switch command received on
cornet/<fleet>/switch is refused or scheduled at the first step that can still be announced
ahead (shared.switching.decide_live_switch, a pure rule), the plan re-made from there, the
decision logged and published on the decision key; and the report of the signal the fleet
experienced."""
from __future__ import annotations

from shared import json_out
from shared.besteffort import best_effort
from coordinator.runtime.faults import plan_assignments


class LiveSwitching:
    """The coordinator's live-switch desk: `command(data)` for each command received,
    `report()` for the run's result document; every decision in `log`."""

    def __init__(self, coordinator, decision_publisher):
        self.co = coordinator
        self.pub = decision_publisher
        self.log: list[dict] = []          # every live switch command and what became of it

    def command(self, data: bytes) -> None:
        """A switch command (keys.switch): refused (unknown graph, not a live signal, past
        the end), or scheduled at the first step that can still be announced ahead and is
        dwell_min after the previous switch; the plan is re-made from that step, the
        switch logged and the decision published (keys.switch_decision)."""
        co = self.co
        from shared.switching import CommandRefused, decide_live_switch, parse_switch_command
        sch = co.fleet.schedule
        now = co.grant + 1 if co.mode == "lockstep" else co._realtime_k
        try:
            graph, cid = parse_switch_command(data)
        except CommandRefused as exc:
            co.invalid += 1
            co.event(f"live switch command refused: {exc}", "WARN")
            if exc.cid is not None:       # the sender can be told why (cornet switch waits for it)
                d = {"graph": None, "accepted": False, "step": None, "deferred": False, "asked_at": now,
                     "message": f"refused: {exc}", "id": exc.cid}
                self.log.append(d)
                best_effort("publishing a live switch decision", self.pub.put, json_out.dumps(d))
            return
        if sch.kind != "live":
            d = {"graph": graph, "accepted": False, "step": None, "deferred": False, "asked_at": now,
                 "message": f"refused: this fleet's switching signal is {sch.kind!r}, not live"}
        else:
            # announced ahead: after every step already granted (lockstep) or a lookahead
            # ahead of the clock (realtime), and after everything announced so far
            base = now if co.mode == "lockstep" else now + co.lookahead
            announced = max(co.ann.last, 0)
            d = decide_live_switch(graph, co.sc.graphs, now, max(base, announced + 1), sch.last_switch_step,
                                   sch.dwell_min_steps, co.K)
        d["id"] = cid
        self.log.append(d)
        if d["accepted"]:
            s, g = d["step"], d["graph"]
            sch.add_switch(s, g)
            co.ann.replan(plan_assignments(sch, co.ids, co.K, co.faults))
            co.plan = co.ann.plan
            if co.rec is not None:
                best_effort("logging the live switch to the recording", co.rec.topology, s, g,
                            co.experienced_edges(s, g))
        co.event(f"live switch command at step {now}: {d['message']}", "INFO" if d["accepted"] else "WARN")
        best_effort("publishing a live switch decision", self.pub.put, json_out.dumps(d))

    def report(self) -> dict:
        """The signal the fleet experienced (trace rows) and the live commands."""
        co = self.co
        sch = co.fleet.schedule
        planned = sch.switch_steps(co.K)
        return {"kind": sch.kind, "switches": [[s, g] for s, g in co.ann.experienced(planned, co.K)],
                "moved": [[s, J] for s, J in sorted(co.ann.moved.items())],
                "live": self.log,
                "refused": sum(1 for d in self.log if not d["accepted"])}
