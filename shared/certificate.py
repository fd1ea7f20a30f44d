"""Convergence certificate: the monodromy of the closed loop over one switching period.

The whole network is linear and, for a periodic switching signal, periodic. Write its state
as s = [x_1, z_1, ..., x_n, z_n (, one step of history per agent when delay = 1)] with the
exosystems (w_i, x0) as inputs: s+ = M_sigma s + N_sigma exo. The exosystem part is
neutrally stable and known, so the fleet converges (e_i -> 0 for the exact design; to its
O(dt) steady state for emulation) iff the spectral radius rho of the monodromy
M_{g_last}^{k_last} ... M_{g_1}^{k_1} is below 1; ln(rho)/period is the decay rate of the
slowest mode. The matrices are built from the *bundles* - the maps the agents execute - so
the certificate speaks about the implemented system, not an idealisation of it.

`continuous_monodromy` does the same for the paper's continuous design (expm per interval).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .bundle import AgentBundle


def _layout(bundles: list[AgentBundle], delay: int):
    offs, o = [], 0
    for b in bundles:
        offs.append(o)
        o += b.n + b.nz
    hist = []
    for b in bundles:
        hist.append(o)
        o += 2 * b.p2 if delay else 0
    return offs, hist, o


def exo_layout(bundles: list[AgentBundle], delay: int, n0: int, p2: int):
    """Offsets of the exosystem states appended by `step_matrix(..., leader=...)`:
    w_i per agent, then x0, then (delay 1) the leader's r_0 of the previous step."""
    _, _, N = _layout(bundles, delay)
    w_offs, o = [], N
    for b in bundles:
        w_offs.append(o)
        o += b.q
    x0_off = o
    o += n0
    h0 = o
    o += p2 if delay else 0
    return w_offs, x0_off, h0, o


def step_matrix(bundles: list[AgentBundle], adjacency: np.ndarray, delay: int, leader=None) -> np.ndarray:
    """M with s[k+1] = M s[k] under one graph. Without `leader` the exosystems are dropped
    (they are inputs; the certificate needs only the rest); with the LeaderBundle they are
    appended as states (w_i, x0, leader history) and M propagates the whole network.
    adjacency is the (n+1)x(n+1) leader-follower matrix, rows/cols in bundle order after 0."""
    offs, hist, N0 = _layout(bundles, delay)
    if leader is not None:
        n0, p2 = leader.A0d.shape[0], leader.C0.shape[0]
        w_offs, x0_off, h0, N = exo_layout(bundles, delay, n0, p2)
    else:
        N = N0
    M = np.zeros((N, N))
    for i, b in enumerate(bundles):
        row = adjacency[i + 1]
        d = float(np.sum(row))
        mode = b.mode_of(d)
        xo, zo = offs[i], offs[i] + b.n
        xs, zs = slice(xo, xo + b.n), slice(zo, zo + b.nz)
        Phi, Gam, Gs, Gd = b.Phi[mode], b.Gamma[mode], b.Gs[mode], b.network_gain(d)
        M[xs, xs] += b.Ad
        M[xs, zs] += b.Bd @ b.Ku
        M[zs, zs] += Phi + Gam @ b.Ku
        M[zs, xs] += Gs @ b.Cs
        # own and residual rows as linear maps of [x_i, z_i]
        own_x = b.Cd
        own_z = -b.Hd if b.own_ref == "residual" else np.zeros_like(b.Hd)
        if delay:
            ho = hist[i]
            own_s, r_s = slice(ho, ho + b.p2), slice(ho + b.p2, ho + 2 * b.p2)
            M[own_s, xs] += own_x; M[own_s, zs] += own_z
            M[r_s, xs] += b.Cd; M[r_s, zs] += -b.Hd
            M[zs, own_s] += d * Gd
            for j, bj in enumerate(bundles):
                if row[j + 1] > 0:
                    hj = hist[j]
                    M[zs, hj + bj.p2: hj + 2 * bj.p2] -= row[j + 1] * Gd
        else:
            M[zs, xs] += d * Gd @ own_x
            M[zs, zs] += d * Gd @ own_z
            for j, bj in enumerate(bundles):
                if row[j + 1] > 0:
                    xj, zj = offs[j], offs[j] + bj.n
                    M[zs, xj:xj + bj.n] -= row[j + 1] * Gd @ bj.Cd
                    M[zs, zj:zj + bj.nz] += row[j + 1] * Gd @ bj.Hd
        if leader is not None:
            ws = slice(w_offs[i], w_offs[i] + b.q)
            M[ws, ws] = b.Sd
            M[zs, ws] += Gs @ b.Cw
            if row[0] > 0:          # the leader's r_0 = y_d0 = C0 x0 enters nu with weight -a_i0
                if delay:
                    M[zs, h0:h0 + leader.C0.shape[0]] -= row[0] * Gd
                else:
                    M[zs, x0_off:x0_off + n0] -= row[0] * Gd @ leader.C0
    if leader is not None:
        M[x0_off:x0_off + n0, x0_off:x0_off + n0] = leader.A0d
        if delay:
            M[h0:h0 + p2, x0_off:x0_off + n0] = leader.C0
    return M


