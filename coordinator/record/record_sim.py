"""Feed a finished simulation into the Rerun recorder, exactly as a live run would."""
from __future__ import annotations

import time

from coordinator.record.recorder import FleetRecorder
from coordinator.signals import stop_on_signals


def record_simulation(fd, res, rec: FleetRecorder, rate: float = 0.0) -> None:
    """Log every step of `res` (a SimResult) and close the recording (also on SIGINT/SIGTERM)."""
    with stop_on_signals():
        feed_simulation(fd, res, rec, rate)


def feed_simulation(fd, res, rec: FleetRecorder, rate: float = 0.0) -> None:
    """Feed `res` step by step, as a live run's telemetry would arrive; `rate` (steps/s)
    throttles it (tests that interrupt a recording midway). Closes `rec`."""
    try:
        last_graph = None
        for k in range(res.steps):
            g = res.graph[k]
            if g != last_graph:
                edges = [(j, i, w) for i in fd.scenario.agent_ids
                         for j, w in fd.schedule.neighbours_in_graph(g, i)]
                rec.topology(k, g, edges)          # also writes the switch as a text entry
                last_graph = g
            rec.add_leader_sample(k, res.x0[k])
            for i in res.ids:
                rec.add_agent_sample(i, k, res.x[i][k], res.w[i][k], res.u[i][k], res.z[i][k],
                                     res.y_s[i][k], res.y_d[i][k], res.yhat[i][k])
            if rate:
                time.sleep(1.0 / rate)
    finally:
        rec.close()
