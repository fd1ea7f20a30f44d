"""Lemma 3 of the paper in full (shared/checks.py): P_k for the graphs without a spanning tree,
the coupling condition ||L_eps|| < min_k lambda_min(P_k) lambda_min(P) / (c lambda_max(P_k)
lambda_max(P)^2) next to the dwell condition eps < alpha tau_d / (2 lambda_max(P) ln a), and
what `cornet design` says about them. Every reference here is built from the paper's
definitions with scipy, not by the functions under test."""
import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.optimize as so

from scenario_util import ROOT, SCEN, example_doc, modified, write
from shared.checks import (connected_Pk, disconnected_Pk, dwell_time_quantities, eps_for_norm,
                           has_spanning_tree_from_leader, l_eps_norm, laplacian)
from shared.design import design_fleet
from shared.scenario import load_scenario, parse_scenario

SHIPPED = sorted(SCEN.glob("*.toml"))


def grounded_laplacian(n: int, edges) -> np.ndarray:
    """The paper's Section 2 by hand: a_ij = 1 when [j, i] is an edge (i hears j), l_ii =
    sum_{j=0..n} a_ij, l_ij = -a_ij (agents 1..n, the leader 0 dropped)."""
    A = np.zeros((n + 1, n + 1))
    for j, i in edges:
        A[i, j] = 1.0
    L = -A[1:, 1:]
    np.fill_diagonal(L, A[1:].sum(axis=1))
    return L


def lyapunov_lhs_max(Pk, Lk) -> float:
    M = Pk @ (-Lk) + (-Lk).T @ Pk
    return float(np.linalg.eigvalsh((M + M.T) / 2).max())


def assert_lemma3_Pk(Pk, Lk):
    # P_k > 0 and P_k(-L_k) + (-L_k)^T P_k <= 0; the kernel direction gives exactly 0 in exact
    # arithmetic, so the largest eigenvalue is rounding: 1e-9 of the entries' scale
    assert Pk is not None
    assert np.allclose(Pk, Pk.T, atol=1e-12 * np.abs(Pk).max())
    assert np.linalg.eigvalsh(Pk).min() > 0
    scale = max(1.0, np.abs(Pk).max() * np.abs(Lk).max())
    assert lyapunov_lhs_max(Pk, Lk) <= 1e-9 * scale


# ------------------------------------------------------------------ P_k, k in Gamma_d
def disconnected_graphs_of_shipped_scenarios():
    out = []
    for path in SHIPPED:
        sc = load_scenario(path)
        for name, g in sc.graphs.items():
            if not has_spanning_tree_from_leader(g):
                out.append((f"{path.stem}:{name}", laplacian(g)))
    return out


@pytest.mark.parametrize("label,Lk", disconnected_graphs_of_shipped_scenarios(), ids=lambda v: v if isinstance(v, str) else "")
def test_disconnected_Pk_on_every_disconnected_graph_of_the_shipped_scenarios(label, Lk):
    Pk, why = disconnected_Pk(Lk)
    assert why == ""
    assert_lemma3_Pk(Pk, Lk)
    if not np.any(Lk):                       # the empty graph: L_k = 0, P_k = I
        assert np.array_equal(Pk, np.eye(Lk.shape[0]))


def test_the_shipped_scenarios_have_a_disconnected_graph():
    # otherwise the test above checks nothing
    assert disconnected_graphs_of_shipped_scenarios()


def test_identity_is_not_a_Pk_for_a_nonempty_disconnected_graph():
    """Why P_k = I is not enough (issue 24): agent 2 hears agent 1, nobody hears the leader.
    -L - L^T = [[0, 1], [1, -2]] has determinant -1: indefinite. disconnected_Pk finds one."""
    Lk = grounded_laplacian(2, [[1, 2]])
    assert lyapunov_lhs_max(np.eye(2), Lk) > 0.1
    Pk, why = disconnected_Pk(Lk)
    assert_lemma3_Pk(Pk, Lk)


def all_disconnected_graphs(n: int):
    """Every leader-follower digraph on n agents (edges [j, i], j in 0..n, i in 1..n, i != j)
    without a spanning tree rooted at the leader, as grounded Laplacians."""
    cand = [(j, i) for i in range(1, n + 1) for j in range(0, n + 1) if j != i]
    for mask in itertools.product((0, 1), repeat=len(cand)):
        edges = [e for e, m in zip(cand, mask) if m]
        seen, stack = {0}, [0]
        while stack:
            u = stack.pop()
            for j, i in edges:
                if j == u and i not in seen:
                    seen.add(i)
                    stack.append(i)
        if len(seen) < n + 1:
            yield edges, grounded_laplacian(n, edges)