@dataclass
class Certificate:
    rho: float
    period: float
    decay_rate: float        # ln(rho) / period, 1/s
    converges: bool
    per_graph_rho: dict

    def as_dict(self) -> dict:
        return {"rho": self.rho, "period": self.period, "decay_rate": self.decay_rate,
                "converges": self.converges, "per_graph_rho": self.per_graph_rho}


def _rho(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def discrete_monodromy(bundles: list[AgentBundle], segments: list[tuple[np.ndarray, int]], dt: float,
                       delay: int) -> Certificate:
    """segments: (adjacency, steps) in order over one period."""
    mats, per_graph = {}, {}
    Mono, log_scale = None, 0.0
    for adj, steps in segments:
        key = adj.tobytes()
        if key not in mats:
            mats[key] = step_matrix(bundles, adj, delay)
        Mk, lk = _scaled_power(mats[key], steps)
        Mono = Mk if Mono is None else Mk @ Mono
        log_scale += lk
        Mono, l2 = _normalise(Mono)
        log_scale += l2
        per_graph[key] = _rho(mats[key])
    period = dt * sum(s for _, s in segments)
    return _certificate(Mono, log_scale, period, per_graph)


def _normalise(M: np.ndarray) -> tuple[np.ndarray, float]:
    s = float(np.max(np.abs(M))) if M.size else 0.0
    if s == 0.0 or not np.isfinite(s):
        return M, 0.0
    return M / s, float(np.log(s))


def _scaled_power(M: np.ndarray, k: int) -> tuple[np.ndarray, float]:
    """M^k = exp(log_scale) * R by repeated squaring with normalisation (no overflow)."""
    R, lr = np.eye(M.shape[0]), 0.0
    B, lb = _normalise(M)
    while k:
        if k & 1:
            R, l2 = _normalise(B @ R)
            lr += lb + l2
        k >>= 1
        if k:
            B, l2 = _normalise(B @ B)
            lb = 2 * lb + l2
    return R, lr


def _certificate(Mono: np.ndarray, log_scale: float, period: float, per_graph: dict) -> Certificate:
    r = _rho(Mono)
    log_rho = (np.log(r) + log_scale) if r > 0 else -np.inf
    rho = float(np.exp(min(log_rho, 700.0)))
    rate = float(max(log_rho, -1e6) / period)
    # rho = 1 to rounding (a neutrally stable mode nobody corrects, e.g. a follower cut off
    # for good) is not convergence: demand a decay of at least 1e-9 per period
    return Certificate(rho=rho, period=period, decay_rate=rate, converges=bool(log_rho < -1e-9), per_graph_rho=per_graph)


def continuous_generator(cos, plants, adjacency: np.ndarray) -> np.ndarray:
    """s' = M s for the paper's continuous design, s = [x_1, z_1, ...]; cos are
    ContinuousObserver objects and plants the (A, B, Cs, Cd) of each agent."""
    sizes = [(A.shape[0], co.Ac.shape[0]) for co, (A, B, Cs, Cd) in zip(cos, plants)]
    offs = np.cumsum([0] + [n + nz for n, nz in sizes])
    M = np.zeros((offs[-1], offs[-1]))
    for i, (co, (A, B, Cs, Cd)) in enumerate(zip(cos, plants)):
        n, nz = sizes[i]
        xs, zs = slice(offs[i], offs[i] + n), slice(offs[i] + n, offs[i] + n + nz)
        row = adjacency[i + 1]
        d = float(np.sum(row))
        M[xs, xs] += A
        M[xs, zs] += B @ co.Ku
        M[zs, zs] += co.Ac + co.Bc @ co.Ku - co.Ks @ co.Hs - d * co.Kz @ co.Hd
        M[zs, xs] += co.Ks @ Cs + d * co.Kz @ Cd
        for j, coj in enumerate(cos):
            if row[j + 1] > 0:
                nj, _ = sizes[j]
                Cdj = plants[j][3]
                M[zs, offs[j]:offs[j] + nj] -= row[j + 1] * co.Kz @ Cdj
                M[zs, offs[j] + nj:offs[j + 1]] += row[j + 1] * co.Kz @ coj.Hd
    return M


def continuous_monodromy(cos, plants, segments: list[tuple[np.ndarray, float]]) -> Certificate:
    Mono, log_scale, per_graph = None, 0.0, {}
    for adj, T in segments:
        G = continuous_generator(cos, plants, adj)
        # expm over a long interval can overflow when the interval is unstable: split it
        pieces = max(1, int(np.ceil(T * max(1.0, np.max(np.abs(np.linalg.eigvals(G).real))) / 50.0)))
        step, lk = _normalise(sla.expm(G * (T / pieces)))
        Mk, lp = _scaled_power(step, pieces)
        Mono = Mk if Mono is None else Mk @ Mono
        log_scale += lp + pieces * lk
        Mono, l2 = _normalise(Mono)
        log_scale += l2
        per_graph[adj.tobytes()] = float(np.max(np.linalg.eigvals(G).real))
    period = sum(T for _, T in segments)
    return _certificate(Mono, log_scale, period, per_graph)
