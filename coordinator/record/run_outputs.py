"""What `cornet run` leaves behind: the trajectories gathered from telemetry, turned into
the same figures `cornet simulate --plot` draws (steps without telemetry, e.g. realtime
overruns, are NaN and left as gaps)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from coordinator.analysis.simulate import SimResult


def result_from_saved(fd, npz_path: str | Path) -> SimResult:
    """A SimResult view of the .npz the coordinator saves (e, x, w, u, z per agent, x0)."""
    sc = fd.scenario
    from coordinator.analysis.trajectories import read_saved
    data = read_saved(str(npz_path))          # one file, or the slot files of a rotated run
    rows = data["x0"].shape[0]
    every = data["every"]                     # --record-every N: one row per N steps
    res = SimResult(scenario=sc.name, dt=sc.dt * every, steps=rows, ids=sc.agent_ids,
                    t=np.arange(rows) * sc.dt * every)
    for i in sc.agent_ids:
        res.e[i], res.x[i], res.w[i] = data[f"e_{i}"], data[f"x_{i}"], data[f"w_{i}"]
        res.u[i], res.z[i] = data[f"u_{i}"], data[f"z_{i}"]
    res.x0 = data["x0"]
    res.graph = [fd.schedule.graph_at(r * every) for r in range(rows)]
    return res


def write_figures(fd, npz_path: str | Path, out_png: str | Path) -> list[Path]:
    from coordinator.analysis.plots import save_figures
    return save_figures(fd, result_from_saved(fd, npz_path), out_png)