def test_disconnected_Pk_on_every_disconnected_graph_with_three_agents():
    """All 2^9 digraphs on a leader and 3 agents, the 208 without a spanning tree: each
    gets a P_k that satisfies Lemma 3's inequality (Lemma 2 says one always exists)."""
    count = 0
    for edges, Lk in all_disconnected_graphs(3):
        Pk, why = disconnected_Pk(Lk)
        assert why == "", (edges, why)
        assert_lemma3_Pk(Pk, Lk)
        count += 1
    assert count > 200                      # the loop ran over the whole family


def test_connected_Pk_refuses_theta_beyond_the_smallest_eigenvalue_of_L_k():
    # Example 1's g1: min Re eig(L_1) = 0.382; beta_k = 0.5 makes -L_1 + 0.5 I unstable
    Lk = grounded_laplacian(3, [[0, 1], [2, 1], [1, 2], [2, 3]])
    lam = np.linalg.eigvals(Lk).real.min()
    Pk, why = connected_Pk(Lk, 0.5)
    assert Pk is None and "not Hurwitz" in why and f"{lam:.4g}" in why
    Pk, why = connected_Pk(Lk, 0.1)
    Ak = -Lk + 0.1 * np.eye(3)
    assert np.abs(Pk @ Ak + Ak.T @ Pk + np.eye(3)).max() < 1e-10 and np.linalg.eigvalsh(Pk).min() > 0


# ------------------------------------------------------------------ L_eps
def L_eps_direct(Ls, eps):
    """The proof's definition, matrix by matrix: S(eps) = diag(I_p eps^-1, ..., I_p eps^-nbar),
    L_ieps = [0; eps^(nbar+1) L_i S(eps)], L_eps = diag(L_1eps, ..., L_neps)."""
    blocks = []
    for Li in Ls:
        p = Li.shape[0]
        nbar = Li.shape[1] // p
        S = np.kron(np.diag(eps ** -np.arange(1.0, nbar + 1)), np.eye(p))
        blocks.append(np.vstack([np.zeros((p * (nbar - 1), p * nbar)), eps ** (nbar + 1) * Li @ S]))
    return sla.block_diag(*blocks)


def example_Ls(n: int):
    fd = design_fleet(load_scenario(SCEN / f"paper-example-{n}.toml"))
    return fd, [co.gains.get("L", co.gains.get("L0")) for co in fd.continuous.values()]


def test_the_Li_of_example_1_solve_their_definition():
    """L_i T_i = Cbar_i Abar_i^nbar with T_i = [Cbar; Cbar Abar; ...; Cbar Abar^(nbar-1)]
    (the chi-model), built here from the reduced matrices."""
    fd, Ls = example_Ls(1)
    for co, Li in zip(fd.continuous.values(), Ls):
        Ab, Cb = co.reduction.Abar, co.reduction.Cbar
        nbar = Li.shape[1] // Li.shape[0]
        T = np.vstack([Cb @ np.linalg.matrix_power(Ab, k) for k in range(nbar)])
        rhs = Cb @ np.linalg.matrix_power(Ab, nbar)
        assert np.abs(Li @ T - rhs).max() < 1e-8 * max(1.0, np.abs(rhs).max())


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("eps", [1.0, 0.2, 1e-3])
def test_l_eps_norm_equals_the_norm_of_L_eps_built_from_its_definition(n, eps):
    _, Ls = example_Ls(n)
    ref = np.linalg.norm(L_eps_direct(Ls, eps), 2)
    assert l_eps_norm(Ls, eps) == pytest.approx(ref, rel=1e-12, abs=1e-300)


def test_l_eps_norm_on_random_Li():
    rng = np.random.default_rng(24)
    for _ in range(20):
        p, nbar = int(rng.integers(1, 4)), int(rng.integers(1, 6))
        Ls = [rng.normal(size=(p, p * nbar)) for _ in range(int(rng.integers(1, 4)))]
        eps = float(10 ** rng.uniform(-4, 0))
        assert l_eps_norm(Ls, eps) == pytest.approx(np.linalg.norm(L_eps_direct(Ls, eps), 2), rel=1e-12)


# ------------------------------------------------------------------ eps_for_norm
@pytest.mark.parametrize("a,b,bound", [(2.0, 0.0, 0.3), (3.0, 5.0, 1e-3), (0.0, 7.0, 1e-7), (1.0, 1.0, 0.5)])
def test_eps_for_norm_against_the_closed_form(a, b, bound):
    """p = 1, nbar = 2, L_i = [a, b]: ||L_eps|| = sqrt(a^2 eps^4 + b^2 eps^2); the eps where
    it equals the bound is the positive root of a^2 x^2 + b^2 x - bound^2 = 0, x = eps^2.
    The bisection stops at 1e-3 relative in log eps, below the root."""
    Ls = [np.array([[a, b]])]
    x = (bound ** 2 / b ** 2) if a == 0 else (-b ** 2 + np.sqrt(b ** 4 + 4 * a ** 2 * bound ** 2)) / (2 * a ** 2)
    root = min(1.0, float(np.sqrt(x)))
    e = eps_for_norm(Ls, bound)
    assert e <= root and e == pytest.approx(root, rel=2e-3)
    assert l_eps_norm(Ls, e) < bound


