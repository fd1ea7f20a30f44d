"""Certificates for a whole class of switching signals (shared.switching.SignalClass).

Three numbers per system (the executed fixed-step maps, or the continuous design sampled
exactly at dt), each computed on the diagonal blocks of shared.certificate (the growth
rate of a block-triangular product is the largest growth rate of its diagonal blocks):

- `worst_case_bound`: a certified upper bound on the growth rate (1/s) of *every* signal
  of the class. Method (multiple quadratic Lyapunov functions, evaluated exactly over a
  dwell): for each graph g a metric ||v||_g = ||L_g v||, P_g = L_g^T L_g solving the
  Lyapunov equation of M_g (scaled by its spectral radius when M_g is not stable). An
  interval of k steps of graph h after one of g multiplies the norm by at most
  c(g, h, k) = ||L_h M_h^k L_g^-1||_2 (computed, not bounded); the product over a signal
  in the metric of its first to its last graph is at most the product of these factors,
  and the metrics are equivalent norms, so the growth rate of the signal is at most
  sum ln c / sum k dt over its intervals. Its supremum over the class is the maximum
  cycle ratio of the graph (graphs, admissible (g, h, k)) - shared.cycle_ratio - with the
  empty-graph share constraint by Lagrange duality. Intervals longer than 2 kmin are
  covered by pieces of kmin .. 2 kmin - 1 steps (submultiplicativity), so an unbounded
  dwell costs kmin values of k. Up to floating-point rounding of the norms (a margin of
  1e-9 is added to every ln c) the bound is rigorous; how tight it is depends on the
  metrics and is measured against `worst_case_lower` (docs/design.md). Metrics: candidate
  Lyapunov functions (`candidate_metrics`) and, with cvxpy, one switching metric proposed by
  an SDP aimed at the worst member found (shared.lmi_metric, `lmi_bound`), evaluated like
  the others.
- `worst_case_lower`: the largest growth rate found among periodic members of the class
  (cycles of up to `max_len` intervals, dwells from a grid, each also made share-tight:
  its empty intervals stretched to the class's empty-share bound; the best few then
  refined at the sampling step by a local search over every interval's length, then
  stretched while the rate grows), exact
  (the monodromy's spectral radius). Above 0: the class has a diverging member, returned as the
  counterexample; the true worst rate lies in [lower, bound].
- `sampled_exponent`: the top Lyapunov exponent of random members (random and markov
  kinds), one per seed, with a 95 % Student-t interval over the seeds.
"""
from __future__ import annotations

import itertools
import math

import numpy as np
import scipy.linalg as sla

from .certificate import BlockFamily, _normalise, _rho, _scaled_power, log_rho_product
from .cycle_ratio import max_cycle_ratio_constrained
from .switching import SignalClass

MARGIN = 1e-9           # added to every ln c: rounding of the computed norms


def _lyapunov(M: np.ndarray) -> np.ndarray:
    """P solving (M/g)^T P (M/g) - P = -I, g = 1 when M is stable, else slightly above
    rho(M); the residual of the solve is checked."""
    n = M.shape[0]
    r = _rho(M)
    g = 1.0 if r < 1 - 1e-6 else r * (1 + 1e-3) + 1e-9
    A = M / g
    P = sla.solve_discrete_lyapunov(A.T, np.eye(n))
    P = 0.5 * (P + P.T)
    res = np.linalg.norm(A.T @ P @ A - P + np.eye(n)) / max(1.0, np.linalg.norm(P))
    if not res < 1e-6:
        raise FloatingPointError(f"Lyapunov solve residual {res:.2e} for a block step map")
    return P / np.max(np.linalg.eigvalsh(P))


