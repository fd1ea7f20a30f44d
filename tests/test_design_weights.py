"""A design that holds for any edge weights and in-degrees, [observer] values chosen when
absent, refusal of designs certified not to converge, and clean stops of diverging runs."""
import json

import numpy as np
import pytest

from agent.step import AgentStep
from coordinator.analysis.certify import experienced_certificate
from coordinator.analysis.simulate import simulate, simulate_network
from scenario_util import example_path, modified, write
from shared.design import EPS_GRID, THETA_MARGIN, design_fleet
from shared.faults import parse_faults
from shared.scenario import parse_scenario
from test_design_bad_input import cornet

WEIGHTS = (0.01, 0.1, 1.0, 10.0, 100.0)


def weighted(n: int, weight_of, delay: int = 0) -> dict:
    """Example n with edge e of graph g weighted weight_of(g, e); theta left to the design
    (the file's theta is above the bound of graphs with small weights)."""
    def f(d):
        for g, graph in enumerate(d["graph"]):
            graph["edges"] = [[p, c, weight_of(g, e)] for e, (p, c, *_) in enumerate(graph["edges"])]
        del d["observer"]["theta"]
        d["time"]["delay"] = delay
    return modified(n, f)


def uniform(s):
    return lambda g, e: s


def mixed(offset):
    """Every graph mixes weights from 0.01 to 100 (edge by edge, shifted per graph)."""
    return lambda g, e: WEIGHTS[(offset + g + e) % len(WEIGHTS)]


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_any_weights_regulate_exactly_at_the_samples(n, delay):
    """Weights 0.01 .. 100, uniform and mixed within each graph: the executed design is
    certified to converge and max |e_i| over the samples of the last period (180-200 s) is
    below 1e-10 (at unit weights it is ~1e-12, round-off of O(1) states; the worst mixed
    certificate here is rho ~0.05 per 20 s, so 9 periods leave > 1e-10 of margin)."""
    cases = [("uniform", s, uniform(s)) for s in WEIGHTS] + [("mixed", o, mixed(o)) for o in range(len(WEIGHTS))]
    for kind, s, fn in cases:
        fd = design_fleet(parse_scenario(weighted(n, fn, delay)))
        assert fd.certificate.converges, (kind, s, fd.certificate)
        res = simulate_network(fd)
        assert res.stopped is None and res.steps == 20000
        worst = res.max_abs_e_over(180.0)
        assert worst < 1e-10, (kind, s, worst, fd.certificate.rho)


def test_uniform_weight_scaling_leaves_the_executed_system_unchanged():
    """The innovation is divided by the in-degree, so multiplying every weight by c changes
    nothing but rounding: errors of Example 1 at weights 100 and 0.01 equal those at 1
    (tolerance: rounding of O(10) values over 4000 steps)."""
    fds = [design_fleet(parse_scenario(weighted(1, uniform(s)))) for s in (1.0, 100.0, 0.01)]
    # README's weights row: the certificate's rho per period is the same whatever the
    # scaling (2.06e-9 per 20 s on Example 1: the -1.0 /s the design chooses)
    for fd in fds[1:]:
        assert fd.certificate.rho == pytest.approx(fds[0].certificate.rho, rel=1e-6), (fd.certificate, fds[0].certificate)
    assert fds[0].certificate.rho < 1e-8
    runs = [simulate_network(fd, steps=4000) for fd in fds]
    for r in runs[1:]:
        for i in r.ids:
            np.testing.assert_allclose(r.e[i], runs[0].e[i], atol=1e-9)


def test_issue_weights_one_graph_by_tens_another_small():
    """The issue's case: one connected graph's weights x50 (in-degrees ~100), another's
    0.05. Before normalisation the exact design diverged (rho ~1e90); now it converges."""
    def fn(g, e):
        return {0: 50.0, 1: 0.05}.get(g, 1.0)
    fd = design_fleet(parse_scenario(weighted(1, fn)))
    assert fd.certificate.converges and fd.certificate.rho < 0.05


