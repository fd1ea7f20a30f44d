"""The reference simulator: the whole network in one process, at the fixed step, under
the switching signal, driving the *same* `agent.step.AgentStep` and `agent.plant` code as
the agent processes, in the same order per step:

    leader output y_d0[k]
    every agent: measure y_s[k], y_d[k]; observe -> u[k], yhat[k], r[k]   (what it publishes)
    every agent: advance with its in-neighbours' values of step m = k - delay
    every plant: actuate u[k]; the leader advances

so a lockstep distributed run equals it bit for bit (`simulate`, `cornet simulate
--agent-path`). `simulate_network` (the default of `cornet simulate`) propagates the whole
network with one matrix per graph instead (coordinator/analysis/reference.py::fused_states, ~100x
faster, equal to rounding) and returns the same `SimResult`.

Both stop at the first non-finite state (a design run with --force that diverges): the
result holds the steps before it and `stopped` says which agent, which quantity and which
step. numpy's overflow warnings are silenced inside; the non-finite state is found instead.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.adapters import open_plant
from agent.plant import LeaderStep, tracking_error, tracking_error_rows
from agent.step import AgentStep
from shared.design import FleetDesign, design_fleet
from shared.faults import removed_edges
from shared.metrics import error_metrics, with_measured
from shared.scenario import Scenario

from coordinator.analysis.reference import BLOCK, fused_states, segment_of_steps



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
    path: str = "agent"                          # "agent" (AgentStep per agent) | "fused"
    stopped: dict | None = None                  # first non-finite state: step, t, agent, quantity

    def truncate(self, k: int) -> None:
        """Keep steps 0 .. k - 1 only."""
        self.steps = k
        self.t = self.t[:k]
        for d in (self.e, self.u, self.x, self.w, self.z, self.y_d, self.yhat, self.y_s):
            for i in d:
                d[i] = d[i][:k]
        self.x0, self.y0 = self.x0[:k], self.y0[:k]
        self.graph = self.graph[:k]

    def metrics(self) -> dict:
        return {str(i): with_measured(error_metrics(self.dt, self.e[i], self.u[i]), self.y_d[i] - self.yhat[i], self.u[i])
                for i in self.ids}

    def max_abs_e_over(self, t0: float, t1: float | None = None) -> float:
        sel = (self.t >= t0 - 1e-12) & ((self.t <= t1 + 1e-12) if t1 is not None else True)
        return float(max(np.max(np.abs(self.e[i][sel])) for i in self.ids))


def _fleet(target) -> FleetDesign:
    return target if isinstance(target, FleetDesign) else design_fleet(target)


def simulate(target: Scenario | FleetDesign, steps: int | None = None, progress: bool = False,
             keep_states: bool = True, faults=None, c_agents=()) -> SimResult:
    """The per-agent path. `faults` (a shared.faults.FaultPlan): run the signal the plan
    leaves the fleet with - edges of dropped links, partitions and dead or paused senders are
    absent at those steps (the topological effect only; process restarts are the runtime's
    business). `c_agents`: agents whose step and plant run the generated C kernel
    (agent/c_kernel.py), as a compiled C agent does. Stops at the first non-finite state (of x, w, z, e or u per agent; of e and u
    only when keep_states is False), checked every CHECK_EVERY steps on what was recorded."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _simulate(target, steps, progress, keep_states, faults, c_agents)


CHECK_EVERY = 256        # steps between finiteness checks of the per-agent path (exact: rows are kept)


def _simulate(target, steps, progress, keep_states, faults, c_agents=()) -> SimResult:
    fd = _fleet(target)
    sc = fd.scenario
    steps = sc.steps if steps is None else int(steps)
    ids = sc.agent_ids
    delay = sc.delay
    slots = delay + 1
    agents = [AgentStep(fd.agents[i]) for i in ids]
    plants = [open_plant(None, fd.agents[i]) for i in ids]   # the scenario's plant (agent/adapters.py)
    if c_agents:
        from agent.c_kernel import step_and_plant
        for a, i in enumerate(ids):
            if i in c_agents:
                agents[a], plants[a] = step_and_plant(fd.agents[i], "c")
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
    nan_x = [np.full(B[i].n, np.nan) for i in ids]
    nan_w = [np.full(B[i].q, np.nan) for i in ids]
    for i in ids:
        b = B[i]
        res.e[i] = np.zeros((steps, b.Ds.shape[0])); res.u[i] = np.zeros((steps, b.m))
        res.y_d[i] = np.zeros((steps, b.p2)); res.yhat[i] = np.zeros((steps, b.p2))
        if keep_states:
            res.x[i] = np.zeros((steps, b.n)); res.w[i] = np.zeros((steps, b.q)); res.z[i] = np.zeros((steps, b.nz))
            res.y_s[i] = np.zeros((steps, b.p1))
    res.x0 = np.zeros((steps, fd.leader.A0d.shape[0])); res.y0 = np.zeros((steps, p2))
    # neighbour tables per schedule segment, resolved once (no lookups inside the step loop)
    seg_nb = {g: [[(node[j], wgt) for j, wgt in fd.schedule.neighbours_in_graph(g, i)] for i in ids]
              for g in sc.graphs}
    seg_of_step = np.array([fd.schedule.segment_index(k) for k in range(steps)], dtype=np.int64)
    segs = fd.schedule.segments          # after segment_index: a drawn signal is extended to `steps`
    if progress:
        from coordinator.launch.status import StepBar
    bar = StepBar(steps, "simulating") if progress else None
    checked = 0
    _id = (lambda j: 0 if j < 0 else ids[j])
    for k in range(steps):
        slot = k % slots
        y0 = leader.output()
        hist_r[slot, 0] = y0
        res.x0[k] = leader.x0; res.y0[k] = y0
        for a, (st, pl) in enumerate(zip(agents, plants)):
            pl.measure(k, ys[a], yd[a])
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
            tr = pl.truth()
            if tr is None:              # the adapter reports no ground truth: no e_i (docs/plants.md)
                x, w = nan_x[a], nan_w[a]
                res.e[i][k] = np.nan
            else:
                x, w = tr
                res.e[i][k] = tracking_error(b, x, w, leader.x0)
            res.u[i][k] = st.u; res.y_d[i][k] = yd[a]; res.yhat[i][k] = st.yhat
            if keep_states:
                res.x[i][k] = x; res.w[i][k] = w; res.y_s[i][k] = ys[a]
            pl.actuate(k, st.u)
        leader.advance()
        if bar is not None:
            bar.update(k + 1)
        if (k + 1) % CHECK_EVERY == 0 or k + 1 == steps:
            bad = first_non_finite(res, checked, k + 1)
            checked = k + 1
            if bad is not None:
                res.graph = [segs[g].graph for g in seg_of_step]
                res.stopped = bad
                res.truncate(bad["step"])
                break
    if bar is not None:
        bar.close()
    if res.stopped is None:
        res.graph = [segs[g].graph for g in seg_of_step]
    return res