def _factor(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L, L^-1) with P = L^T L."""
    L = np.linalg.cholesky(0.5 * (P + P.T)).T
    return L, sla.solve_triangular(L, np.eye(P.shape[0]))


def candidate_metrics(maps: list[np.ndarray], kmin: int, connected: list[bool]) -> dict:
    """Families of metrics (one P per graph) to evaluate; each gives a valid bound, the
    smallest is kept. "per-graph": the Lyapunov function of each step map; "dwell": of
    each map over kmin steps; "common" and "common-dwell": one metric for every graph, the
    sum of the connected graphs' (transitions cost nothing, each graph must contract)."""
    per = [_lyapunov(M) for M in maps]
    dw = []
    for M in maps:
        R, lr = _scaled_power(M, kmin)
        dw.append(_lyapunov(R * np.exp(min(lr, 700.0))))
    conn = [i for i, c in enumerate(connected) if c] or list(range(len(maps)))
    common = sum(per[i] for i in conn)
    common_dw = sum(dw[i] for i in conn)
    return {"per-graph": per, "dwell": dw, "common": [common] * len(maps), "common-dwell": [common_dw] * len(maps)}


def _power_norms(M: np.ndarray, ks: np.ndarray, L_to: np.ndarray, Linv_from: np.ndarray) -> np.ndarray:
    """ln ||L_to M^k Linv_f||_2 for every k in ks (consecutive) and every f (Linv_from
    stacked (F, n, n)): shape (F, K)."""
    out = np.empty((Linv_from.shape[0], len(ks)))
    R, lr = _scaled_power(M, int(ks[0]))
    B, lb = _normalise(M)
    for c, k in enumerate(ks):
        if c:
            R, l2 = _normalise(B @ R)
            lr += lb + l2
        sv = np.linalg.svd((L_to @ R) @ Linv_from, compute_uv=False)
        out[:, c] = np.log(sv[:, 0]) + lr
    return out


def interval_edges(maps: list[np.ndarray], Ps: list[np.ndarray], cls: SignalClass):
    """(W, T, E) of the cycle-ratio graph with one interval per edge: W[a][b][c] = ln c(a, b,
    k_c) + MARGIN, T its duration, E its empty-graph time. Independent of the share bound."""
    facs = [_factor(P) for P in Ps]
    ks, cont = cls.dwell_choices()
    n = len(maps)
    W = [[None] * n for _ in range(n)]
    T = [[None] * n for _ in range(n)]
    E = [[None] * n for _ in range(n)]
    t = ks * cls.dt
    for b in range(n):
        srcs = [a for a in range(n) if cls.edge_allowed(a, b, cont)]
        if not srcs:
            continue
        logs = _power_norms(maps[b], ks, facs[b][0], np.stack([facs[a][1] for a in srcs]))
        for row, a in enumerate(srcs):
            W[a][b] = logs[row] + MARGIN
            T[a][b] = t
            E[a][b] = t if cls.empty[b] else np.zeros_like(t)
    return W, T, E


def bound_with_metrics(maps: list[np.ndarray], Ps: list[np.ndarray], cls: SignalClass, m: int = 1) -> float | None:
    """The growth-rate bound of the module docstring for one family of metrics, with
    words of m intervals as edges (m > 1: the metric is changed once per m intervals, the
    product inside a word is exact; the bound tightens as m grows)."""
    if m == 1:
        W, T, E = interval_edges(maps, Ps, cls)
        return max_cycle_ratio_constrained(W, T, E, cls.max_empty_share)[0]
    facs = [_factor(P) for P in Ps]
    ks, cont = cls.dwell_choices()
    n = len(maps)
    W = [[None] * n for _ in range(n)]
    T = [[None] * n for _ in range(n)]
    E = [[None] * n for _ in range(n)]
    # words: every admissible sequence of m (graph, k); products built by extending words
    powers = {}
    for g in range(n):
        R, lr = _scaled_power(maps[g], int(ks[0]))
        B, lb = _normalise(maps[g])
        for c, k in enumerate(ks):
            if c:
                R, l2 = _normalise(B @ R)
                lr += lb + l2
            powers[(g, int(k))] = (R, lr)
    acc = {(a, b): ([], [], []) for a in range(n) for b in range(n)}
    for a in range(n):
        # words starting after graph a: (last graph, product, log scale, time, empty time)
        words = [(a, None, 0.0, 0.0, 0.0)]
        for _ in range(m):
            nxt = []
            for last, Pr, ls, tt, ee in words:
                for b in range(n):
                    if not cls.edge_allowed(last, b, cont):
                        continue
                    for k in ks:
                        R, lr = powers[(b, int(k))]
                        X, l2 = _normalise(R if Pr is None else R @ Pr)
                        nxt.append((b, X, ls + lr + l2, tt + k * cls.dt, ee + (k * cls.dt if cls.empty[b] else 0.0)))
            words = nxt
        for last, Pr, ls, tt, ee in words:
            w = np.log(np.linalg.norm(facs[last][0] @ Pr @ facs[a][1], 2)) + ls + MARGIN
            acc[(a, last)][0].append(w)
            acc[(a, last)][1].append(tt)
            acc[(a, last)][2].append(ee)
    for (a, b), (ws, ts, es) in acc.items():
        if ws:
            W[a][b], T[a][b], E[a][b] = np.array(ws), np.array(ts), np.array(es)
    return max_cycle_ratio_constrained(W, T, E, cls.max_empty_share)[0]


