"""The reference simulator, the fused path, the continuous reference and the certificate."""
import numpy as np
import pytest

from scenario_util import example_path, modified, write
from shared.design import design_fleet
from shared.scenario import load_scenario

from coordinator.analysis.certify import continuous_certificate, discrete_certificate
from coordinator.analysis.reference import continuous_ode, continuous_reference, simulate_fused
from coordinator.analysis.simulate import simulate
from paper_closed_loop import PaperClosedLoop
from test_design_bad_input import cornet


@pytest.fixture(scope="module")
def fleets():
    return {n: design_fleet(load_scenario(example_path(n))) for n in (1, 2, 3)}


@pytest.mark.parametrize("n", [1, 2, 3])
def test_fused_path_equals_per_agent_path(fleets, n):
    fd = fleets[n]
    steps = 4000
    per_agent = simulate(fd, steps=steps)
    fused = simulate_fused(fd, steps=steps)
    for i in per_agent.ids:
        # same maps, different summation order: agreement to rounding of O(10) values
        np.testing.assert_allclose(fused["e"][i], per_agent.e[i], atol=1e-11)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_continuous_reference_regulates(fleets, n):
    ref = continuous_reference(fleets[n], 200.0, 0.01)
    tail = ref["t"] >= 180.0
    assert max(np.abs(e[tail]).max() for e in ref["e"].values()) < 1e-8


def _paper_loop_radau(fd, T, t_eval):
    """The closed loop of the paper's equations (tests/paper_closed_loop.py) by Radau,
    restarted at each switching instant of the scenario's sequence."""
    from scipy.integrate import solve_ivp
    sc = fd.scenario
    loop = PaperClosedLoop(fd)
    s = loop.state0()
    S = np.zeros((t_eval.size, loop.N))
    t0 = 0.0
    for g, d in sc.switching.sequence * int(np.ceil(T / sc.switching.period)):
        t1 = min(t0 + d, T)
        adj = sc.graphs[g].adjacency
        J = loop.jacobian(adj)         # the paper's right-hand side applied to the unit vectors
        y = np.random.default_rng(0).normal(size=loop.N)
        assert np.allclose(J @ y, loop.rhs(y, adj), rtol=1e-12, atol=1e-9 * np.abs(J).max())   # it is linear
        sel = np.flatnonzero((t_eval >= t0) & (t_eval < t1))
        pts = np.append(t_eval[sel], t1)
        sol = solve_ivp(lambda t, y: J @ y, (t0, t1), s, method="Radau", t_eval=pts, jac=J,
                        rtol=1e-10, atol=1e-12)
        assert sol.success, sol.message
        S[sel] = sol.y[:, :-1].T
        s, t0 = sol.y[:, -1], t1
        if t0 >= T:
            break
    return loop.errors(S)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_continuous_reference_agrees_with_the_paper_equations_integrated_by_radau(fleets, n):
    """coordinator.analysis.reference (expm of the project's generator) against the right-hand side
    written from the paper's equations in the test (unified, Case I, Case II on Examples 1,
    2, 3), integrated by Radau at rtol 1e-10, over a whole period (every graph, the empty
    one included). 1e-6 on |e| <= ~3.4e3: Radau's global error on the high-gain loop
    (eps^-nbar = 1.6e4 on Ex. 1) measured 4.2e-8 (Ex. 2: 4.7e-12, Ex. 3: 3.1e-11); the
    continuous reference's expm products are exact to ~1e-9."""
    fd = fleets[n]
    # one whole period: g1, g2, g3 and the empty graph g0 (where the continuous design grows
    # on Example 1: |e| peaks ~3.4e3 there); Radau on the high-gain loop takes ~10 s of it
    T = fd.scenario.switching.period
    assert [g for g, _ in fd.scenario.switching.sequence] == ["g1", "g2", "g3", "g0"]
    ref = continuous_reference(fd, T, 0.01)
    sel = ref["t"] < T
    paper = _paper_loop_radau(fd, T, ref["t"][sel])
    for i in ref["e"]:
        d = np.max(np.abs(ref["e"][i][sel] - paper[i]))
        print(f"example {n} agent {i}: max |e_ref - e_paper| = {d:.2e}")
        assert d < 1e-6, (i, d)


def test_ode_cross_check_on_a_grid_that_misses_switching_intervals(fleets):
    """continuous_ode on a coarse grid: (0, 6) s ends between grid points, (6, 12) s holds
    none, (12, 14) s ends on one. Each interval must start from the state at the previous
    switching instant; it must equal the exact (expm) reference at those points. Example 2
    (mild gains): Radau at rtol 1e-10 agrees with expm to ~1e-11 on it; 1e-8 leaves 1000x,
    while re-integrating an interval from a wrong state is off by O(1)."""
    fd = fleets[2]
    ref = continuous_reference(fd, 14.0, 0.01)
    idx = np.array([0, 300, 1300, 1400])
    ode = continuous_ode(fd, 14.0, ref["t"][idx], method="Radau", rtol=1e-10, atol=1e-12)
    for i in ref["e"]:
        np.testing.assert_allclose(ode["e"][i], ref["e"][i][idx], rtol=0, atol=1e-8)