def first_non_finite(res: SimResult, k0: int, k1: int) -> dict | None:
    """The first step in [k0, k1) at which some agent's recorded x, w, z, e or u is not
    finite, with the agent and the quantity; None if all are finite."""
    first = None
    for i in res.ids:
        for name in ("x", "w", "z", "e", "u"):
            arr = getattr(res, name).get(i)
            if arr is None or not arr.shape[1]:
                continue
            rows = np.flatnonzero(~np.isfinite(arr[k0:k1]).all(axis=1))
            if rows.size and (first is None or k0 + rows[0] < first[0]):
                first = (k0 + int(rows[0]), i, name)
    if first is None:
        return None
    k, i, name = first
    return {"step": k, "t": k * res.dt, "agent": i, "quantity": name}


def fused_unavailable(fd: FleetDesign) -> str | None:
    """Why the fused path cannot run this fleet (None: it can). It propagates the linear
    model; a plant that is not the model (an adapter other than the exact ZOH, noise,
    saturation, a disturbance, a mismatched A or B: docs/plants.md) needs every agent's own
    step, the per-agent path."""
    for i, b in fd.agents.items():
        if b.adapter != "sim":
            return f"agent {i}'s plant is the adapter {b.adapter!r}"
        if b.noise_std > 0 or b.u_max is not None or b.u_dist is not None or b.plant_Ad is not None:
            return f"agent {i}'s [plant] options (noise, saturation, disturbance or mismatch)"
    return None


def simulate_network(target: Scenario | FleetDesign, steps: int | None = None) -> SimResult:
    """The fused path: the same fixed-step system as `simulate` (the bundles' maps as one
    matrix per graph, coordinator/analysis/reference.py::fused_states), every recorded quantity
    derived from the states afterwards. Equal to the per-agent path to rounding (another
    summation order); no fault plan (use `simulate`)."""
    fd = _fleet(target)
    sc = fd.scenario
    steps = sc.steps if steps is None else int(steps)
    ids = sc.agent_ids
    with np.errstate(over="ignore", invalid="ignore"):
        S, lay = fused_states(fd, steps)
        k = len(S)
        res = SimResult(scenario=sc.name, dt=sc.dt, steps=k, ids=ids, t=np.arange(k) * sc.dt, path="fused")
        n0 = fd.leader.A0d.shape[0]
        res.x0 = S[:, lay.x0_off:lay.x0_off + n0]
        res.y0 = res.x0 @ fd.leader.C0.T
        for j, i in enumerate(ids):
            b = fd.agents[i]
            x = S[:, lay.offs[j]:lay.offs[j] + b.n]
            z = S[:, lay.offs[j] + b.n:lay.offs[j] + b.n + b.nz]
            w = S[:, lay.w_offs[j]:lay.w_offs[j] + b.q]
            res.x[i], res.z[i], res.w[i] = x, z, w
            res.u[i] = z @ b.Ku.T
            res.yhat[i] = z @ b.Hd.T
            res.y_d[i] = x @ b.Cd.T
            res.y_s[i] = x @ b.Cs.T + (w @ b.Cw.T if b.q else 0.0)
            res.e[i] = tracking_error_rows(b.Ds, b.Dw, b.D0, x, w, res.x0)
        names = [s.graph for s in fd.schedule.segments]
        res.graph = [names[g] for g in segment_of_steps(fd.schedule, k)]
        # fused_states stops after the first block of powers that holds a non-finite state
        bad = first_non_finite(res, max(0, k - 2 * BLOCK), k)
    if bad is not None:
        res.stopped = bad
        res.truncate(bad["step"])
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
        if np.isnan(res.x[a.id][k0:]).any():      # no ground truth from this agent's plant
            continue
        for j in range(1, points):
            tau = sc.dt * j / points
            Ad, Bd = zoh(a.A, a.B, tau)
            A0t = sla.expm(sc.leader.A * tau)
            x = res.x[a.id][k0:] @ Ad.T + res.u[a.id][k0:] @ Bd.T
            W = res.w[a.id][k0:] @ sla.expm(a.S * tau).T if a.q else res.w[a.id][k0:]
            e = tracking_error_rows(b.Ds, b.Dw, b.D0, x, W, res.x0[k0:] @ A0t.T)
            worst = max(worst, float(np.max(np.abs(e))))
    return worst
