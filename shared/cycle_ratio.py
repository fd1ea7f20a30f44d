"""Maximum cycle ratio of a small multigraph, optionally under one linear constraint.

A switching signal of a class is a walk in a small graph (nodes: the graphs of the
scenario; an edge g -> h with choice c: an interval of graph h after g, with a cost w, a
duration t > 0 and an empty-graph time e). Asymptotic quantities of the worst signal
(a growth-rate bound, the largest empty-graph share) are then the maximum over cycles of
sum(w) / sum(t), possibly over the cycles whose share sum(e) / sum(t) is at most s.

- Without the constraint, r is an upper bound iff no cycle has sum(w - r t) > 0: a
  positive-cycle test (max-plus Floyd-Warshall, the graph is small), bisected on r.
- With it, Lagrange duality of the linear program over normalised cycle flows:
  max { ratio : share <= s } = min over mu >= 0 of the unconstrained maximum ratio with
  w - mu (e - s t). *Every* mu >= 0 gives an upper bound (weak duality), so the result is
  an upper bound whatever the accuracy of the search over mu; the search only tightens it.
"""
from __future__ import annotations

import numpy as np


def _pack(W, T):
    """Padded arrays (n, n, K) of the choices; missing ones -inf cost, zero time."""
    n = len(W)
    K = max([len(W[i][j]) for i in range(n) for j in range(n) if W[i][j] is not None] or [1])
    Wp = np.full((n, n, K), -np.inf)
    Tp = np.zeros((n, n, K))
    for i in range(n):
        for j in range(n):
            if W[i][j] is not None and len(W[i][j]):
                m = len(W[i][j])
                Wp[i, j, :m] = W[i][j]
                Tp[i, j, :m] = T[i][j]
    return Wp, Tp


def _best_edges(W, T, r):
    """n x n matrix of max over the choices of each edge of (w - r t); -inf: no edge."""
    Wp, Tp = W if isinstance(W, tuple) else _pack(W, T)
    return np.max(Wp - r * Tp, axis=2)


def has_positive_cycle(D: np.ndarray, tol: float = 0.0) -> bool:
    D = D.copy()
    for k in range(D.shape[0]):
        D = np.maximum(D, D[:, k:k + 1] + D[k:k + 1, :])
        if np.any(np.diag(D) > tol):
            return True
    return bool(np.any(np.diag(D) > tol))


def max_cycle_ratio(W, T, iters: int = 60) -> float | None:
    """max over cycles of sum(w)/sum(t); W[i][j], T[i][j] arrays of the choices of edge
    i -> j (None: no edge). None when the graph has no cycle. The returned value is an
    upper bound to the bisection's width (hi is kept feasible)."""
    ratios = [W[i][j] / T[i][j] for i in range(len(W)) for j in range(len(W))
              if W[i][j] is not None and len(W[i][j])]
    if not ratios:
        return None
    n = len(W)
    reach = np.array([[0.0 if (W[i][j] is not None and len(W[i][j])) else -np.inf for j in range(n)]
                      for i in range(n)])
    for k in range(n):
        reach = np.maximum(reach, reach[:, k:k + 1] + reach[k:k + 1, :])
    if not np.any(np.isfinite(np.diag(reach))):
        return None                     # no cycle: no infinite signal of this class
    # every cycle's ratio lies between the smallest and the largest edge ratio
    lo = float(min(np.min(x) for x in ratios)) - 1e-9
    hi = float(max(np.max(x) for x in ratios)) + 1e-9
    packed = _pack(W, T)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if has_positive_cycle(_best_edges(packed, None, mid)):
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-9 * max(1.0, abs(hi)):
            break
    return hi


def max_cycle_ratio_constrained(W, T, E, s: float | None, mu_grid: int = 24) -> tuple[float | None, float]:
    """(upper bound on max ratio over cycles with sum(e)/sum(t) <= s, the mu that gave it).
    s None: unconstrained (mu = 0)."""
    base = max_cycle_ratio(W, T)
    if s is None or base is None:
        return base, 0.0

    def bound(mu: float):
        Wm = [[None if W[i][j] is None else W[i][j] - mu * (E[i][j] - s * T[i][j]) for j in range(len(W))]
              for i in range(len(W))]
        return max_cycle_ratio(Wm, T)
    # scale of mu: the spread of the rates per unit of share
    spread = max(1e-6, max(float(np.max(np.abs(W[i][j] / T[i][j]))) for i in range(len(W)) for j in range(len(W))
                           if W[i][j] is not None and len(W[i][j])))
    best, best_mu = base, 0.0
    grid = [0.0] + list(spread * np.logspace(-4, 3, mu_grid))
    vals = []
    for mu in grid:
        b = bound(mu)
        vals.append(b)
        if b is not None and b < best:
            best, best_mu = b, mu
    # golden-section refinement around the best grid point (the bound is convex in mu)
    k = grid.index(best_mu)
    a, c = grid[max(0, k - 1)], grid[min(len(grid) - 1, k + 1)]
    g = (np.sqrt(5) - 1) / 2
    x1, x2 = c - g * (c - a), a + g * (c - a)
    f1, f2 = bound(x1), bound(x2)
    for _ in range(30):
        if f1 is None or f2 is None:
            break
        if f1 < f2:
            c, x2, f2 = x2, x1, f1
            x1 = c - g * (c - a)
            f1 = bound(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (c - a)
            f2 = bound(x2)
    for mu, f in ((x1, f1), (x2, f2)):
        if f is not None and f < best:
            best, best_mu = f, mu
    return best, float(best_mu)
