"""The recording's entity tree and its default Rerun blueprint (docs/rerun.md)."""
from __future__ import annotations

import numpy as np

from agent.rerun_log import _rerun
from shared.keys import node_ids, node_label


def _names(prefix: str, dim: int) -> list[str]:
    return [prefix] if dim == 1 else [f"{prefix}[{j}]" for j in range(dim)]


def entity_paths(agent_id: int) -> dict[str, str]:
    """The entities one agent's telemetry goes to (see docs/rerun.md)."""
    base = f"agents/{agent_id}"
    return {"y": f"{base}/y", "yhat": f"{base}/yhat", "e": f"{base}/e", "u": f"{base}/u",
            "residual": f"{base}/residual",
            "estimate_error": f"{base}/estimate_error",
            "estimate_error_components": f"{base}/estimate_error/components"}


def default_blueprint(agent_ids: list[int], bodies: bool = False):
    """Time series per quantity (y, e, u, estimate_error), the topology graph, the event
    log, and the time panel on `step`; with `bodies`, a 3D view of the MuJoCo bodies
    (coordinator/record/bodies3d.py) beside the plots."""
    _, rrb = _rerun()
    paths = [entity_paths(i) for i in agent_ids]
    y = rrb.TimeSeriesView(name="y: outputs y_d,i and reference y_d0",
                           contents=["leader/y"] + [p["y"] for p in paths])
    e = rrb.TimeSeriesView(name="e: tracking errors", contents=[p["e"] for p in paths])
    u = rrb.TimeSeriesView(name="u: control inputs", contents=[p["u"] for p in paths])
    est = rrb.TimeSeriesView(name="estimate error |W[x;w;x0] - E z|",
                             contents=[p["estimate_error"] for p in paths])
    res = rrb.TimeSeriesView(name="r: residuals y_d,i - yhat_i (measured)", contents=[p["residual"] for p in paths])
    graph = rrb.GraphView(name="topology", origin="topology")
    # the recorder's events, and those agents log themselves (AgentSideLogger.text)
    log = rrb.TextLogView(name="events", origin="/",
                          contents=["events"] + [f"agents/{i}/agent/events" for i in agent_ids])
    side = [graph, log]
    if bodies:
        from coordinator.record.bodies3d import ROOT
        side.insert(0, rrb.Spatial3DView(name="bodies (MuJoCo)", origin=ROOT))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Grid(y, e, u, est, res),
            rrb.Vertical(*side, row_shares=[1] * len(side)),
            column_shares=[3, 1],
        ),
        # "following": the cursor stays on the newest step, live and when a file is opened
        rrb.TimePanel(timeline="step", play_state="following"),
        collapse_panels=False,
    )


def log_topology(rr, to, k: int, dt: float, graph: str, edges, agent_ids, note: str = "") -> None:
    """The graph in force from step k on under `topology` (leader on the left of a fixed
    circle, so the picture does not jump at a switch) and a text entry under `events`."""
    nodes = node_ids(agent_ids)
    nodes += sorted({v for e in edges for v in e[:2]} - set(nodes))
    labels = [node_label(v) for v in nodes]
    # a fixed circle, leader on the left, so that the picture does not jump at a switch
    ang = np.pi + 2 * np.pi * np.arange(len(nodes)) / len(nodes)
    pos = np.stack([120 * np.cos(ang), -120 * np.sin(ang)], axis=1)
    desc = ", ".join(f"{p}->{c}" + ("" if float(wt) == 1.0 else f" ({float(wt):g})") for p, c, wt in edges)
    to.set_time("step", sequence=int(k))
    to.set_time("sim_time", duration=np.timedelta64(int(round(k * dt * 1e9)), "ns"))
    to.log("topology", rr.GraphNodes([str(v) for v in nodes], labels=labels, positions=pos),
           rr.GraphEdges([(str(p), str(c)) for p, c, _ in edges], graph_type="directed"))
    to.log("events", rr.TextLog(f"k={k}: topology {graph}: {desc or 'no edges'}{note}", level="INFO"))
