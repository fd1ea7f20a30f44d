"""The reference simulator, the fused path, the continuous reference and the certificate."""
import numpy as np
import pytest

from scenario_util import example_path, modified, write
from shared.design import design_fleet
from shared.scenario import load_scenario

from coordinator.certify import continuous_certificate, discrete_certificate
from coordinator.reference import continuous_ode, continuous_reference, simulate_fused
from coordinator.simulate import simulate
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


@pytest.mark.parametrize("n", [1, 2, 3])
def test_continuous_reference_agrees_with_radau(fleets, n):
    fd = fleets[n]
    T = 8.0                        # covers the g1 -> g2 switch at 6 s; Radau is slow on the high-gain loop
    ref = continuous_reference(fd, T, 0.01)
    ode = continuous_ode(fd, T, ref["t"], method="Radau", rtol=1e-10, atol=1e-12)
    for i in ref["e"]:
        assert np.max(np.abs(ref["e"][i] - ode["e"][i])) < 1e-6


def _per_period_rate(t, e, P, p0, p1):
    mags = np.max(np.stack([np.max(np.abs(v), axis=1) for v in e.values()]), axis=0)
    peaks = [mags[(t >= k * P) & (t < (k + 1) * P)].max() for k in range(p0, p1)]
    return np.polyfit(np.arange(p0, p1) * P, np.log(peaks), 1)[0]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_certificate_decay_rate_matches_a_long_simulation(fleets, n):
    """Slope of log(max |e| per period) over periods 1-4 (before round-off, ~1e-12, is
    reached) against ln(rho)/period of the monodromy: within 10 %."""
    fd = fleets[n]
    cert = discrete_certificate(fd)
    run = simulate_fused(fd)
    measured = _per_period_rate(run["t"], run["e"], fd.scenario.switching.period, 1, 5)
    assert cert.converges
    assert abs(measured - cert.decay_rate) < 0.1 * abs(cert.decay_rate)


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