def lift_order(cls: SignalClass, budget: int = 20000) -> int:
    """The largest number of intervals per word with at most `budget` words in all."""
    ks, _ = cls.dwell_choices()
    per = len(cls.graphs) * len(ks)
    m = 1
    while len(cls.graphs) * per ** (m + 1) <= budget and m < 6:
        m += 1
    return m


LMI_STEPS = (0.005, 0.02, 0.08)     # 1/s above the target rate: the SDP's tries (each 1-50 s of CPU)


def lmi_bound(maps: list[np.ndarray], cls: SignalClass, target: float, best: float | None):
    """(bound, rate tried, metrics) from the SDP's common switching metric (shared.lmi_metric), tried
    at target + LMI_STEPS and at target / 2 (a negative target: convergence at least) in turn,
    the target raised to the long-dwell rate for an unbounded dwell, until one is feasible; the bound is evaluated like every
    other metric's, so it is valid whatever the solver's accuracy; when no try
    is feasible or none could beat `best`: (None, None, None)."""
    from .lmi_metric import common_metric, share_multiplier
    lim, mu = share_multiplier(maps, cls)
    if cls.kmax is None:
        # members with ever longer intervals approach the long-dwell rate (docs/design.md):
        # aim no lower than it, whatever the search found (only where the SDP aims, not a bound)
        target = max(target, lim)
    tries = [target + step for step in LMI_STEPS] + ([target / 2] if target < 0 else [])
    for r in sorted(tries):
        if best is not None and r >= best:
            break
        P = common_metric(maps, cls, r, mu)
        if P is None:
            continue
        try:
            b = bound_with_metrics(maps, [P] * len(maps), cls)
        except (np.linalg.LinAlgError, FloatingPointError):
            continue
        return b, r, [P] * len(maps)
    return None, None, None


def worst_case_bound(fam: BlockFamily, cls: SignalClass, budget: int = 20000, target: float | None = None) -> dict:
    """Certified upper bound on the growth rate of one block over the class (module
    docstring): the smallest over the candidate metric families, then the best family
    again with words of as many intervals as `budget` words allow. Given `target` (the
    worst member's rate found) and cvxpy, also the SDP's common switching metric
    (`lmi_bound`), for blocks of at most lmi_metric.MAX_STATES states."""
    from . import lmi_metric
    maps = [fam.maps[g] for g in cls.graphs]
    best, how, best_Ps = None, None, None
    for name, Ps in candidate_metrics(maps, cls.kmin, [not e for e in cls.empty]).items():
        try:
            r = bound_with_metrics(maps, Ps, cls)
        except (np.linalg.LinAlgError, FloatingPointError):
            continue                      # a metric that cannot be factored: the others still bound
        if r is not None and (best is None or r < best):
            best, how, best_Ps = r, name, Ps
    if target is not None and np.isfinite(target) and lmi_metric.available() \
            and maps[0].shape[0] <= lmi_metric.MAX_STATES:
        b, _, Ps = lmi_bound(maps, cls, target, best)
        if b is not None and (best is None or b < best):
            best, how, best_Ps = b, "lmi", Ps
    m = lift_order(cls, budget)
    if m > 1 and best_Ps is not None:
        r = bound_with_metrics(maps, best_Ps, cls, m)
        if r is not None and r < best:
            best = r
    else:
        m = 1
    return {"rate_bound": best, "metric": how, "words_of": m}


