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
        for i in np.flatnonzero(A[:, j] > 0).tolist():     # who hears j (a column at once: O(N) per node)
            if i not in seen:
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
def disconnected_Pk(Lk: np.ndarray) -> tuple[np.ndarray | None, str]:
    """(P_k, "") with P_k > 0 and P_k(-L_k) + (-L_k)^T P_k <= 0 for a graph without a spanning
    tree (Lemma 3's proof, k in Gamma_d), or (None, the reason) when none is found. Lemma 2:
    the eigenvalues of L_k are in the closed right half plane, those on the imaginary axis
    (only 0, by Gershgorin) simple; so R^n = ker L_k (+) range L_k, both invariant. With
    T = [N R] (N a basis of the kernel, R an orthonormal basis of the range) T^-1 L_k T =
    diag(0, M_s), M_s = R^T L_k R with -M_s Hurwitz; P_s solves the Lyapunov equation
    (-M_s)^T P_s + P_s (-M_s) = -I and P_k = T^-T diag(I, P_s) T^-1 (solved, not inverted;
    the inequality is checked). The empty graph gives P_k = I."""
    n = Lk.shape[0]
    if not np.any(Lk):
        return np.eye(n), ""
    N = sla.null_space(Lk, rcond=1e-10)
    R = sla.orth(Lk, rcond=1e-10)          # dim N + dim R = n by construction (one SVD threshold)
    T = np.hstack([N, R])
    if np.linalg.cond(T) > 1e10:           # a defective zero eigenvalue: ker L_k meets range L_k
        return None, ("ker L_k and range L_k are numerically parallel (cond [N R] > 1e10): the zero "
                      "eigenvalue is not semisimple to rounding (Lemma 2 fails numerically)")
    Ms = R.T @ Lk @ R
    if Ms.size and np.linalg.eigvals(-Ms).real.max() >= 0:
        return None, "L_k restricted to its range has an eigenvalue with Re <= 0"
    Ps = sla.solve_continuous_lyapunov(-Ms.T, -np.eye(Ms.shape[0])) if Ms.size else np.zeros((0, 0))
    Ti = np.linalg.solve(T, np.eye(n))
    Pk = Ti.T @ sla.block_diag(np.eye(N.shape[1]), Ps) @ Ti
    Pk = (Pk + Pk.T) / 2
    lhs = Pk @ (-Lk) + (-Lk).T @ Pk
    scale = max(1.0, float(np.max(np.abs(Pk))) * float(np.max(np.abs(Lk))))
    if np.linalg.eigvalsh((lhs + lhs.T) / 2).max() > 1e-9 * scale or np.linalg.eigvalsh(Pk).min() <= 0:
        return None, "the constructed P_k does not satisfy P_k(-L_k) + (-L_k)^T P_k <= 0 to rounding"
    return Pk, ""


def connected_Pk(Lk: np.ndarray, beta: float) -> tuple[np.ndarray | None, str]:
    """(P_k, "") solving P_k(-L_k + beta I) + (.)^T P_k = -I for a graph with a spanning tree
    (Lemma 3's proof, k in Gamma_c, beta_k = beta = theta), or (None, the reason) when
    -L_k + beta I is not Hurwitz (theta not below min Re eig(L_k): the executed design accepts
    such a theta, the paper's proof does not) or the solution fails its checks."""
    n = Lk.shape[0]
    Ak = -Lk + beta * np.eye(n)
    top = float(np.linalg.eigvals(Ak).real.max())
    if top >= 0:
        return None, (f"theta = {beta:g} is not below min Re eig(L_k) = {beta - top:.4g}, so -L_k + theta I "
                      f"is not Hurwitz (the proof needs beta_k >= theta with beta_k < min Re eig(L_k))")
    Pk = sla.solve_continuous_lyapunov(Ak.T, -np.eye(n))
    Pk = (Pk + Pk.T) / 2
    res = float(np.max(np.abs(Pk @ Ak + Ak.T @ Pk + np.eye(n))))
    if res > 1e-8 * max(1.0, float(np.max(np.abs(Pk)))) or np.linalg.eigvalsh(Pk).min() <= 0:
        return None, f"the Lyapunov solution P_k fails its checks (residual {res:.2e}, or not positive definite)"
    return Pk, ""


def l_eps_norm(Ls: list[np.ndarray], eps: float) -> float:
    """||L_eps|| of Lemma 3's proof: L_eps = diag_i [0; eps^(nbar+1) L_i S(eps)], S(eps) =
    diag(I_p eps^-1, ..., I_p eps^-nbar), i.e. the block row [eps^nbar L_i1, ..., eps L_inbar]
    of each agent (the spectral norm of a block-diagonal matrix is the largest block's)."""
    out = 0.0
    for Li in Ls:
        p = Li.shape[0]
        nbar = Li.shape[1] // p
        scale = np.repeat(eps ** (nbar - np.arange(nbar)), p)
        out = max(out, float(np.linalg.norm(Li * scale[None, :], 2)))
    return out


def eps_for_norm(Ls: list[np.ndarray], bound: float) -> float:
    """The largest eps in (0, 1] with ||L_eps|| < bound (||L_eps|| grows with eps: every
    block scales by a positive power of eps): bisection on log eps to 1e-3 relative."""
    if l_eps_norm(Ls, 1.0) < bound:
        return 1.0
    lo, hi = -60.0, 0.0                       # log eps; eps = e^-60 ~ 1e-26
    if l_eps_norm(Ls, float(np.exp(lo))) >= bound:
        return 0.0
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if l_eps_norm(Ls, float(np.exp(mid))) < bound else (lo, mid)
    return float(np.exp(lo))


