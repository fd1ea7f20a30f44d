"""The sampled-data ("exact") design: e_i regulated to round-off at the samples."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from scenario_util import example_path
from shared.bundle import AgentBundle
from shared.design import _bundles, design_fleet
from shared.scenario import load_scenario

from agent.step import AgentStep
from coordinator.analysis.certify import critical_empty_share, discrete_certificate, empty_graph_growth
from coordinator.analysis.reference import simulate_fused
from coordinator.analysis.simulate import simulate


def _fleet(n, dt, delay, disc="exact"):
    sc = load_scenario(example_path(n)).with_overrides(dt=dt, delay=delay, discretization=disc)
    return design_fleet(sc)


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("delay", [0, 1])
def test_exact_regulation_at_the_samples_dt_10ms(n, delay):
    """The per-agent path (the code the agents run) over 200 s: round-off at the samples.
    Measured max |e_i| over [180, 200] s: 7.4e-13 / 5.7e-13 (Ex. 1, delay 0 / 1), 3.0e-14 /
    2.9e-14 (Ex. 2), 1.9e-13 / 1.9e-13 (Ex. 3). The bound 5e-12 is 7x the largest: the floor
    is round-off of O(10) values through these maps, and another BLAS (summation order)
    moves it by a small factor, never by orders of magnitude; an O(dt) regulation error
    (the emulated design's 7e-3 on Ex. 2) is 1e9 times larger."""
    fd = _fleet(n, 0.01, delay)
    res = simulate(fd, keep_states=False)
    assert res.max_abs_e_over(180.0) < 5e-12
    assert discrete_certificate(fd).rho < 1


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("delay", [0, 1])
def test_exact_regulation_at_the_samples_dt_1ms(n, delay):
    """200,000 steps: the fused path (tested equal to the per-agent path) keeps CI fast.
    Measured max |e_i| over [180, 200] s: 4.8e-12 / 3.7e-12 (Ex. 1, delay 0 / 1), 1.1e-13 /
    1.3e-13 (Ex. 2), 5.1e-13 / 5.1e-13 (Ex. 3); bound 2e-11, 4x the largest (as above; ten
    times the steps of the 10 ms test accumulate more round-off)."""
    fd = _fleet(n, 0.001, delay)
    run = simulate_fused(fd)
    tail = run["t"] >= 180.0
    assert max(np.abs(e[tail]).max() for e in run["e"].values()) < 2e-11
    assert discrete_certificate(fd).rho < 1


@pytest.mark.parametrize("n", [1, 2, 3])
def test_empty_graph_does_not_grow_the_error(n):
    """While the graph is empty, the part each agent cannot see evolves with the exosystem
    model (rotation / constants here): the closed-loop error does not grow."""
    fd = _fleet(n, 0.01, 0)
    assert empty_graph_growth(fd, "exact") <= 1e-9
    assert empty_graph_growth(fd, "continuous") > 0.5 or n == 2     # the continuous design grows (+0.7/s on Ex. 1)


@pytest.mark.parametrize("n,share", [(1, 0.965), (2, 0.999), (3, 0.965)])
def test_exact_design_tolerates_this_empty_share_of_each_20_s_period(n, share):
    """README / docs/design.md: the chosen exact design (observer decay chosen for speed)
    converges with the empty graph taking up to ~97 % of each 20 s period (measured 97.17 %,
    99.9 %, 97.17 %; bisection to tol = 0.005 below the true share, hence 0.965), and the
    gentlest gains (decay 0, unit weight) tolerate >= 99.9 %: the price of the speed.
    critical_empty_share certifies 0.999 itself first (exact monodromy) and returns it when
    that holds."""
    fd = _fleet(n, 0.01, 0)
    assert critical_empty_share(fd, "exact") >= share
    gentle, _ = _bundles(fd.scenario, "exact", fd.continuous, 1.0, 0.0)
    assert critical_empty_share(dataclasses.replace(fd, agents=gentle), "exact") == 0.999


@pytest.mark.parametrize("n,share", [(1, 0.261), (2, 0.999), (3, 0.402)])
def test_continuous_design_tolerates_this_empty_share(n, share):
    """README: the continuous design tolerates 26 %, >= 99.9 %, 40 % empty time. Bisection
    to tol = 0.005 of the exact certificate: the result is within 0.005 below the true
    share; measured 0.2615 / 0.999 / 0.402."""
    fd = _fleet(n, 0.01, 0)
    got = critical_empty_share(fd, "continuous")
    assert share - 0.006 <= got <= share + 0.006, got


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_continuous_design_emulated_at_the_step_diverges_on_example_1(dt):
    """README: the continuous design run at 10 ms diverges on Example 1 (docs/design.md: also
    at 1 ms). The monodromy of the emulated fixed-step maps: measured rho 1e304 (10 ms),
    2.8e76 (1 ms); rho > 1e6 means |e| grows a millionfold per 20 s period."""
    sc = load_scenario(example_path(1)).with_overrides(dt=dt, discretization="emulate")
    assert discrete_certificate(design_fleet(sc)).rho > 1e6


def _scalar_bundle(delay):
    """A 1-state observer with identity maps, to see exactly which values advance() uses."""
    z = lambda *s: np.zeros(s)
    one = np.ones((1, 1, 1))
    return AgentBundle(agent_id=1, dt=0.1, delay=delay, discretization="exact", own_ref="residual",
                       Ad=np.eye(1), Bd=z(1, 1), Sd=z(0, 0), Cs=z(1, 1), Cw=z(1, 0), Cd=np.eye(1), Ds=np.eye(1),
                       Dw=z(1, 0), D0=np.eye(1), x_init=z(1), w_init=z(0), degrees=np.array([0.0]),
                       Phi=z(1, 1, 1), Gamma=z(1, 1, 1), Gs=z(1, 1, 1), Gd=one, Ku=z(1, 1), Hd=z(1, 1), W=np.eye(1),
                       E=np.eye(1))


def test_delayed_innovation_pairs_own_and_neighbour_values_of_the_same_step():
    """With delay 1, z[k+1] = Gd * nu[k-1] and nu[k-1] = a (r_i[k-1] - r_j[k-1]): the own
    residual must be the one of step k-1, not of step k (mixing steps leaves an O(dt) error)."""
    st = AgentStep(_scalar_bundle(delay=1))
    w = np.array([2.0]); r = np.zeros((1, 1))
    st.observe(0, np.zeros(1), np.array([5.0]))       # r_i[0] = 5 (Hd = 0)
    st.advance(0, w, r)
    st.observe(1, np.zeros(1), np.array([7.0]))       # r_i[1] = 7
    r[0, 0] = 1.0                                      # r_j[0] = 1
    st.advance(1, w, r)
    assert st.z[0] == pytest.approx(2.0 * (5.0 - 1.0))   # not 2 * (7 - 1)


def test_same_step_innovation_without_delay():
    st = AgentStep(_scalar_bundle(delay=0))
    w = np.array([2.0]); r = np.array([[1.0]])
    st.observe(0, np.zeros(1), np.array([5.0]))
    st.advance(1, w, r)
    assert st.z[0] == pytest.approx(8.0)


def test_predicting_skipped_steps_keeps_the_estimate_error_on_the_model():
    """An agent that misses steps (overrun, pause) propagates its model with u held: the
    estimate error then evolves by the exact sampled model, e+ = Abar_d e, instead of
    opening a gap the network must close (the plant and exosystems moved on meanwhile)."""
    from agent.plant import LeaderStep, SimulatedPlant
    fd = _fleet(1, 0.01, 0)
    res = simulate(fd, steps=8000)                             # converged: estimate error ~1e-9
    b = fd.agents[2]
    st = AgentStep(b)
    st.z[:] = res.z[2][-1]
    pl = SimulatedPlant(b)
    pl.x[:] = res.x[2][-1]; pl.w[:] = res.w[2][-1]
    ld = LeaderStep(fd.leader)
    ld.x0[:] = res.x0[-1]
    st.observe(0, np.zeros(b.p1), np.zeros(b.p2))            # u = Ku z, as in the loop
    err = lambda: b.W @ np.concatenate([pl.x, pl.w, ld.x0]) - b.E @ st.z
    e0 = err()
    n = 100                                                    # a 1 s pause at dt = 10 ms
    for _ in range(n):
        pl.actuate(st.u); st.predict(); ld.advance()
    np.testing.assert_allclose(err(), np.linalg.matrix_power(b.Phi_open, n) @ e0, atol=1e-9)
    # without the prediction the observer would stand still: a gap of the size of the motion
    assert np.linalg.norm(b.W @ np.concatenate([pl.x, pl.w, ld.x0]) - b.E @ res.z[2][-1]) > 10 * np.linalg.norm(err())


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_zoh_equals_scipy_cont2discrete(n, dt):
    """shared.linalg.zoh against scipy.signal.cont2discrete (method "zoh") for every plant
    (A_i, B_i) and every reduced model (Abar_i, Bbar_i) the exact design discretises, and the
    bundles' Ad, Bd. Both are expm of [[A, B], [0, 0]] dt computed independently: agreement
    to a few ulps of entries of size <= ~1 (1e-13)."""
    from scipy.signal import cont2discrete
    from shared.linalg import zoh
    fd = _fleet(n, dt, 0)
    for a in fd.scenario.agents:
        red = fd.continuous[a.id].reduction
        for A, B in ((a.A, a.B), (red.Abar, red.Bbar)):
            Ad, Bd = zoh(A, B, dt)
            Ad_ref, Bd_ref, *_ = cont2discrete((A, B, np.eye(A.shape[0]), np.zeros_like(B)), dt, method="zoh")
            np.testing.assert_allclose(Ad, Ad_ref, rtol=0, atol=1e-13)
            np.testing.assert_allclose(Bd, Bd_ref, rtol=0, atol=1e-13)
        Ad_ref, Bd_ref, *_ = cont2discrete((a.A, a.B, np.eye(a.n), np.zeros_like(a.B)), dt, method="zoh")
        np.testing.assert_allclose(fd.agents[a.id].Ad, Ad_ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(fd.agents[a.id].Bd, Bd_ref, rtol=0, atol=1e-13)


def test_simulated_plant_equals_the_continuous_plant_under_held_u():
    """The ground-truth plant the agents step (agent 2 of Example 1, unstable: eigenvalue +1)
    driven by the simulator's own u for 300 steps (3 s, across the transient), against
    x' = A x + B u integrated by solve_ivp (DOP853, rtol 1e-12) with u held over each step.
    |x| reaches 14 here; measured max difference 8.7e-13 (the integrator's error): 1e-9
    is a margin of 1000, while an Euler step is off by 0.46 (measured)."""
    from scipy.integrate import solve_ivp
    from agent.plant import SimulatedPlant
    fd = _fleet(1, 0.01, 0)
    steps = 300
    res = simulate(fd, steps=steps)
    a, b = fd.scenario.agents[1], fd.agents[2]
    plant = SimulatedPlant(b)
    x = np.array(a.x_init, float)
    for k in range(steps - 1):
        u = res.u[2][k]
        plant.actuate(u)
        sol = solve_ivp(lambda t, y: a.A @ y + a.B @ u, (0.0, b.dt), x, method="DOP853", rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
        np.testing.assert_allclose(plant.x, x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.x[2][k + 1], x, rtol=0, atol=1e-9)


SCENARIO_FILES = sorted(str(p.name) for p in (Path(__file__).resolve().parents[1] / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("name", SCENARIO_FILES)
def test_executed_design_decays_at_least_as_fast_as_the_continuous_one(name, delay):
    """Every fleet of scenarios/, delay 0 and 1: the certified decay rate of the executed
    closed loop over one period is at least the continuous design's (ratio executed /
    continuous >= 1), because the observer speed is chosen until the executed loop reaches
    the plant's own floor max Re eig(A_i + B_i F_i), which bounds every design (the plant's
    closed loop is a diagonal block of both). Measured ratios: 3.32, 1.0000002, 3.64 (Ex. 1-3),
    1.09 (MuJoCo sliders). Tolerance: Example 2's continuous design sits on the same floor
    (-0.99999984 /s), so the ratio there is 1 to the rounding of a monodromy of rho ~2e-9
    over 20 s, 1e-6; the executed rate must be on the floor to RATE_FLOOR_TOL (0.1 %)."""
    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / name).with_overrides(delay=delay)
    fd = design_fleet(sc)
    r = fd.rates
    assert r["certified"] and r["continuous"] < 0
    assert r["ratio"] >= 1.0 - 1e-6, r
    assert r["executed"] <= r["plant_floor"] * (1 - 1e-3), r
    assert r["executed"] == pytest.approx(fd.certificate.decay_rate, abs=1e-12)