def _dwell_grid(cls: SignalClass, count: int = 4) -> list[int]:
    if cls.kmax is None:
        return sorted({cls.kmin * m for m in (1, 2, 4, 8)[:count]})
    return sorted({int(round(x)) for x in np.linspace(cls.kmin, cls.kmax, count)})


def periodic_members(cls: SignalClass, max_len: int = 3, dwells: list[int] | None = None):
    """Admissible periodic signals: cycles (g_1, k_1) .. (g_L, k_L), L <= max_len, each
    transition (cyclically) allowed, empty share of the cycle within the class's bound."""
    dw = _dwell_grid(cls) if dwells is None else dwells
    n = len(cls.graphs)
    share = cls.max_empty_share
    for L in range(1, max_len + 1):
        for gs in itertools.product(range(n), repeat=L):
            if gs[0] != min(gs):              # rotations of one cycle: start at its smallest graph
                continue
            if not all(cls.transitions[gs[i]][gs[(i + 1) % L]] for i in range(L)):
                continue
            for kk in itertools.product(dw, repeat=L):
                tot = sum(kk)
                emp = sum(k for g, k in zip(gs, kk) if cls.empty[g])
                if share is not None and emp > share * tot + 1e-12:
                    continue
                yield [(cls.graphs[g], k) for g, k in zip(gs, kk)]


def _admissible(cls: SignalClass, sig: list[tuple[int, int]]) -> bool:
    """Dwell bounds and the empty share of a cycle [(graph index, steps)] (transitions are
    unchanged by the moves of `refine_member`)."""
    if any(k < cls.kmin or (cls.kmax is not None and k > cls.kmax) for _, k in sig):
        return False
    if cls.max_empty_share is None:
        return True
    emp = sum(k for g, k in sig if cls.empty[g])
    return emp <= cls.max_empty_share * sum(k for _, k in sig) + 1e-12


def _share_tight(cls: SignalClass, sig: list[tuple[int, int]]) -> list[tuple[int, int]] | None:
    """The cycle with its empty intervals stretched together (in proportion) until the empty
    share is the class's bound, to the step: None without a bound or without empty time."""
    s = cls.max_empty_share
    emp = sum(k for g, k in sig if cls.empty[g])
    if s is None or emp == 0 or s >= 1:
        return None
    con = sum(k for g, k in sig if not cls.empty[g])
    target = int(math.floor(s * con / (1 - s) + 1e-9))      # emp <= s (emp + con)
    if target < emp:
        return None
    out, left = [], target
    idx = [i for i, (g, _) in enumerate(sig) if cls.empty[g]]
    for j, (g, k) in enumerate(sig):
        if cls.empty[g]:
            kk = left if j == idx[-1] else int(round(k * target / emp))
            kk = min(kk, left)
            left -= kk
            k = kk
        out.append((g, k))
    if cls.kmax is not None:
        out = [(g, min(k, cls.kmax)) for g, k in out]
    return out if _admissible(cls, out) else None


