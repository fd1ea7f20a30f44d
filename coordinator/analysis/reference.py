"""Whole-network propagation with one matrix per graph.

- `simulate_fused`: the fixed-step system the runtime executes (the bundles' maps), as one
  sparse linear map per graph; equal to the per-agent simulator up to rounding, faster.
- `continuous_reference`: the paper's continuous closed loop (plants, exosystems, observers,
  controllers) propagated exactly with the matrix exponential between switching instants,
  sampled on a grid; `continuous_ode` is the same system for scipy's solve_ivp (Radau),
  used in the tests as an independent cross-check.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from shared.certificate import _layout, continuous_generator, exo_layout
from shared.design import FleetDesign
from agent.plant import tracking_error_rows
from coordinator.analysis.sparse_step import sparse_step_matrix


def _state0(fd: FleetDesign, bundles, delay):
    offs, hist, _ = _layout(bundles, delay)
    n0, p2 = fd.leader.A0d.shape[0], fd.leader.C0.shape[0]
    w_offs, x0_off, h0, N = exo_layout(bundles, delay, n0, p2)
    s = np.zeros(N)
    for i, b in enumerate(bundles):
        s[offs[i]:offs[i] + b.n] = b.x_init
        s[w_offs[i]:w_offs[i] + b.q] = b.w_init
    s[x0_off:x0_off + n0] = fd.leader.x_init
    return s, offs, w_offs, x0_off


BLOCK = 64        # steps per dense block of powers, and between two finiteness checks
DENSE_MAX = 64    # states up to which each graph's map is dense and propagated by block powers


def _powers(M: np.ndarray, B: int) -> np.ndarray:
    """[M; M^2; ...; M^B] stacked, shape (B*N, N), for block propagation."""
    out = np.empty((B,) + M.shape)
    P = M
    for j in range(B):
        out[j] = P
        P = M @ P
    return out.reshape(B * M.shape[0], M.shape[1])


def _propagate(stack: np.ndarray, s: np.ndarray, n: int, out: np.ndarray, k: int, B: int) -> tuple[np.ndarray, int]:
    """Write s_{k+1} .. s_{k+n} = M^j s into out (rows k+1 ..) with one matmul per B steps;
    returns the last state and the number of steps written, which is less than n when a
    block holds a non-finite state (propagation stops after that block). stack = _powers(M, B)."""
    N = s.size
    done = 0
    while done < n:
        m = min(B, n - done)
        blk = (stack[: m * N] @ s).reshape(m, N)
        out[k + 1 + done: k + 1 + done + m] = blk
        s = blk[-1]
        done += m
        if not np.isfinite(blk).all():
            break
    return s, done


@dataclass
class FusedLayout:
    """Where each agent's x, z, w and the leader's x0 sit in the fused state (see
    shared.certificate.step_matrix with leader=...)."""
    offs: list
    w_offs: list
    x0_off: int


def fused_states(fd: FleetDesign, steps: int | None = None) -> tuple[np.ndarray, FusedLayout]:
    """The whole network's state s[k], k = 0 .. steps - 1, of the fixed-step system the
    runtime executes, one sparse matrix-vector product per step (each graph's map assembled
    once by coordinator/analysis/sparse_step.py: memory and time linear in agents + edges); up to
    DENSE_MAX states, dense block powers instead (one matmul per BLOCK steps).
    At the first non-finite state propagation stops: the rows from the first block that holds
    one are returned (the caller finds the first non-finite row; numpy's overflow warnings
    are the caller's to silence)."""
    sc = fd.scenario
    steps = sc.steps if steps is None else steps
    ids = sc.agent_ids
    bundles = [fd.agents[i] for i in ids]
    delay = sc.delay
    s, offs, w_offs, x0_off = _state0(fd, bundles, delay)
    mats = {g: sparse_step_matrix(bundles, g_spec.adjacency, delay, leader=fd.leader) for g, g_spec in sc.graphs.items()}
    S = np.empty((steps + 1, s.size))
    sched = fd.schedule
    S[0] = s
    # at step k the innovation uses the graph of step k - delay (none before step `delay`)
    k = 0
    if delay and steps:
        M0 = sparse_step_matrix(bundles, np.zeros((len(bundles) + 1,) * 2), delay, leader=fd.leader)
    while k < min(delay, steps):
        s = M0 @ s
        k += 1
        S[k] = s
    seg = segment_of_steps(sched, steps)
    names = [sg.graph for sg in sched.segments]
    if s.size <= DENSE_MAX:
        # a small network: each graph's dense map, block powers, one matmul per BLOCK steps
        # (9x faster than a sparse product per step on Example 1: no per-step Python)
        graph_of_m = np.array([names.index(names[j]) for j in range(len(names))])[seg]
        run_end = np.append(np.flatnonzero(np.diff(graph_of_m)) + 1, steps)   # exclusive end of each run
        stacks = {}
        while k < steps:
            m = k - delay
            g = names[seg[m]]
            n = min(run_end[np.searchsorted(run_end, m, side="right")] - m, steps - k)
            if g not in stacks:
                stacks[g] = _powers(mats[g].toarray(), BLOCK)
            s, done = _propagate(stacks[g], s, n, S, k, BLOCK)
            k += done
            if done < n:
                break
        return S[:min(k + 1, steps)], FusedLayout(offs=offs, w_offs=w_offs, x0_off=x0_off)
    by_m = [mats[names[j]] for j in range(len(names))]
    checked = k
    # one sparse product per step (memory and time linear in agents + edges); the rows are
    # checked every BLOCK steps and propagation stops after the block holding a non-finite state
    while k < steps:
        s = by_m[seg[k - delay]] @ s
        k += 1
        S[k] = s
        if k - checked >= BLOCK or k == steps:
            if not np.isfinite(S[checked + 1:k + 1]).all():
                break
            checked = k
    return S[:min(k + 1, steps)], FusedLayout(offs=offs, w_offs=w_offs, x0_off=x0_off)


def segment_of_steps(sched, steps: int) -> np.ndarray:
    """Index into sched.segments (a SwitchSchedule) of the graph active at each step
    0 .. steps - 1: SwitchSchedule.segment_index, vectorised."""
    k = np.arange(steps)
    if sched.kind != "periodic":             # drawn, traced or live: the segments up to `steps`
        sched.segment_index(steps - 1)       # extends a drawn signal that far
        starts = np.array([s.start for s in sched.segments], dtype=np.int64)
        return np.searchsorted(starts, k, side="right") - 1
    per = np.repeat(np.arange(len(sched.segments)), [s.steps for s in sched.segments])
    if sched.repeat:
        return per[k % sched.period_steps]
    return np.where(k < sched.period_steps, per[np.minimum(k, sched.period_steps - 1)], len(sched.segments) - 1)


def simulate_fused(fd: FleetDesign, steps: int | None = None) -> dict:
    """Returns {"t", "e": {id: (steps, pe)}} of the fixed-step system."""
    sc = fd.scenario
    S, lay = fused_states(fd, steps)
    ids = sc.agent_ids
    n0 = fd.leader.A0d.shape[0]
    out = {"t": np.arange(len(S)) * sc.dt, "e": {}}
    X0 = S[:, lay.x0_off:lay.x0_off + n0]
    for i, aid in enumerate(ids):
        b = fd.agents[aid]
        x = S[:, lay.offs[i]:lay.offs[i] + b.n]
        out["e"][aid] = tracking_error_rows(b.Ds, b.Dw, b.D0, x, S[:, lay.w_offs[i]:lay.w_offs[i] + b.q], X0)
    return out


# ------------------------------------------------------------------ continuous design
def continuous_system(fd: FleetDesign):
    """Generators G_g of s' = G_g s with s = [x_1, z_1, ..., w_1, ..., x0] for each graph."""
    sc = fd.scenario
    ids = sc.agent_ids
    cos = [fd.continuous[i] for i in ids]
    plants = [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents]
    sizes = [a.n + co.Ac.shape[0] for a, co in zip(sc.agents, cos)]
    N0 = sum(sizes)
    qs = [a.q for a in sc.agents]
    n0 = sc.leader.A.shape[0]
    N = N0 + sum(qs) + n0
    offs = np.cumsum([0] + sizes)
    w_offs = N0 + np.cumsum([0] + qs)
    x0_off = N0 + sum(qs)
    gens = {}
    for g, spec in sc.graphs.items():
        G = np.zeros((N, N))
        G[:N0, :N0] = continuous_generator(cos, plants, spec.adjacency)
        for i, (a, co) in enumerate(zip(sc.agents, cos)):
            zs = slice(offs[i] + a.n, offs[i + 1])
            ws = slice(w_offs[i], w_offs[i] + a.q)
            G[ws, ws] = a.S
            G[zs, ws] += co.Ks @ a.Cw
            a0 = spec.adjacency[i + 1, 0]
            if a0 > 0:
                G[zs, x0_off:x0_off + n0] -= a0 * co.Kz @ sc.leader.C
        G[x0_off:, x0_off:] = sc.leader.A
        gens[g] = G
    s0 = np.zeros(N)
    for i, a in enumerate(sc.agents):
        s0[offs[i]:offs[i] + a.n] = a.x_init
        s0[w_offs[i]:w_offs[i] + a.q] = a.w_init
    s0[x0_off:] = sc.leader.x_init
    return gens, s0, (offs, w_offs, x0_off)


def errors_from_states(fd: FleetDesign, S: np.ndarray, layout) -> dict:
    offs, w_offs, x0_off = layout
    sc = fd.scenario
    X0 = S[:, x0_off:]
    out = {}
    for i, a in enumerate(sc.agents):
        e = tracking_error_rows(a.Ds, a.Dw, sc.leader.D, S[:, offs[i]:offs[i] + a.n],
                                S[:, w_offs[i]:w_offs[i] + a.q], X0)
        out[a.id] = e
    return out


def switching_intervals(fd: FleetDesign, T: float):
    """[(t0, t1, graph)] covering [0, T]: a periodic sequence in its own seconds, the other
    kinds from the schedule's intervals on the dt grid."""
    sw = fd.scenario.switching
    if sw.kind == "periodic":
        return _periodic_intervals(sw, T)
    dt = fd.scenario.dt
    steps = int(np.ceil(T / dt - 1e-9))
    out, k = [], 0
    for g, n in fd.schedule.intervals(steps):
        out.append((k * dt, min((k + n) * dt, T), g))
        k += n
    return out


def _periodic_intervals(sw, T: float):
    out, t = [], 0.0
    while t < T - 1e-12:
        for g, d in sw.sequence:
            t1 = min(t + d, T)
            out.append((t, t1, g))
            t = t1
            if t >= T - 1e-12:
                break
        if not sw.repeat and t < T - 1e-12:
            out.append((t, T, sw.sequence[-1][0]))
            t = T
    return out


def continuous_reference(fd: FleetDesign, T: float, h: float) -> dict:
    """Exact propagation (expm) of the continuous closed loop, sampled every h seconds;
    switching instants must be multiples of h."""
    gens, s, layout = continuous_system(fd)
    steps = int(round(T / h))
    # one product per sample: block powers of this strongly non-normal high-gain map raise
    # the round-off floor of Example 1 from 2e-9 to 5e-7 (measured), so no blocking here
    props = {g: sla.expm(G * h) for g, G in gens.items()}
    S = np.zeros((steps + 1, s.size))
    S[0] = s
    k = 0
    for t0, t1, g in switching_intervals(fd, T):
        Ph = props[g]
        for _ in range(int(round((t1 - t0) / h))):
            s = Ph @ s
            k += 1
            S[k] = s
    t = np.arange(steps + 1) * h
    return {"t": t, "e": errors_from_states(fd, S, layout), "S": S}


def continuous_ode(fd: FleetDesign, T: float, t_eval: np.ndarray, method: str = "Radau", rtol: float = 1e-10,
                   atol: float = 1e-12) -> dict:
    """The same continuous closed loop integrated by scipy.integrate.solve_ivp, restarted
    at every switching instant."""
    from scipy.integrate import solve_ivp
    gens, s, layout = continuous_system(fd)
    S = np.zeros((t_eval.size, s.size))
    for t0, t1, g in switching_intervals(fd, T):
        G = gens[g]
        # the grid points in [t0, t1), then t1 itself: the state there starts the next
        # interval, whether or not a grid point falls on it (or in the interval at all)
        sel = np.flatnonzero((t_eval >= t0 - 1e-12) & (t_eval < t1 - 1e-12))
        sol = solve_ivp(lambda t, y: G @ y, (t0, t1), s, method=method, rtol=rtol, atol=atol,
                        t_eval=np.append(t_eval[sel], t1), jac=lambda t, y: G)
        if not sol.success:
            raise RuntimeError(sol.message)
        S[sel] = sol.y[:, :-1].T
        s = sol.y[:, -1]
    S[t_eval >= T - 1e-12] = s
    return {"t": t_eval, "e": errors_from_states(fd, S, layout)}