def _windowed_rate(t, e, window=2.0, start=6.0, floor=1e-9):
    """Slope of log(max |e| per `window` s) from `start` until a window's peak falls below
    `floor` (round-off is ~5e-13 here, so the fit stays 2000x above it)."""
    mags = np.max(np.stack([np.max(np.abs(v), axis=1) for v in e.values()]), axis=0)
    ts, ls = [], []
    k = int(start / window)
    while (k + 1) * window <= t[-1]:
        m = mags[(t >= k * window) & (t < (k + 1) * window)].max()
        if m < floor:
            break
        ts.append((k + 0.5) * window)
        ls.append(np.log(m))
        k += 1
    assert len(ts) >= 5, ts
    return np.polyfit(ts, ls, 1)[0]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_certificate_decay_rate_matches_a_long_simulation(fleets, n):
    """Slope of log(max |e|) over 2 s windows from 6 s until 1e-9 (before round-off) against
    ln(rho)/period of the monodromy: within 2 % (README's claim). Measured with the
    speed-chosen design: 0.37 % (Ex. 1: -1.0037 vs -1.0000 /s), 1.3 %, 0.17 %. Both sides are
    deterministic, so the margin only covers the fit itself: a window's peak is not exactly
    on the slowest mode (the plant's own -1 /s here), and the window is fixed."""
    fd = fleets[n]
    cert = discrete_certificate(fd)
    run = simulate_fused(fd)
    measured = _windowed_rate(run["t"], run["e"])
    assert cert.converges
    assert abs(measured - cert.decay_rate) < 0.02 * abs(cert.decay_rate), (measured, cert.decay_rate)


def test_example1_eps_verdicts_and_simulation_agree(fleets):
    """Continuous design of Example 1: eps = 0.5 diverges, eps = 0.2 converges; a continuous
    simulation over five periods shows the same."""
    sc = fleets[1].scenario
    for eps, converges in ((0.2, True), (0.5, False)):
        fd = design_fleet(sc.with_overrides(eps=eps))
        cert = continuous_certificate(fd)
        assert cert.converges is converges
        ref = continuous_reference(fd, 100.0, 0.01)
        mags = np.max(np.stack([np.max(np.abs(e), axis=1) for e in ref["e"].values()]), axis=0)
        late, early = mags[ref["t"] >= 80].max(), mags[(ref["t"] >= 20) & (ref["t"] < 40)].max()
        assert (late < 1e-3 * early) if converges else (late > 10 * early)


def test_example1_eps_sweep_and_the_papers_dwell_time_bound(fleets):
    """docs/design.md: on the grid 0.05, 0.10, ..., 1.0 the continuous design of Example 1
    converges exactly for eps <= 0.45; eps = 0.5 diverges at +0.139 /s, eps = 0.2 converges
    at -0.301 /s; the paper's sufficient condition needs T^c/T^d >= kappa* = 1.0e6 and
    eps < 1.5e-4, against T^c/T^d = 9 (README: 1e5 times too conservative). The rates are
    ln(rho)/period of exact monodromies (measured +0.13916, -0.30098): 5e-4 is rounding
    of the printed three decimals; kappa* (1.00423e6) and the eps bound (1.5184e-4) to the
    printed two digits (1 %, 2 %)."""
    from coordinator.analysis.certify import eps_sweep
    sc = fleets[1].scenario
    grid = np.round(np.arange(0.05, 1.0001, 0.05), 4)
    verdicts = {float(e): continuous_certificate(design_fleet(sc.with_overrides(eps=float(e)))).converges
                for e in grid}
    assert verdicts == {e: e <= 0.45 for e in verdicts}
    rows = {r["eps"]: r for r in eps_sweep(fleets[1], grid=[0.2, 0.5])["grid"]}
    assert rows[0.5]["continuous_rate"] == pytest.approx(0.139, abs=5e-4) and not rows[0.5]["continuous_converges"]
    assert rows[0.2]["continuous_rate"] == pytest.approx(-0.301, abs=5e-4) and rows[0.2]["continuous_converges"]
    dw = fleets[1].dwell
    assert dw["kappa_star"] == pytest.approx(1.0e6, rel=0.01) and dw["eps_bound"] == pytest.approx(1.5e-4, rel=0.02)
    assert dw["Tc_over_Td"] == 9.0 and dw["kappa_star"] / dw["Tc_over_Td"] > 1e5 and not dw["sufficient_condition_holds"]


def test_simulate_json_document(tmp_path):
    import json
    rc, out, err = cornet("simulate", example_path(2), "--duration", "40", "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["scenario"] == "paper-example-2" and doc["steps"] == 4000 and doc["dt"] == 0.01
    for i in ("1", "2", "3"):
        a = doc["agents"][i]
        assert set(a) >= {"max_abs_e_tail", "convergence_time", "peak_abs_u"}
        assert a["convergence_time"] is not None and a["convergence_time"] < 40


def test_simulate_plot_writes_three_figures(tmp_path):
    out = tmp_path / "ex1.png"
    rc, _, err = cornet("simulate", example_path(1), "--duration", "20", "--plot", out)
    assert rc == 0, err
    for p in (out, tmp_path / "ex1-error.png", tmp_path / "ex1-logerror.png"):
        assert p.stat().st_size > 10_000


def test_dt_that_does_not_divide_the_switching_durations():
    rc, out, err = cornet("simulate", example_path(1), "--dt", "0.007")
    assert rc == 2 and "dt = 0.007 s does not divide the switching duration 6 s of graph 'g1'" in err


def test_negative_duration():
    rc, out, err = cornet("simulate", example_path(1), "--duration", "-5")
    assert rc == 2 and "--duration: '-5' is not a positive finite number" in err


def test_certify_refuses_a_non_periodic_sequence(tmp_path):
    def f(d): d["switching"]["repeat"] = False
    rc, out, err = cornet("certify", write(tmp_path, modified(1, f)))
    assert rc == 2 and "certify needs a periodic switching signal" in err and "Traceback" not in err