def test_eps_for_norm_is_tight_on_example_1():
    _, Ls = example_Ls(1)
    for bound in (1e-7, 1e-3, 0.1):
        e = eps_for_norm(Ls, bound)
        assert l_eps_norm(Ls, e) < bound <= l_eps_norm(Ls, e * 1.002)


def test_eps_for_norm_when_every_eps_qualifies():
    assert eps_for_norm([np.array([[0.1, 0.1]])], 1.0) == 1.0
    assert eps_for_norm([np.zeros((1, 3))], 1e-12) == 1.0


# ------------------------------------------------------------------ the thresholds, independently
def independent_lemma3(doc: dict, eps: float, alpha: float = 0.5):
    """The two thresholds of Lemma 3's proof for a unified design from the scenario dict,
    with scipy: P from eq. (P-full) as a CARE (A X + X A^T - X C^T (2 Theta) C X + I = 0 is
    solve_continuous_are(A^T, C^T, I, (2 Theta)^-1)), P_k from the Lyapunov equations
    (beta_k = theta; P_k = I for the empty graph, the only disconnected graph here), the
    coupling bound with c = 4 (connected) and 2 (empty), the eps where ||L_eps|| reaches it
    by brentq on the direct construction, and the dwell bound alpha tau_d / (2 lambda_max(P) ln a)."""
    sc = parse_scenario(doc)
    fd = design_fleet(sc)
    co = next(iter(fd.continuous.values()))
    p1, p = co.Hs.shape[0], co.Hs.shape[0] + co.Hd.shape[0]
    Ls = [c.gains["L"] for c in fd.continuous.values()]
    nbar = Ls[0].shape[1] // p
    Acal = np.kron(np.eye(nbar, k=1), np.eye(p))
    C = np.hstack([np.eye(p), np.zeros((p, p * (nbar - 1)))])
    Theta = np.diag(np.r_[np.ones(p1), doc["observer"]["theta"] * np.ones(p - p1)])
    P = sla.solve_continuous_are(Acal.T, C.T, np.eye(p * nbar), np.linalg.solve(2 * Theta, np.eye(p)))
    res = Acal @ P + P @ Acal.T - 2 * P @ C.T @ Theta @ C @ P + np.eye(p * nbar)
    assert np.abs(res).max() < 1e-8 * np.abs(P).max()
    lP = np.linalg.eigvalsh(P)
    n = len(doc["agent"])
    th = doc["observer"]["theta"]
    bounds, Pk_eigs = {}, []
    for g in doc["graph"]:
        Lk = grounded_laplacian(n, g["edges"])
        if np.any(Lk):
            Ak = -Lk + th * np.eye(n)
            Pk = sla.solve_continuous_lyapunov(Ak.T, -np.eye(n))
            c = 4.0
        else:
            Pk, c = np.eye(n), 2.0
        e = np.linalg.eigvalsh((Pk + Pk.T) / 2)
        Pk_eigs.append(e)
        bounds[g["name"]] = e.min() * lP.min() / (c * e.max() * lP.max() ** 2)
    bound = min(bounds.values())
    norm = np.linalg.norm(L_eps_direct(Ls, eps), 2)
    f = lambda le: np.linalg.norm(L_eps_direct(Ls, np.exp(le)), 2) - bound
    eps_c = float(np.exp(so.brentq(f, -40.0, 0.0, xtol=1e-12)))
    a = lP.max() / lP.min() * max(e.max() for e in Pk_eigs) / min(e.min() for e in Pk_eigs)
    seq = doc["switching"]["sequence"]
    tau_d = float("inf") if len({g for g, _ in seq}) == 1 else min(d for _, d in seq)
    eps_d = alpha * tau_d / (2 * lP.max() * np.log(a))
    # Lemma 3: kappa* = (alpha + 4 max(theta, 1) lambda_max(P)^2) / (1 - alpha) (unified design)
    kappa = (alpha + 4 * max(th, 1.0) * lP.max() ** 2) / (1 - alpha)
    return {"bound": bound, "norm": norm, "eps_coupling": eps_c, "eps_dwell": eps_d, "bounds": bounds,
            "kappa_star": kappa, "lambda_max_P": float(lP.max())}


def fixed_g3(d):
    d["switching"] = {"sequence": [["g3", 20.0]]}