def refine_member(rate_of, cls: SignalClass, sig: list[tuple[int, int]], budget: int = 400):
    """Local search at the sampling step from one periodic member: every interval's length
    moved by +-1, 2, 4, ... steps (up to kmin, or 64 steps), and the empty intervals made
    share-tight, as long as the exact rate grows; `budget` rates at most. Returns
    (rate, member)."""
    best, arg, used = rate_of(sig), list(sig), 1
    steps = [d for d in (1, 2, 4, 8, 16, 32, 64) if d <= max(cls.kmin, 1)] or [1]
    improved = True
    while improved and used < budget:
        improved = False
        cands = []
        tight = _share_tight(cls, arg)
        if tight is not None and tight != arg:
            cands.append(tight)
        for i in range(len(arg)):
            for d in steps[::-1]:
                for sgn in (1, -1):
                    c = list(arg)
                    c[i] = (c[i][0], c[i][1] + sgn * d)
                    if _admissible(cls, c):
                        cands.append(c)
                        t = _share_tight(cls, c)
                        if t is not None and t != c:
                            cands.append(t)
        for c in cands:
            if used >= budget:
                break
            r = rate_of(c)
            used += 1
            if r > best + 1e-12:
                best, arg, improved = r, c, True
    return best, arg


STRETCH = 256          # the longest stretch of a member's intervals tried (factor)


def stretch_member(rate_of, cls: SignalClass, sig: list[tuple[int, int]], most: int = STRETCH):
    """Every interval of a member stretched by 2, 4, ... (at most `most`, within kmax), the
    fastest-growing kept: the share is unchanged. Where the slowest connected mode is
    defective (a plant pole and an observer pole on the same rate) the worst rate of a class
    of long dwells is a limit of ever longer members, which the grid alone stops short of
    (Example 1, dwell >= 10 s, share <= 0.3: -0.804 /s on the grid, -0.70 /s in the limit).
    Returns (rate, member)."""
    best, arg = rate_of(sig), list(sig)
    f, last = 2, list(sig)
    while f <= most:
        c = [(g, k * f if cls.kmax is None else min(k * f, cls.kmax)) for g, k in sig]
        if c == last or not _admissible(cls, c):
            break
        last = c
        r = rate_of(c)           # every factor: a member's rate can sit on a floor (the plant's
        if r > best + 1e-12:     # own modes) for a few doublings before the limit lifts it
            best, arg = r, c
        f *= 2
    return best, arg


def worst_case_lower(fams: list[BlockFamily], cls: SignalClass, max_len: int = 3,
                     dwells: list[int] | None = None, refine: int = 3, budget: int = 400) -> dict:
    """The worst periodic member found: {"rate", "signal": [(graph, steps)]}. Exact rates.
    The members of `periodic_members` (a dwell grid), each made share-tight too; then the
    `refine` best of them refined at the sampling step (`refine_member`, `budget` rates each)
    and stretched (`stretch_member`). Every rate is exact (the monodromy of the member), so
    the result is a member's true rate."""
    caches = [dict() for _ in fams]
    index = {g: i for i, g in enumerate(cls.graphs)}

    def rate_of(sig_idx):
        sig = [(cls.graphs[g], k) for g, k in sig_idx]
        period = sum(k for _, k in sig) * cls.dt
        return max(log_rho_product(f.maps, sig, c) for f, c in zip(fams, caches)) / period

    found = {}
    for sig in periodic_members(cls, max_len, dwells):
        si = [(index[g], k) for g, k in sig]
        for c in (si, _share_tight(cls, si)):
            if c is not None and tuple(c) not in found:
                found[tuple(c)] = rate_of(c)
    if not found:
        return {"rate": None, "signal": None}
    top = sorted(found, key=found.get, reverse=True)[:max(refine, 1)]
    best, arg = found[top[0]], list(top[0])
    for start in top[:refine]:
        r, c = refine_member(rate_of, cls, list(start), budget)
        if r > best:
            best, arg = r, c
        r, c = stretch_member(rate_of, cls, c)
        if r > best:
            best, arg = r, c
    # the best member with empty time too: its long-dwell limit may be the class's worst even
    # when connected-only members lead at the grid's dwells
    with_empty = [c for c in sorted(found, key=found.get, reverse=True) if any(cls.empty[g] for g, _ in c)]
    if with_empty:
        r, c = stretch_member(rate_of, cls, list(with_empty[0]))
        if r > best:
            best, arg = r, c
    return {"rate": float(best), "signal": [(cls.graphs[g], k) for g, k in arg]}


