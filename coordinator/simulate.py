"""The reference simulator: the whole network in one process, at the fixed step, under
the switching signal, driving the *same* `agent.step.AgentStep` and `agent.plant` code as
the agent processes, in the same order per step:

    leader output y_d0[k]
    every agent: measure y_s[k], y_d[k]; observe -> u[k], yhat[k], r[k]   (what it publishes)
    every agent: advance with its in-neighbours' values of step m = k - delay
    every plant: actuate u[k]; the leader advances

so a lockstep distributed run equals it bit for bit. `simulate_fused` propagates the
whole network with one matrix per graph instead (faster; equal to rounding).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from agent.plant import LeaderStep, SimulatedPlant, tracking_error, tracking_error_rows
from agent.step import AgentStep
from shared.design import FleetDesign, design_fleet
from shared.faults import removed_edges
from shared.metrics import error_metrics
from shared.scenario import Scenario



@dataclass
class SimResult:
    scenario: str
    dt: float
    steps: int
    ids: list
    t: np.ndarray
    e: dict = field(default_factory=dict)        # id -> (steps, pe)
    u: dict = field(default_factory=dict)
    x: dict = field(default_factory=dict)
    w: dict = field(default_factory=dict)
    z: dict = field(default_factory=dict)
    y_d: dict = field(default_factory=dict)
    yhat: dict = field(default_factory=dict)
    y_s: dict = field(default_factory=dict)
    x0: np.ndarray | None = None
    y0: np.ndarray | None = None
    graph: list = field(default_factory=list)    # graph name of each step

    def metrics(self) -> dict:
        return {str(i): error_metrics(self.dt, self.e[i], self.u[i]) for i in self.ids}

    def max_abs_e_over(self, t0: float, t1: float | None = None) -> float:
        sel = (self.t >= t0 - 1e-12) & ((self.t <= t1 + 1e-12) if t1 is not None else True)
        return float(max(np.max(np.abs(self.e[i][sel])) for i in self.ids))


def _fleet(target) -> FleetDesign:
    return target if isinstance(target, FleetDesign) else design_fleet(target)


def simulate(target: Scenario | FleetDesign, steps: int | None = None, progress: bool = False,
             keep_states: bool = True, faults=None) -> SimResult:
    """`faults` (a shared.faults.FaultPlan): run the signal the plan leaves the fleet with -
    edges of dropped links, partitions and dead or paused senders are absent at those steps
    (the topological effect only; process restarts are the runtime's business)."""
    fd = _fleet(target)
    sc = fd.scenario
    steps = int(round(sc.duration / sc.dt)) if steps is None else int(steps)
    ids = sc.agent_ids
    delay = sc.delay
    slots = delay + 1
    agents = [AgentStep(fd.agents[i]) for i in ids]
    plants = [SimulatedPlant(fd.agents[i]) for i in ids]
    leader = LeaderStep(fd.leader)
    node = {0: -1, **{aid: j for j, aid in enumerate(ids)}}
    p2 = fd.leader.C0.shape[0]
    hist_r = np.zeros((slots, len(ids) + 1, p2))        # [slot, node(0 = leader), :] = r_j of that step
    ys = [np.zeros(fd.agents[i].p1) for i in ids]
    yd = [np.zeros(fd.agents[i].p2) for i in ids]
    maxnb = len(ids) + 1
    w_buf = np.zeros(maxnb)
    r_buf = np.zeros((maxnb, p2))
    res = SimResult(scenario=sc.name, dt=sc.dt, steps=steps, ids=ids, t=np.arange(steps) * sc.dt)
    B = {i: fd.agents[i] for i in ids}
    for i in ids:
        b = B[i]
        res.e[i] = np.zeros((steps, b.Ds.shape[0])); res.u[i] = np.zeros((steps, b.m))
        res.y_d[i] = np.zeros((steps, b.p2)); res.yhat[i] = np.zeros((steps, b.p2))
        if keep_states:
            res.x[i] = np.zeros((steps, b.n)); res.w[i] = np.zeros((steps, b.q)); res.z[i] = np.zeros((steps, b.nz))
            res.y_s[i] = np.zeros((steps, b.p1))
    res.x0 = np.zeros((steps, fd.leader.A0d.shape[0])); res.y0 = np.zeros((steps, p2))
    # neighbour tables per schedule segment, resolved once (no lookups inside the step loop)
    seg_nb = {}
    for s in fd.schedule.segments:
        seg_nb[s.graph] = [[(node[j], wgt) for j, wgt in fd.schedule.neighbours_in_graph(s.graph, i)] for i in ids]
    segs = fd.schedule.segments
    seg_of_step = np.array([fd.schedule.segment_index(k) for k in range(steps)], dtype=np.int64)
    bar = _Progress(steps) if progress else None
    _id = (lambda j: 0 if j < 0 else ids[j])
    for k in range(steps):
        slot = k % slots
        y0 = leader.output()
        hist_r[slot, 0] = y0
        res.x0[k] = leader.x0; res.y0[k] = y0
        for a, (st, pl) in enumerate(zip(agents, plants)):
            pl.measure(ys[a], yd[a])
            st.observe(k, ys[a], yd[a])
            hist_r[slot, a + 1] = st.r
            if keep_states:
                res.z[ids[a]][k] = st.z          # z[k], before advance
        m = k - delay
        if m >= 0:
            nbs = seg_nb[segs[seg_of_step[m]].graph]
            if faults:
                cut = removed_edges(faults, m)
                if cut:
                    nbs = [[(j, wgt) for j, wgt in nb if (_id(j), i) not in cut and (_id(j), "*") not in cut]
                           for i, nb in zip(ids, nbs)]
            mslot = m % slots
            for a, st in enumerate(agents):
                nb = nbs[a]
                for c, (j, wgt) in enumerate(nb):
                    w_buf[c] = wgt
                    r_buf[c] = hist_r[mslot, j + 1]
                st.advance(len(nb), w_buf, r_buf)
        else:
            for st in agents:
                st.advance(0, w_buf, r_buf)
        for a, (i, st, pl) in enumerate(zip(ids, agents, plants)):
            b = B[i]
            res.e[i][k] = tracking_error(b, pl.x, pl.w, leader.x0)
            res.u[i][k] = st.u; res.y_d[i][k] = yd[a]; res.yhat[i][k] = st.yhat
            if keep_states:
                res.x[i][k] = pl.x; res.w[i][k] = pl.w; res.y_s[i][k] = ys[a]
            pl.actuate(st.u)
        leader.advance()
        if bar is not None:
            bar.update(k + 1)
    if bar is not None:
        bar.close()
    res.graph = [segs[g].graph for g in seg_of_step]
    return res


def inter_sample_ripple(fd: FleetDesign, res: SimResult, tail_fraction: float = 0.1, points: int = 8) -> float:
    """max |e_i(t)| between samples over the last part of the run, with u held (ZOH) and
    plants and exosystems evolving continuously inside each step."""
    import scipy.linalg as sla
    from shared.linalg import zoh
    sc = fd.scenario
    k0 = int(res.steps * (1 - tail_fraction))
    worst = 0.0
    for a in sc.agents:
        b = fd.agents[a.id]
        for j in range(1, points):
            tau = sc.dt * j / points
            Ad, Bd = zoh(a.A, a.B, tau)
            A0t = sla.expm(sc.leader.A * tau)
            x = res.x[a.id][k0:] @ Ad.T + res.u[a.id][k0:] @ Bd.T
            W = res.w[a.id][k0:] @ sla.expm(a.S * tau).T if a.q else res.w[a.id][k0:]
            e = tracking_error_rows(b.Ds, b.Dw, b.D0, x, W, res.x0[k0:] @ A0t.T)
            worst = max(worst, float(np.max(np.abs(e))))
    return worst


class _Progress:
    """A progress bar, drawn only when stdout is a terminal (never in --json mode, pipes
    or CI logs), and erased before the summary is printed."""

    def __init__(self, total: int):
        self.total, self.last = total, -1
        self.on = sys.stdout.isatty()

    def update(self, k: int):
        if not self.on:
            return
        pct = int(100 * k / self.total)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stdout.write(f"\r  simulating [{bar:<25}] {pct:3d}%")
            sys.stdout.flush()

    def close(self):
        if self.on:
            sys.stdout.write("\r" + " " * 50 + "\r")
            sys.stdout.flush()