def test_coupling_and_dwell_thresholds_of_example_1_match_an_independent_computation():
    for doc in (example_doc(1), modified(1, fixed_g3)):
        ref = independent_lemma3(doc, 0.2)
        sc = parse_scenario(doc)
        dw = design_fleet(sc).dwell
        assert dw["applicable"]
        assert dw["L_eps_norm"] == pytest.approx(ref["norm"], rel=1e-9)
        assert dw["L_eps_bound"] == pytest.approx(ref["bound"], rel=1e-6)
        assert dw["L_eps_bound_graph"] == min(ref["bounds"], key=ref["bounds"].get)
        # the tool bisects to 1e-3 relative, from below
        assert dw["eps_bound_coupling"] <= ref["eps_coupling"]
        assert dw["eps_bound_coupling"] == pytest.approx(ref["eps_coupling"], rel=2e-3)
        assert dw["eps_bound"] == pytest.approx(ref["eps_dwell"], rel=1e-6)
        assert dw["lambda_max_P"] == pytest.approx(ref["lambda_max_P"], rel=1e-9)
        assert dw["kappa_star"] == pytest.approx(ref["kappa_star"], rel=1e-9)
        assert not dw["coupling_ok"] and not dw["sufficient_condition_holds"]


def test_the_coupling_bound_is_set_by_a_connected_graph_on_the_paper_examples():
    """The proof needs c = 4 on Gamma_c and c = 2 on Gamma_d; its closing sentence writes 4 for
    every k. The two readings agree when the minimum falls on a connected graph."""
    for n in (1, 2, 3):
        fd = design_fleet(load_scenario(SCEN / f"paper-example-{n}.toml"))
        g = fd.dwell["L_eps_bound_graph"]
        assert fd.graphs[g]["spanning_tree"], (n, g)


def test_design_on_example_1_with_a_fixed_g3_reports_the_condition_not_met_with_both_thresholds(tmp_path):
    """Issue 24's must-show: `cornet design` on Example 1 with g3 for ever at eps = 0.2. The
    kappa condition holds (no empty graph) and the dwell condition is void (no switch), but
    ||L_eps|| = 0.221 at eps = 0.2 against a coupling bound that needs eps < ~6e-8: not met.
    Both thresholds are printed, with the numbers computed independently here."""
    doc = modified(1, fixed_g3)
    ref = independent_lemma3(doc, 0.2)
    path = write(tmp_path, doc)
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "design", str(path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("Lemma 3"))
    assert "the paper's sufficient condition is not met" in line
    assert "eps = 0.2 vs the dwell bound inf (the signal never switches) (met)" in line
    assert f"||L_eps|| = {ref['norm']:.4g} vs bound {ref['bound']:.3g}, i.e. eps < {ref['eps_coupling']:.3g} (not met)" in line
    chk = next(ln for ln in p.stdout.splitlines() if "paper's sufficient condition (Lemma 3 in full" in ln)
    assert chk.lstrip().startswith("[info]")
    # the same in --json
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "design", str(path), "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    dw = json.loads(p.stdout)["dwell_time"]
    assert dw["sufficient_condition_holds"] is False and dw["coupling_ok"] is False
    assert dw["eps_bound_coupling"] == pytest.approx(ref["eps_coupling"], rel=2e-3)


def test_design_on_example_1_prints_both_finite_thresholds(tmp_path):
    """The paper's own signal (switches every 2-6 s): the dwell bound is finite too."""
    ref = independent_lemma3(example_doc(1), 0.2)
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "design", str(SCEN / "paper-example-1.toml")],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("Lemma 3"))
    assert f"eps = 0.2 vs the dwell bound {ref['eps_dwell']:.3g} (not met)" in line
    assert f"i.e. eps < {ref['eps_coupling']:.3g} (not met)" in line and "is not met" in line


def test_lemma3_not_applicable_when_theta_exceeds_an_eigenvalue_of_L_k():
    """The executed design accepts a theta beyond its bound (it does not use theta); the
    paper's P_k then does not exist and the condition is reported not applicable."""
    def f(d):
        d["observer"]["theta"] = 0.5        # > min Re eig(L_g1) = 0.382
    sc = parse_scenario(modified(1, f))
    fd = design_fleet(sc)
    dw = fd.dwell
    assert not dw["applicable"] and "not Hurwitz" in dw["not_applicable_reason"]
    assert not dw["sufficient_condition_holds"]
    json.dumps(dw, allow_nan=False)          # no nan in a report: a missing number is None


def test_dwell_time_quantities_without_Ls_marks_the_coupling_condition_unchecked():
    sc = load_scenario(SCEN / "paper-example-1.toml")
    fd = design_fleet(sc)
    lP = np.linalg.eigvalsh(next(iter(fd.continuous.values())).P)
    dw = dwell_time_quantities(sc, fd.graphs, float(lP.max()), float(lP.min()), fd.design, Ls=None)
    assert dw["L_eps_norm"] is None and not dw["coupling_ok"] and not dw["sufficient_condition_holds"]
