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

Block structure. Agent i's rows of M involve agent j only when j is an in-neighbour of i.
Order the agents by the strongly connected components of the union (over the graphs of
the signal) of the follower-to-follower edges, condensed in topological order: every M_g
is then block lower triangular with one diagonal block per component, so is every product
of them, and the spectrum of a product is the union of the spectra of the products of the
diagonal blocks. A diagonal block is the component's own closed loop, with every edge from
outside it (leader included) an input: `block_adjacency` folds those weights into the
leader column, which keeps each agent's in-degree (its own term d Gd) and drops the input.
A 200-agent chain/star fleet is 200 blocks of one agent each, and agents of one plant type
with one in-degree pattern have the same block: each distinct block is computed once.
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
    adjacency is the (n+1)x(n+1) leader-follower matrix, rows/cols in bundle order after 0.
    Dense: the blocks of `step_blocks` added in their order (coordinator/analysis/sparse_step.py
    assembles the same blocks as a sparse matrix)."""
    N = step_dim(bundles, delay, leader)
    M = np.zeros((N, N))
    for r, c, blk in step_blocks(bundles, adjacency, delay, leader):
        M[r:r + blk.shape[0], c:c + blk.shape[1]] += blk
    return M


def step_dim(bundles: list[AgentBundle], delay: int, leader=None) -> int:
    """The dimension of `step_matrix`."""
    _, _, N0 = _layout(bundles, delay)
    if leader is None:
        return N0
    return exo_layout(bundles, delay, leader.A0d.shape[0], leader.C0.shape[0])[3]


def step_blocks(bundles: list[AgentBundle], adjacency: np.ndarray, delay: int, leader=None):
    """The blocks (first row, first column, block) of `step_matrix`, each added at its
    place in this order (the one definition of the executed network's step map). Each
    agent's neighbours are read from the nonzeros of its adjacency row: time and the
    number of blocks linear in agents + edges."""
    offs, hist, N0 = _layout(bundles, delay)
    if leader is not None:
        n0, p2 = leader.A0d.shape[0], leader.C0.shape[0]
        w_offs, x0_off, h0, N = exo_layout(bundles, delay, n0, p2)
    A = np.asarray(adjacency)
    for i, b in enumerate(bundles):
        row = A[i + 1]
        d = float(np.sum(row))
        nbrs = np.flatnonzero(row[1:] > 0)
        mode = b.mode_of(d)
        xo, zo = offs[i], offs[i] + b.n
        Phi, Gam, Gs, Gd = b.Phi[mode], b.Gamma[mode], b.Gs[mode], b.network_gain(d)
        yield xo, xo, b.Ad
        yield xo, zo, b.Bd @ b.Ku
        yield zo, zo, Phi + Gam @ b.Ku
        yield zo, xo, Gs @ b.Cs
        # own and residual rows as linear maps of [x_i, z_i]
        own_x = b.Cd
        own_z = -b.Hd if b.own_ref == "residual" else np.zeros_like(b.Hd)
        if delay:
            ho = hist[i]
            yield ho, xo, own_x
            yield ho, zo, own_z
            yield ho + b.p2, xo, b.Cd
            yield ho + b.p2, zo, -b.Hd
            yield zo, ho, d * Gd
            for j in nbrs:
                yield zo, hist[j] + bundles[j].p2, -(row[j + 1] * Gd)
        else:
            yield zo, xo, d * Gd @ own_x
            yield zo, zo, d * Gd @ own_z
            for j in nbrs:
                bj = bundles[j]
                yield zo, offs[j], -(row[j + 1] * Gd @ bj.Cd)
                yield zo, offs[j] + bj.n, row[j + 1] * Gd @ bj.Hd
        if leader is not None:
            yield w_offs[i], w_offs[i], b.Sd
            yield zo, w_offs[i], Gs @ b.Cw
            if row[0] > 0:          # the leader's r_0 = y_d0 = C0 x0 enters nu with weight -a_i0
                if delay:
                    yield zo, h0, -(row[0] * Gd)
                else:
                    yield zo, x0_off, -(row[0] * Gd @ leader.C0)
    if leader is not None:
        yield x0_off, x0_off, leader.A0d
        if delay:
            yield h0, x0_off, leader.C0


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


# ------------------------------------------------------------------ block structure
def components(adjacencies, n: int) -> list[list[int]]:
    """Strongly connected components (agent indices 0..n-1, bundle order) of the union of
    the follower-to-follower edges of `adjacencies` ((n+1)x(n+1), node 0 the leader)."""
    from scipy.sparse.csgraph import connected_components
    U = np.zeros((n, n), dtype=bool)
    for A in adjacencies:
        U |= np.asarray(A)[1:, 1:] > 0
    k, lab = connected_components(U, directed=True, connection="strong")
    return [list(np.flatnonzero(lab == c)) for c in range(k)]


def block_adjacency(adjacency: np.ndarray, members: list[int]) -> np.ndarray:
    """(m+1)x(m+1) adjacency of a component: its internal edges, and every edge from
    outside it (leader or other agents) folded into the leader column (an input)."""
    A = np.asarray(adjacency)
    idx = [j + 1 for j in members]
    sub = np.zeros((len(members) + 1, len(members) + 1))
    sub[1:, 1:] = A[np.ix_(idx, idx)]
    sub[1:, 0] = A[idx].sum(axis=1) - sub[1:, 1:].sum(axis=1)
    return sub


class BlockFamily:
    """The step maps of one diagonal block under each graph: maps[key] (key: the graph)."""

    def __init__(self, members: list[int], maps: dict):
        self.members = members
        self.maps = maps
        self.size = next(iter(maps.values())).shape[0] if maps else 0

    def signature(self) -> bytes:
        return b"".join(k.encode() + v.tobytes() for k, v in sorted(self.maps.items()))


def block_families(named_adjacencies: dict, n: int, build) -> list[BlockFamily]:
    """One BlockFamily per distinct diagonal block: build(members, sub_adjacency) -> map.
    Blocks equal in every graph (same plant type, same in-degree pattern) are kept once."""
    comps = components(named_adjacencies.values(), n)
    seen, out = set(), []
    for members in comps:
        fam = BlockFamily(members, {g: build(members, block_adjacency(A, members))
                                    for g, A in named_adjacencies.items()})
        sig = fam.signature()
        if sig not in seen:
            seen.add(sig)
            out.append(fam)
    return out


def discrete_families(bundles: list[AgentBundle], named_adjacencies: dict, delay: int) -> list[BlockFamily]:
    """Diagonal blocks of the executed fixed-step maps `step_matrix` (the bundles' maps)."""
    return block_families(named_adjacencies, len(bundles),
                          lambda mem, sub: step_matrix([bundles[i] for i in mem], sub, delay))


def continuous_families(cos, plants, named_adjacencies: dict, dt: float) -> list[BlockFamily]:
    """Diagonal blocks of the continuous design sampled at dt: expm(G_g dt) (exact)."""
    return block_families(named_adjacencies, len(cos),
                          lambda mem, sub: sla.expm(continuous_generator([cos[i] for i in mem],
                                                                         [plants[i] for i in mem], sub) * dt))


def log_rho_product(maps: dict, segments: list[tuple[str, int]], cache: dict | None = None) -> float:
    """ln rho(M_{g_last}^{k_last} ... M_{g_1}^{k_1}) of one block, with repeated squaring per
    interval and normalisation (no overflow); powers cached by (graph, k)."""
    cache = {} if cache is None else cache
    Mono, log_scale = None, 0.0
    for g, k in segments:
        if (g, k) not in cache:
            cache[(g, k)] = _scaled_power(maps[g], k)
        Mk, lk = cache[(g, k)]
        Mono = Mk if Mono is None else Mk @ Mono
        Mono, l2 = _normalise(Mono)
        log_scale += lk + l2
    r = _rho(Mono)
    return float(np.log(r) + log_scale) if r > 0 else -np.inf


def _named(segments):
    """[(adjacency, steps)] -> ({key: adjacency}, [(key, steps)]). The key is a digest of
    the adjacency (equal adjacencies, one key; a collision gets a suffix): short, since
    every diagonal block's signature names its graphs (a key of the whole (N+1)^2 matrix,
    8 MB at 1,000 agents, repeated per block made the certificate O(N^3))."""
    import hashlib
    named, seq = {}, []
    for adj, steps in segments:
        A = np.asarray(adj, dtype=float)
        key = hashlib.sha256(A.tobytes()).hexdigest()
        while key in named and not np.array_equal(named[key], A):
            key += "+"
        named.setdefault(key, A)
        seq.append((key, steps))
    return named, seq


def _block_certificate(fams: list[BlockFamily], seq, period: float, named: dict) -> Certificate:
    log_rho = max(log_rho_product(f.maps, seq) for f in fams)
    per_graph = {}
    for key in dict.fromkeys(k for k, _ in seq):
        per_graph[named[key].tobytes()] = max(_rho(f.maps[key]) for f in fams)
    return _certificate_log(log_rho, period, per_graph)


def discrete_monodromy(bundles: list[AgentBundle], segments: list[tuple[np.ndarray, int]], dt: float,
                       delay: int) -> Certificate:
    """segments: (adjacency, steps) in order over one period. Exact: rho of the monodromy
    is the largest rho of its diagonal blocks' monodromies (module docstring)."""
    named, seq = _named(segments)
    fams = discrete_families(bundles, named, delay)
    return _block_certificate(fams, seq, dt * sum(s for _, s in segments), named)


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
    return _certificate_log(log_rho, period, per_graph)


def _certificate_log(log_rho: float, period: float, per_graph: dict) -> Certificate:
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
    """The continuous design's monodromy over one period of (adjacency, seconds), exact
    (expm per interval, split where the interval is unstable), block by block."""
    named, seq = _named(segments)
    comps = components(named.values(), len(cos))
    log_rho, per_graph, seen = -np.inf, {}, {}
    for members in comps:
        gens = {key: continuous_generator([cos[i] for i in members], [plants[i] for i in members],
                                          block_adjacency(A, members)) for key, A in named.items()}
        sig = b"".join(k.encode() + G.tobytes() for k, G in sorted(gens.items()))
        if sig in seen:
            continue
        seen[sig] = True
        Mono, log_scale = None, 0.0
        for key, T in seq:
            G = gens[key]
            pieces = max(1, int(np.ceil(T * max(1.0, np.max(np.abs(np.linalg.eigvals(G).real))) / 50.0)))
            step, lk = _normalise(sla.expm(G * (T / pieces)))
            Mk, lp = _scaled_power(step, pieces)
            Mono = Mk if Mono is None else Mk @ Mono
            log_scale += lp + pieces * lk
            Mono, l2 = _normalise(Mono)
            log_scale += l2
        r = _rho(Mono)
        log_rho = max(log_rho, float(np.log(r) + log_scale) if r > 0 else -np.inf)
        for key, G in gens.items():
            b = named[key].tobytes()
            per_graph[b] = max(per_graph.get(b, -np.inf), float(np.max(np.linalg.eigvals(G).real)))
    return _certificate_log(log_rho, sum(T for _, T in segments), per_graph)