def sampled_exponent(fams: list[BlockFamily], signals: list[list[tuple[str, int]]], dt: float) -> dict:
    """Top Lyapunov exponent of each signal (intervals (graph, steps) covering 2T), from
    the growth of the product's norm between T and 2T: (ln||Pi_2T|| - ln||Pi_T||) / T
    cancels the transient constant of ln||Pi_t|| ~ ln C + lambda t. Mean and 95 % t interval."""
    rates = []
    caches = [dict() for _ in fams]
    for sig in signals:
        total = sum(k for _, k in sig)
        half = total // 2
        worst = -np.inf
        for f, cache in zip(fams, caches):
            R, lr, done, at_half = None, 0.0, 0, None
            for g, k in sig:
                # split an interval at the half point
                parts = [(g, k)] if not (done < half < done + k) else [(g, half - done), (g, done + k - half)]
                for gg, kk in parts:
                    if (gg, kk) not in cache:
                        cache[(gg, kk)] = _scaled_power(f.maps[gg], kk)
                    Mk, lk = cache[(gg, kk)]
                    R = Mk if R is None else Mk @ R
                    R, l2 = _normalise(R)
                    lr += lk + l2
                    done += kk
                    if done == half:
                        at_half = np.log(np.linalg.norm(R, 2)) + lr
            end = np.log(np.linalg.norm(R, 2)) + lr
            worst = max(worst, (end - at_half) / ((total - half) * dt))
        rates.append(float(worst))
    n = len(rates)
    mean = float(np.mean(rates))
    if n > 1:
        from scipy.stats import t as student
        half_w = float(student.ppf(0.975, n - 1) * np.std(rates, ddof=1) / math.sqrt(n))
    else:
        half_w = float("inf")
    return {"rate_mean": mean, "rate_ci": [mean - half_w, mean + half_w], "n": n, "rates": rates}


RESOLVE_REL = 1e-10    # relative rounding of a monodromy assumed by `growth_resolved` (1e6 unit roundoffs)


def growth_resolved(fams: list[BlockFamily], signal: list[tuple[str, int]]) -> dict:
    """Is the growth of one periodic member (intervals (graph, steps)) real, or could rounding
    have put its top eigenvalue outside the unit circle? A simple eigenvalue lambda of the
    monodromy M moves under a perturbation E by at most about kappa ||E|| (kappa =
    ||x|| ||y|| / |y^H x|, x, y its right and left eigenvectors); with ||E|| <= RESOLVE_REL ||M||
    the growth is resolved when |lambda| - 1 exceeds kappa RESOLVE_REL ||M||. A defective
    eigenvalue (a Jordan block on the unit circle: kappa -> infinity) is never resolved.
    Returns {"resolved", "abs_lambda", "kappa", "shift"} of the block with the largest rho."""
    best = None
    for f in fams:
        Mono, ls = None, 0.0
        for g, k in signal:
            Mk, lk = _scaled_power(f.maps[g], k)
            Mono = Mk if Mono is None else Mk @ Mono
            Mono, l2 = _normalise(Mono)
            ls += lk + l2
        w, vl, vr = sla.eig(Mono, left=True, right=True)
        i = int(np.argmax(np.abs(w)))
        lr = float(np.log(abs(w[i])) + ls) if abs(w[i]) > 0 else -np.inf
        if best is None or lr > best[0]:
            x, y = vr[:, i], vl[:, i]
            den = abs(np.vdot(y, x))
            kappa = float(np.linalg.norm(x) * np.linalg.norm(y) / den) if den > 0 else float("inf")
            best = (lr, kappa, float(np.linalg.norm(Mono, 2) * np.exp(min(ls, 700.0))))
    lr, kappa, nrm = best
    lam = float(np.exp(min(lr, 700.0)))
    shift = kappa * RESOLVE_REL * nrm
    return {"resolved": bool(lam - 1.0 > shift), "abs_lambda": lam, "kappa": kappa, "shift": shift}
