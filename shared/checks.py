"""The paper's assumptions and sufficient conditions, each checked with its numbers.

Every check returns a dict {"name", "ok", "detail", ...numbers}; `design_fleet` collects
them into the report and raises DesignError on the ones that make the problem unsolvable.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .linalg import fmt_eigs, rank, uncontrollable_modes, unobservable_modes
from .scenario import AgentSpec, GraphSpec, LeaderSpec, Scenario


def check(name: str, ok: bool, detail: str, **numbers) -> dict:
    """A check result; `fail` (the message to refuse with) is kept only when it failed."""
    if ok:
        numbers.pop("fail", None)
    return {"name": name, "ok": bool(ok), "detail": detail, **numbers}


# ------------------------------------------------------------------ Assumption 3
def assumption3(a: AgentSpec, L: LeaderSpec) -> list[dict]:
    out = []
    bad = unobservable_modes(a.A, np.vstack([a.Cs, a.Cd]))
    out.append(check(f"agent {a.id}: (A, [Cs; Cd]) observable", not bad,
                     "observable" if not bad else f"unobservable modes {fmt_eigs(bad)}"))
    if a.q:
        bad = unobservable_modes(a.S, a.Cw)
        out.append(check(f"agent {a.id}: (S, Cw) observable", not bad,
                         "observable" if not bad else f"unobservable modes {fmt_eigs(bad)} (removed as redundant "
                                                      f"when they do not enter e_i)"))
    bad = unobservable_modes(a.A, a.Cs)
    out.append(check(f"agent {a.id}: (A, Cs) observable (Case I)", not bad,
                     "observable" if not bad else f"unobservable modes {fmt_eigs(bad)}", informational=True))
    bad = unobservable_modes(a.A, a.Cd)
    out.append(check(f"agent {a.id}: (A, Cd) observable (Case II)", not bad,
                     "observable" if not bad else f"unobservable modes {fmt_eigs(bad)}", informational=True))
    return out


def leader_observable(L: LeaderSpec) -> dict:
    bad = unobservable_modes(L.A, L.C)
    return check("leader: (A0, C0) observable", not bad,
                 "observable" if not bad else f"unobservable modes {fmt_eigs(bad)} (removed as redundant "
                                              f"when they do not enter e_i)")


# ------------------------------------------------------------------ Assumption 4
def assumption4(a: AgentSpec, L: LeaderSpec) -> list[dict]:
    out = []
    n, m, pe = a.n, a.m, a.Ds.shape[0]
    unstab = [lam for lam in uncontrollable_modes(a.A, a.B) if lam.real >= 0]
    out.append(check(f"agent {a.id}: (A, B) stabilisable", not unstab,
                     "stabilisable" if not unstab else f"uncontrollable modes {fmt_eigs(unstab)} with Re >= 0",
                     fail=f"agent {a.id}: (A, B) is not stabilisable: uncontrollable mode(s) {fmt_eigs(unstab)} "
                          f"with Re >= 0 (Assumption 4)"))

    def pencil(s):
        return np.block([[a.A - s * np.eye(n), a.B], [a.Ds, np.zeros((pe, m))]])

    rng = np.random.default_rng(0)
    s0 = complex(rng.normal(), rng.normal())
    nrank = rank(pencil(s0))
    right_inv = nrank == n + pe
    out.append(check(f"agent {a.id}: (A, B, Ds) right-invertible", right_inv,
                     f"normal rank of the system matrix {nrank} (needs n + rows(Ds) = {n + pe})",
                     fail=f"agent {a.id}: (A, B, Ds) is not right-invertible: the normal rank of "
                          f"[[A - sI, B], [Ds, 0]] is {nrank} < n + rows(Ds) = {n + pe} (Assumption 4)"))
    zeros = []
    if m == pe:
        M = np.block([[a.A, a.B], [a.Ds, np.zeros((pe, m))]])
        N = sla.block_diag(np.eye(n), np.zeros((m, m)))
        z = sla.eigvals(M, N)
        zeros = [complex(v) for v in z if np.isfinite(v) and abs(v) < 1e12]
    exo = list(np.linalg.eigvals(a.S)) + list(np.linalg.eigvals(L.A))
    clash = [lam for lam in exo if rank(pencil(lam)) < n + pe]
    out.append(check(f"agent {a.id}: no invariant zero of (A, B, Ds) at an eigenvalue of S or A0", not clash,
                     (f"invariant zeros {fmt_eigs(zeros)}; " if m == pe else "") +
                     f"exosystem eigenvalues {fmt_eigs(exo)}" + (f"; coincide: {fmt_eigs(clash)}" if clash else ""),
                     fail=f"agent {a.id}: an invariant zero of (A, B, Ds) coincides with an exosystem eigenvalue: "
                          f"rank [[A - lambda I, B], [Ds, 0]] < {n + pe} at lambda = {fmt_eigs(clash)}, coincide: "
                          f"{fmt_eigs(clash)} (exosystem eigenvalues {fmt_eigs(exo)}); the regulator equations have "
                          f"no solution (Assumption 4)",
                     invariant_zeros=[[z.real, z.imag] for z in zeros]))
    return out


# ------------------------------------------------------------------ graphs
def laplacian(g: GraphSpec) -> np.ndarray:
    """Grounded leader-follower Laplacian: l_ii = sum_j a_ij (j = 0..n), l_ij = -a_ij."""
    A = g.adjacency
    Lg = -A[1:, 1:].copy()
    np.fill_diagonal(Lg, A[1:].sum(axis=1))
    return Lg


def has_spanning_tree_from_leader(g: GraphSpec) -> bool:
    A = g.adjacency
    N = A.shape[0]
    seen, stack = {0}, [0]
    while stack:
        j = stack.pop()
        for i in range(N):
            if A[i, j] > 0 and i not in seen:
                seen.add(i); stack.append(i)
    return len(seen) == N


def graph_facts(sc: Scenario) -> dict:
    out = {}
    for name, g in sc.graphs.items():
        ev = np.linalg.eigvals(laplacian(g))
        out[name] = {"spanning_tree": has_spanning_tree_from_leader(g), "min_re_eig_L": float(ev.real.min()),
                     "eig_L": [[float(v.real), float(v.imag)] for v in ev]}
    return out


# ------------------------------------------------------------------ Lemma 3 quantities
def dwell_time_quantities(sc: Scenario, graphs: dict, lam_max_P: float, lam_min_P: float, design: str,
                          alpha: float = 0.5) -> dict:
    """kappa* = (alpha + 4 max(theta,1) lambda_max(P)^2) / (1 - alpha) (Lemma 3; max(theta,1) -> theta in
    Corollaries 1, 2), T^c/T^d of one period of the switching signal, and the eps bound
    eps < alpha tau_d / (2 lambda_max(P) ln a) of the proof, with P_k from the Lyapunov equations."""
    th = sc.theta
    gain = max(th, 1.0) if design == "unified" else th
    kappa_star = (alpha + 4 * gain * lam_max_P ** 2) / (1 - alpha)
    from .switching import lemma3_times
    Tc, Td, tau_d = lemma3_times(sc, {g: v["spanning_tree"] for g, v in graphs.items()})
    ratio = float("inf") if Td == 0 else Tc / Td
    # P_k: P_k(-L_k + beta_k I) + (.)^T P_k = -I on connected graphs (beta_k = theta), I on the others
    ratios = []
    Pks = []
    for gname, g in sc.graphs.items():
        Lk = laplacian(g)
        if graphs[gname]["spanning_tree"]:
            Ak = -Lk + th * np.eye(Lk.shape[0])
            Pk = sla.solve_continuous_lyapunov(Ak.T, -np.eye(Lk.shape[0]))
        else:
            Pk = np.eye(Lk.shape[0])
        Pks.append(np.linalg.eigvalsh((Pk + Pk.T) / 2))
    lmax = max(e.max() for e in Pks)
    lmin = min(e.min() for e in Pks)
    a = (lam_max_P / lam_min_P) * (lmax / lmin)
    eps_bound = alpha * tau_d / (2 * lam_max_P * np.log(a)) if a > 1 else float("inf")
    ok = ratio >= kappa_star and sc.eps < eps_bound
    return {"alpha": alpha, "lambda_max_P": lam_max_P, "lambda_min_P": lam_min_P, "kappa_star": kappa_star,
            "Tc": Tc, "Td": Td, "Tc_over_Td": ratio, "tau_d": tau_d, "a": a, "eps_bound": eps_bound,
            "sufficient_condition_holds": bool(ok)}