def test_step_gain_is_normalised_by_the_in_degree_heard():
    """AgentStep: the correction with neighbour weights (a, b) equals that with (c a, c b),
    and a neighbour that is absent (a fault) leaves the others' average (in-degree = the sum
    of the weights actually heard)."""
    fd = design_fleet(parse_scenario(weighted(1, uniform(1.0))))
    b = fd.agents[1]
    rng = np.random.default_rng(3)
    z0, ys, yd = rng.normal(size=b.nz), rng.normal(size=b.p1), rng.normal(size=b.p2)
    r_nb = rng.normal(size=(2, b.p2))

    def step(weights, count):
        st = AgentStep(b)
        st.z[:] = z0
        st.observe(0, ys, yd)
        st.advance(count, np.array(weights, dtype=float), r_nb)
        return st.z.copy()
    # same operations on scaled inputs: equal to rounding of the division by the degree
    np.testing.assert_allclose(step([0.01, 0.03], 2), step([100.0, 300.0], 2), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(step([0.01, 0.03], 1), step([7.0, 0.0], 1), rtol=1e-12, atol=1e-12)


def test_every_single_link_drop_for_good_converges_with_mixed_weights():
    """Faults leave any in-degree: with mixed weights, dropping any one link of Example 1
    for good leaves a signal the certificate shows converging whenever some graph of the
    period still has a spanning tree from the leader (here the drops 2 -> 1 and 3 -> 2, which
    leave agents 1 and 2 with one neighbour less in g1 and g2); the others cut an agent off
    for good and are certified not to converge."""
    fd = design_fleet(parse_scenario(weighted(1, mixed(2))))
    links = sorted({(int(p), int(c)) for g in fd.scenario.raw["graph"] for p, c, _ in g["edges"]})
    assert len(links) >= 5
    converging = set()
    for src, dst in links:
        plan = parse_faults([{"kind": "drop_link", "from": src, "to": dst, "start": 0.0}],
                            fd.scenario.agent_ids, fd.scenario.dt)
        cert = experienced_certificate(fd, plan, 100)
        assert cert["converges"] is cert["asymptotic_signal_has_spanning_tree"], (src, dst, cert)
        if cert["converges"]:
            converging.add((src, dst))
            assert cert["rho"] < 0.5, (src, dst, cert)
    assert converging == {(2, 1), (3, 2)}


def test_scenario_without_observer_is_designed_and_converges(tmp_path):
    """No [observer] table: theta is THETA_MARGIN x its bound, eps the grid value with the
    best certified continuous decay; the report says so; the executed design regulates."""
    def f(d): del d["observer"]
    path = write(tmp_path, modified(1, f))
    rc, out, err = cornet("design", path, "--json")
    assert rc == 0, err
    doc = json.loads(out)
    ch = doc["observer_choices"]
    bound = min(g["min_re_eig_L"] for g in doc["graphs"].values() if g["spanning_tree"])
    assert ch["theta"]["chosen"] and abs(ch["theta"]["value"] - THETA_MARGIN * bound) < 1e-12
    assert ch["eps"]["chosen"] and ch["eps"]["value"] in EPS_GRID and "decay" in ch["eps"]["reason"]
    best = min(r["continuous_decay_rate"] for r in ch["eps"]["sweep"])
    assert ch["eps"]["continuous_decay_rate"] <= best + 0.01 * abs(best) and best < 0
    assert doc["eps"] == ch["eps"]["value"] and doc["theta"] == ch["theta"]["value"]
    for n in (2, 3):
        def g(d): d["observer"] = {"eps": "auto", "theta": "auto"}
        fd = design_fleet(parse_scenario(modified(n, g)))
        assert fd.choices["eps"]["chosen"] and fd.choices["theta"]["chosen"]
        assert simulate_network(fd).max_abs_e_over(180.0) < 1e-10


def test_design_certified_not_to_converge_is_refused(tmp_path):
    """Example 1 emulated at 10 ms diverges (rho ~1e304): design, simulate and run refuse with
    exit 2 and one message naming the system, rho, the decay rate and what to change (run:
    before any process starts)."""
    for cmd in ("design", "simulate", "run"):
        rc, out, err = cornet(cmd, example_path(1), "--discretization", "emulate", "--json")
        assert rc == 2, (cmd, rc, err)
        assert err.count("\n") == 1 and "Traceback" not in err, err
        for needle in ("emulate, dt = 0.01 s", "rho = 1.0", "decay rate +", 'discretization = "exact"', "--force"):
            assert needle in err, (needle, err)
    rc, out, err = cornet("design", example_path(1), "--discretization", "emulate", "--force")
    assert rc == 0 and "[FAIL] executed fixed-step system certified" in out


@pytest.mark.parametrize("path", [[], ["--agent-path"]])
def test_diverging_forced_simulation_stops_with_exit_3_and_no_warnings(path):
    """--force runs the diverging design; it stops at the first non-finite value: exit 3,
    one line on stderr (no numpy RuntimeWarning), and the JSON names agent and step. Both
    paths stop at the same step (the same maps; overflow is reached at the same step)."""
    rc, out, err = cornet("simulate", example_path(1), "--discretization", "emulate", "--force", "--json", *path)
    assert rc == 3, (rc, err)
    assert "Warning" not in err and err.count("\n") == 1, err
    doc = json.loads(out)
    dv = doc["diverged"]
    assert dv["agent"] == 2 and dv["step"] == 506 and doc["steps"] == 506
    assert "step 506" in err and "does not converge" in err and doc["certificate"]["converges"] is False


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_fused_result_equals_per_agent_result(n, delay):
    """simulate_network (the default of `cornet simulate`) and simulate (--agent-path) give
    the same SimResult to rounding: every recorded quantity, the graph of every step
    (tolerance: rounding of O(10)-sized values summed in another order over 3000 steps)."""
    sc = parse_scenario(modified(n, lambda d: d["time"].update(delay=delay)))
    fd = design_fleet(sc)
    a, b = simulate(fd, steps=3000), simulate_network(fd, steps=3000)
    assert a.graph == b.graph and a.steps == b.steps == 3000 and b.path == "fused"
    for q in ("e", "u", "x", "w", "z", "y_d", "yhat", "y_s"):
        for i in a.ids:
            np.testing.assert_allclose(getattr(b, q)[i], getattr(a, q)[i], atol=1e-10, err_msg=q)
    np.testing.assert_allclose(b.x0, a.x0, atol=1e-12)
    np.testing.assert_allclose(b.y0, a.y0, atol=1e-12)


def unstable_unseen(lam: float, empty: float, duration: float = 200.0) -> dict:
    """Example 1 with agent 2's unseen plant mode made unstable (eigenvalue lam, invisible to
    its y_s) and the empty graph taking `empty` seconds of every 20 s period."""
    def f(d):
        d["agent"][1]["A"] = [[1, 0], [0, lam]]
        del d["agent"][1]["F"]
        c = round((20.0 - empty) / 3, 6)
        d["switching"] = {"sequence": [["g1", c], ["g2", c], ["g3", c], ["g0", empty]]}
        d["time"]["duration"] = duration
    return modified(1, f)


def test_observer_speed_chosen_by_the_certificate_when_the_unit_gains_cannot_converge():
    """Unseen mode +0.6 /s, 8.6 s empty per period: the plain Kalman gains (decay 0, unit
    weight) are certified not to converge (rate > 0, the first pair tried); the design tries
    faster observers until one reaches the plant's own floor max Re eig(A_i + B_i F_i) (to
    0.1 %, RATE_FLOOR_TOL), says so, and a 600 s run falls from ~65 to the round-off floor
    (~1e-10 of the transient's size)."""
    fd = design_fleet(parse_scenario(unstable_unseen(0.6, 8.6, 600.0)))
    ch = fd.choices["observer_decay"]
    assert ch["chosen"] and ch["tried"][0]["alpha"] == 0.0 and ch["tried"][0]["network_weight"] == 1.0
    assert ch["tried"][0]["decay_rate"] > 0.0 and ch["value"] > 0.0
    floor = fd.rates["plant_floor"]
    assert fd.certificate.converges and fd.rates["executed"] <= floor + 1e-3 * abs(floor)
    assert "plant's own floor" in ch["reason"]
    res = simulate_network(fd)
    assert res.max_abs_e_over(0.0, 20.0) > 10.0 and res.max_abs_e_over(580.0) < 1e-9


def test_exact_design_that_no_observer_speed_saves_is_refused(tmp_path):
    """Unseen mode +0.8 /s, 17 s empty per period: the error grows by e^13.6 while the graph
    is empty and no observer decay / network weight tried recovers it in 3 s (best rho ~270
    per period); cornet design refuses with exit 2 and the numbers."""
    rc, out, err = cornet("design", write(tmp_path, unstable_unseen(0.8, 17.0)))
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for needle in ("exact, dt = 0.01 s, delay 0", "rho = 27", "decay rate +0.2", "no observer decay and network weight",
                   "spanning tree more of each period"):
        assert needle in err, (needle, err)


def test_recording_and_figures_on_either_path(tmp_path):
    """--rrd and --plot work on the fused path and on --agent-path, and both report the same
    metrics (to rounding: max |e| over the tail of a 5 s run agrees to 1e-9 relative)."""
    docs = {}
    for name, extra in (("fused", []), ("agent", ["--agent-path"])):
        rrd, png = tmp_path / f"{name}.rrd", tmp_path / f"{name}.png"
        rc, out, err = cornet("simulate", example_path(2), "--duration", "5", "--json", "--rrd", rrd, "--plot", png,
                              *extra)
        assert rc == 0, err
        docs[name] = json.loads(out)
        assert docs[name]["path"] == name and rrd.stat().st_size > 10_000
        for p in (png, tmp_path / f"{name}-error.png", tmp_path / f"{name}-logerror.png"):
            assert p.stat().st_size > 10_000
    for i, m in docs["fused"]["agents"].items():
        ref = docs["agent"]["agents"][i]["max_abs_e_tail"]
        assert abs(m["max_abs_e_tail"] - ref) <= 1e-9 * ref