def lemma3_eps_bound(alpha: float, tau_d: float, lam_max_P: float, a: float) -> float:
    """eps < alpha tau_d / (2 lambda_max(P) ln a): Lemma 3's dwell condition (inf when a <= 1
    or no switch ever happens, tau_d = inf)."""
    return float(alpha * tau_d / (2 * lam_max_P * np.log(a))) if a > 1 else float("inf")


def dwell_time_quantities(sc: Scenario, graphs: dict, lam_max_P: float, lam_min_P: float, design: str,
                          alpha: float = 0.5, Ls: list[np.ndarray] | None = None) -> dict:
    """Lemma 3 in full (its proof): kappa* = (alpha + 4 max(theta,1) lambda_max(P)^2) / (1 - alpha)
    (max(theta,1) -> theta in Corollaries 1, 2) against T^c/T^d of the signal; the dwell
    condition eps < alpha tau_d / (2 lambda_max(P) ln a); and the coupling condition
    ||L_eps|| < lambda_min(P_k) lambda_min(P) / (c lambda_max(P_k) lambda_max(P)^2), c = 4 on
    the connected graphs and 2 on the others, for every k of Gamma (every declared graph, as
    theta's bound): the two derivations of the proof (dV_k <= -lambda_c V_k / eps on Gamma_c,
    <= lambda_d V_k / eps on Gamma_d); the proof's closing sentence states 4 for every k, which
    differs only when the minimum falls on a graph without a spanning tree (L_eps_bound_graph
    names the graph that sets it). P_k: `connected_Pk` (beta_k = theta), `disconnected_Pk`;
    when some P_k cannot be found the condition is "not applicable" with the reason. Ls: the agents' L_i (None: no
    L_eps, the coupling condition not applicable)."""
    th = sc.theta
    gain = max(th, 1.0) if design == "unified" else th
    kappa_star = (alpha + 4 * gain * lam_max_P ** 2) / (1 - alpha)
    from .switching import lemma3_times
    Tc, Td, tau_d = lemma3_times(sc, {g: v["spanning_tree"] for g, v in graphs.items()})
    if sc.switching.kind == "periodic" and len({g for g, _ in sc.switching.sequence}) == 1:
        tau_d = float("inf")                # one graph for ever: no switch, the dwell condition is void
    ratio = float("inf") if Td == 0 else Tc / Td
    eigs, coupling, missing = [], {}, []
    for gname, g in sc.graphs.items():
        Lk = laplacian(g)
        if graphs[gname]["spanning_tree"]:
            Pk, why = connected_Pk(Lk, th)
            c = 4.0
            if Pk is None:
                missing.append(f"{gname}: {why}")
                continue
        else:
            Pk, why = disconnected_Pk(Lk)
            c = 2.0
            if Pk is None:
                missing.append(f"{gname}: {why}")
                continue
        ev = np.linalg.eigvalsh((Pk + Pk.T) / 2)
        eigs.append(ev)
        coupling[gname] = float(ev.min() * lam_min_P / (c * ev.max() * lam_max_P ** 2))
    applicable = not missing
    out = {"alpha": alpha, "lambda_max_P": lam_max_P, "lambda_min_P": lam_min_P, "kappa_star": kappa_star,
           "Tc": Tc, "Td": Td, "Tc_over_Td": ratio, "tau_d": tau_d, "applicable": applicable,
           "not_applicable_reason": "; ".join(missing) or None}
    if applicable:
        lmax = max(e.max() for e in eigs)
        lmin = min(e.min() for e in eigs)
        a = (lam_max_P / lam_min_P) * (lmax / lmin)
        eps_bound = lemma3_eps_bound(alpha, tau_d, lam_max_P, a)
        norm_graph = min(coupling, key=coupling.get)
        norm_bound = coupling[norm_graph]
    else:
        a = eps_bound = norm_bound = norm_graph = None     # not applicable: no number (never nan)
    out.update(a=a, eps_bound=eps_bound, L_eps_bound=norm_bound, L_eps_bound_graph=norm_graph,
               L_eps_bound_per_graph=coupling)
    if Ls is not None and applicable:
        out["L_eps_norm"] = l_eps_norm(Ls, sc.eps)
        out["eps_bound_coupling"] = eps_for_norm(Ls, norm_bound)
        coupling_ok = out["L_eps_norm"] < norm_bound
    else:
        out["L_eps_norm"] = out["eps_bound_coupling"] = None
        coupling_ok = False
    out["kappa_ok"] = bool(ratio >= kappa_star)
    out["dwell_eps_ok"] = bool(applicable and sc.eps < eps_bound)
    out["coupling_ok"] = bool(coupling_ok)
    out["sufficient_condition_holds"] = bool(out["kappa_ok"] and out["dwell_eps_ok"] and coupling_ok)
    return out


def lemma3_detail(dw: dict, eps: float) -> str:
    """One line: the three conditions of Lemma 3 with their numbers (or why not applicable)."""
    if not dw["applicable"]:
        return f"not applicable: no P_k for {dw['not_applicable_reason']}"
    cpl = ("no L_i in this design" if dw["L_eps_norm"] is None else
           f"||L_eps|| = {dw['L_eps_norm']:.4g} vs bound {dw['L_eps_bound']:.3g}, i.e. eps < {dw['eps_bound_coupling']:.3g}")
    return (f"T^c/T^d = {dw['Tc_over_Td']:.4g} vs kappa* = {dw['kappa_star']:.4g} "
            f"({'met' if dw['kappa_ok'] else 'not met'}); eps = {eps:g} vs the dwell bound "
            f"{'inf (the signal never switches)' if dw['tau_d'] == float('inf') else format(dw['eps_bound'], '.3g')} "
            f"({'met' if dw['dwell_eps_ok'] else 'not met'}); {cpl} ({'met' if dw['coupling_ok'] else 'not met'})")
