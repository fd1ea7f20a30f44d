"""Feed a finished simulation into the Rerun recorder, exactly as a live run would."""
from __future__ import annotations

import uuid


def record_simulation(fd, res, rrd=None, connect=None, serve=False, run_id: str | None = None) -> str:
    from .recorder import FleetRecorder
    run_id = run_id or f"sim-{fd.scenario.name}-{uuid.uuid4().hex[:8]}"
    rec = FleetRecorder(fd, run_id, rrd=rrd, connect=connect, serve=serve)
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
    finally:
        rec.close()
    return run_id
