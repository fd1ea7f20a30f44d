"""A switching metric chosen by semidefinite programming for the class bound
(shared.class_certificate.worst_case_bound); optional: needs cvxpy with Clarabel or SCS
(`pip install .[lmi]`), and is skipped without them.

The class bound charges every interval of graph h (kmin .. 2 kmin - 1 steps, or kmin .. kmax)
the factor c = ||L M_h^k L^-1||_2 in the metric ||v|| = ||L v||, P = L^T L, at its two
switching instants. With one metric P for every switching instant, the bound is <= r
(with the empty-share multiplier mu) as soon as, for every graph h,

    (M_h^kmin / b_h)^T P (M_h^kmin / b_h) <= P,   b_h = exp(kmin dt (r + mu (e_h - s)))

(e_h = 1 for an empty graph, s the share bound): a linear matrix inequality in P, one per
graph (Lagrangian weights of shared.cycle_ratio: ln c - r t - mu (e - s t) <= 0 on every
interval of kmin steps). The SDP only *proposes* P: the bound is then computed from P
exactly as for every other metric (every dwell of the class, SVD norms, the cycle ratio),
so an inaccurate solve can only make the bound looser, never wrong.

mu: the multiplier of the share constraint in the long-dwell limit, where an interval of
graph h contributes its spectral abscissa a_h per second: max (sum a_h t_h)/T subject to
share <= s is a linear program whose dual multiplier is mu (computed with the same cycle
ratio machinery, edges a_h kmin dt).
"""
from __future__ import annotations

import warnings

import numpy as np

from .certificate import _rho, _scaled_power
from .cycle_ratio import max_cycle_ratio_constrained

KAPPA = 1e6            # cond(P) at most this: the evaluated norms stay accurate to ~1e-10
MAX_STATES = 40        # larger blocks are not worth an SDP: Example 1's continuous design (43 states)
                       # took 5-53 s of CPU per infeasible try, its exact design (23 states) 0.7-1.5 s


def available() -> bool:
    import importlib.util
    return importlib.util.find_spec("cvxpy") is not None


def _solver():
    import cvxpy as cp
    for s in ("CLARABEL", "SCS"):
        if s in cp.installed_solvers():
            return s
    return None


def share_multiplier(maps: list[np.ndarray], cls) -> tuple[float, float]:
    """(long-dwell rate, mu): the largest time average of the graphs' spectral abscissae
    ln rho(M_h)/dt over the class's sequences with the share constraint, and its multiplier."""
    n = len(maps)
    a = [np.log(max(_rho(M), 1e-300)) / cls.dt for M in maps]
    t = np.array([cls.kmin * cls.dt])
    W = [[None] * n for _ in range(n)]
    T = [[None] * n for _ in range(n)]
    E = [[None] * n for _ in range(n)]
    for g in range(n):
        for h in range(n):
            if cls.transitions[g][h] or g == h:
                W[g][h], T[g][h] = a[h] * t, t
                E[g][h] = t if cls.empty[h] else 0 * t
    r, mu = max_cycle_ratio_constrained(W, T, E, cls.max_empty_share)
    return float(r), float(mu)


def common_metric(maps: list[np.ndarray], cls, rate: float, mu: float) -> np.ndarray | None:
    """P with I <= P <= KAPPA I meeting the LMI of the module docstring at `rate`, scaled to
    largest eigenvalue 1; None when the solver finds none (infeasible or failed)."""
    import cvxpy as cp
    solver = _solver()
    if solver is None:
        return None
    N = maps[0].shape[0]
    s = cls.max_empty_share or 0.0
    P = cp.Variable((N, N), symmetric=True)
    cons = [P >> np.eye(N), P << KAPPA * np.eye(N)]
    k = cls.kmin
    for h, M in enumerate(maps):
        R, lr = _scaled_power(M, k)
        e = 1.0 if cls.empty[h] else 0.0
        B = R * np.exp(min(lr - k * cls.dt * (rate + mu * (e - s)), 300.0))
        cons.append(B.T @ P @ B << P)
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        with warnings.catch_warnings():
            # "solution may be inaccurate": the bound is evaluated from P exactly, whatever P is
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if P.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        return None
    V = 0.5 * (P.value + P.value.T)
    w = np.linalg.eigvalsh(V)
    if not w[0] > 0:
        return None
    return V / w[-1]
