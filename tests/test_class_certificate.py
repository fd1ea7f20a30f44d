"""Certificates: the block structure gives the exact monodromy; the class bound holds for
every admissible signal (checked by brute force on a small scenario) and decides like it;
a class with a diverging member is reported `diverges` with a counterexample that really
diverges when simulated; no nan in any report."""
import contextlib
import io
import itertools
import json

import numpy as np
import pytest

from coordinator.analysis.certify import class_certificate, families, paper_class, scenario_class
from coordinator.cli import main as cli_main
from shared.certificate import _normalise, _rho, _scaled_power, discrete_monodromy, log_rho_product, step_matrix
from shared.cycle_ratio import max_cycle_ratio, max_cycle_ratio_constrained
from shared.design import design_fleet
from shared.scenario import load_scenario, parse_scenario
from tests.scenario_util import example_doc, example_path, write


def _cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli_main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def _fd(switching, **time):
    d = example_doc(1)
    d["switching"] = switching
    d["time"].update(time)
    return design_fleet(parse_scenario(d))


def test_block_monodromy_equals_the_dense_one_when_the_blocks_are_distinct():
    # g3 is the chain 0 -> 1 -> 2 -> 3 and g0 empty: three one-agent blocks, three plant types
    fd = _fd({"sequence": [["g3", 3.0], ["g0", 1.0]]})
    sc = fd.scenario
    b = [fd.agents[i] for i in sc.agent_ids]
    segs = [(sc.graphs[g].adjacency, int(round(d / sc.dt))) for g, d in sc.switching.sequence]
    mono, ls = None, 0.0
    for adj, k in segs:
        Mk, lk = _scaled_power(step_matrix(b, adj, sc.delay), k)
        mono = Mk if mono is None else Mk @ mono
        mono, l2 = _normalise(mono)
        ls += lk + l2
    dense = (np.log(_rho(mono)) + ls) / 4.0
    block = discrete_monodromy(b, segs, sc.dt, sc.delay).decay_rate
    # simple eigenvalues: both are the same numbers to rounding (1e-9 1/s is ~1e-8 relative)
    assert abs(block - dense) < 1e-9, (block, dense)


def _brute_force(fd, cls, which, max_len=3):
    """The fastest-growing periodic member with up to max_len intervals, every dwell."""
    fams = families(fd, which, cls.graphs)
    ks = range(cls.kmin, cls.kmax + 1)
    best = -np.inf
    for L in range(1, max_len + 1):
        for gs in itertools.product(cls.graphs, repeat=L):
            for kk in itertools.product(ks, repeat=L):
                sig = list(zip(gs, kk))
                best = max(best, max(log_rho_product(f.maps, sig) for f in fams) / (sum(kk) * cls.dt))
    return best


def test_worst_case_bound_holds_for_every_short_admissible_signal_and_decides_like_brute_force():
    # small: dt = 0.1, dwell 2.0 .. 2.2 s (3 values), two connected graphs: 3^3 * 2^3 + ... signals
    fd = _fd({"kind": "random", "graphs": ["g1", "g3"], "dwell": [2.0, 2.2], "seed": 1}, dt=0.1)
    cls = scenario_class(fd)
    w = class_certificate(fd, cls, "exact")["worst_case"]
    brute = _brute_force(fd, cls, "exact")
    assert w["rate_bound"] >= brute - 1e-9                  # an upper bound: nothing admissible grows faster
    assert abs(w["rate_lower"] - brute) < 1e-9               # the search finds the brute-force worst member
    assert brute < 0 and w["verdict"] == "converges"


def test_a_diverging_class_is_found_diverging_like_brute_force():
    # emulating the continuous design at dt = 0.1 is unstable for these signals
    fd = _fd({"kind": "random", "graphs": ["g1", "g3"], "dwell": [0.3, 0.5], "seed": 1}, dt=0.1,
             discretization="emulate")
    cls = scenario_class(fd)
    w = class_certificate(fd, cls, "emulate")["worst_case"]
    brute = _brute_force(fd, cls, "emulate")
    assert brute > 0 and w["verdict"] == "diverges"
    assert w["rate_bound"] >= brute - 1e-9 and abs(w["rate_lower"] - brute) < 1e-9


def test_counterexample_of_a_diverging_class_really_diverges_when_simulated(tmp_path):
    d = example_doc(1)
    d["time"]["discretization"] = "emulate"          # Example 1 emulated at dt = 0.01 grows on g0
    d["time"]["duration"] = 12.0
    d["switching"] = {"kind": "markov", "graphs": ["g1", "g2", "g3", "g0"], "dwell": [1.0, 2.0], "initial": "g1",
                      "P": [[0, 0.6, 0.3, 0.1], [0.3, 0, 0.6, 0.1], [0.6, 0.3, 0, 0.1], [1, 0, 0, 0]], "seed": 2}
    path = write(tmp_path, d)
    ce = tmp_path / "ce.csv"
    rc, out, err = _cli("certify", path, "--json", "--samples", "4", "--counterexample", ce)
    assert rc == 0, err
    doc = json.loads(out)
    w = doc["worst_case"]
    assert w["verdict"] == "diverges" and w["counterexample"] == str(ce) and w["rate_lower"] > 1.0
    assert set(doc) >= {"class", "worst_case", "sampled", "paper"} and doc["sampled"]["n"] == 4
    # simulate it over a horizon where the worst member grows by e^20, short enough to stay finite
    T = min(12.0, 20.0 / w["rate_lower"])
    horizon = max(1.0, round(T, 2))
    # --force: the design check certifies the trace's last graph diverging and would refuse it
    rc, out, err = _cli("simulate", path, "--switching-trace", ce, "--duration", horizon, "--json", "--force")
    assert rc == 0, err
    agents = json.loads(out)["agents"]
    tails = [a["max_abs_e_tail"] for a in agents.values()]
    # e^20 = 5e8 expected; 1e3 leaves 5e5 for the transient and for an initial error that is
    # not aligned with the growing mode
    assert all(t is not None for t in tails) and max(tails) > 1e3, (agents, horizon)


def test_no_nan_in_any_report_and_no_empty_graph_said_so(tmp_path):
    d = example_doc(1)
    d["graph"] = [g for g in d["graph"] if g["name"] != "g0"]
    d["switching"] = {"sequence": [["g1", 2.0], ["g3", 2.0]]}
    path = write(tmp_path, d)
    rc, out, err = _cli("certify", path)
    assert rc == 0 and "no empty graph" in out and "nan" not in out.lower(), out + err
    rc, out, err = _cli("certify", path, "--json")
    doc = json.loads(out)
    assert doc["empty_graph_growth_rate"]["exact"] is None and "NaN" not in out
    rc, out, err = _cli("certify", path, "--dwell-min", "2", "--json", "--samples", "0")
    assert rc == 0 and "NaN" not in out, err


def test_sampled_exponent_of_a_one_graph_class_is_its_exact_rate():
    # every member is g1 for ever: the top Lyapunov exponent is ln rho(M_g1) / dt exactly
    fd = _fd({"kind": "random", "graphs": ["g1"], "dwell": [1.0, 1.0], "seed": 3}, duration=60.0)
    cls = scenario_class(fd)
    r = class_certificate(fd, cls, "exact", samples=3)
    exact = max(np.log(_rho(f.maps["g1"])) for f in families(fd, "exact", ["g1"])) / fd.scenario.dt
    # the norm-growth estimator over [30 s, 60 s] is off by the ratio of polynomial factors
    # of the product's norm, ln(60/30)^(j-1)/30 for a Jordan block of size j (<= 0.03 here)
    assert abs(r["sampled"]["rate_mean"] - exact) < 0.03, (r["sampled"], exact)


def test_max_cycle_ratio_with_a_share_constraint_is_the_linear_program_optimum():
    A = np.array
    # nodes a, b; edges a->a (-1), a->b (5, empty), b->a (-3), b->b (4, empty); unit times
    W = [[A([-1.0]), A([5.0])], [A([-3.0]), A([4.0])]]
    T = [[A([1.0]), A([1.0])], [A([1.0]), A([1.0])]]
    E = [[A([0.0]), A([1.0])], [A([0.0]), A([1.0])]]
    assert abs(max_cycle_ratio(W, T) - 4.0) < 1e-8           # b -> b for ever
    # share <= 1/2: the best circulation mixes a->a and b->b equally: (4 - 1) / 2
    assert abs(max_cycle_ratio_constrained(W, T, E, 0.5)[0] - 1.5) < 1e-5


def _brute_force_shared(fams, cls, max_len=2):
    """The fastest-growing periodic member of up to max_len intervals over every dwell
    kmin .. kmax at the sampling step, the class's empty-share bound respected."""
    ks = range(cls.kmin, cls.kmax + 1)
    best = -np.inf
    for L in range(1, max_len + 1):
        for gs in itertools.product(range(len(cls.graphs)), repeat=L):
            for kk in itertools.product(ks, repeat=L):
                emp = sum(k for g, k in zip(gs, kk) if cls.empty[g])
                if emp > cls.max_empty_share * sum(kk) + 1e-12:
                    continue
                sig = [(cls.graphs[g], k) for g, k in zip(gs, kk)]
                best = max(best, max(log_rho_product(f.maps, sig) for f in fams) / (sum(kk) * cls.dt))
    return best


def test_worst_member_search_at_the_sampling_step_finds_the_brute_force_worst_member():
    """dt = 0.1 s, dwell 0.2 .. 1.0 s (9 lengths), g1 and the empty graph, empty share <= 0.8:
    the dwell grid alone (4 lengths, share-tight) misses the worst member of the continuous
    design (g1 2 steps, g0 6 steps; the grid has 2, 5, 7, 10 steps); the search at the
    sampling step from the grid's best members finds it, and the exact design's too."""
    from shared.class_certificate import worst_case_lower
    fd = _fd({"kind": "random", "graphs": ["g1", "g0"], "dwell": [0.2, 1.0], "seed": 1}, dt=0.1)
    cls = scenario_class(fd, empty_share=0.8)
    for which in ("continuous", "exact"):
        fams = families(fd, which, cls.graphs)
        brute = _brute_force_shared(fams, cls)
        found = worst_case_lower(fams, cls, max_len=2)
        # the member found is admissible and its rate exact: never above brute force; equal to
        # it up to the rounding of two monodromies (1e-9 1/s)
        assert found["rate"] <= brute + 1e-9 and abs(found["rate"] - brute) < 1e-9, (which, found, brute)
        if which == "continuous":
            grid = worst_case_lower(fams, cls, max_len=2, refine=0)
            assert grid["rate"] < brute - 1e-3, grid          # what the grid alone reported


def test_example_1_short_dwell_class_diverges_and_its_counterexample_replays_to_growth(tmp_path):
    """Issue 24's must-show: Example 1, dwell >= 0.2 s, empty share <= 0.8, the executed (exact)
    design: 'diverges' with a counterexample growing at >= +0.015 /s, which `cornet simulate
    --switching-trace` replays through the scenario's own executed design (observer decay and
    network weight as `cornet design` chooses them, not re-chosen for the trace) to growth at
    the certified member's rate."""
    path = example_doc(1)
    path = write(tmp_path, path)
    ce = tmp_path / "ce.csv"
    rc, out, err = _cli("certify", path, "--dwell-min", "0.2", "--empty-share", "0.8", "--json",
                        "--counterexample", ce)
    assert rc == 0, err
    w = json.loads(out)["worst_case"]
    assert w["verdict"] == "diverges" and w["rate_lower"] >= 0.015 and w["counterexample"] == str(ce), w
    assert w["rate_bound"] >= w["rate_lower"]
    design = design_fleet(parse_scenario(example_doc(1))).choices
    tails = {}
    for T in (20.0, 40.0):
        rc, out, err = _cli("simulate", path, "--switching-trace", ce, "--duration", T, "--json", "--force")
        assert rc == 0, err
        doc = json.loads(out)
        for k in ("observer_decay", "network_weight"):
            assert doc["observer_choices"][k]["value"] == design[k]["value"], (k, doc["observer_choices"][k])
        tails[T] = max(a["max_abs_e_tail"] for a in doc["agents"].values())
    # the largest |e| over the last 10 % of each run: its growth between 20 s and 40 s is the
    # member's rate up to the polynomial factor and the phase inside a period (< 0.1 /s here:
    # the period is 1.6 s and the factor ln(40/20)/20 = 0.035 /s)
    measured = np.log(tails[40.0] / tails[20.0]) / 20.0
    assert abs(measured - w["rate_lower"]) < 0.1, (measured, w["rate_lower"], tails)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_readme_class_row_this_tool_certifies_tau_10_s_share_0_3_and_lemma_3_no_cell_of_the_grid(n):
    """README's class-certificate row, asserted: the executed design of each paper example is
    certified for every signal with dwell >= 10 s and empty share <= 0.3; the paper's Lemma 3
    certifies not even the grid's most favourable cell (tau = 10 s, s = 0: a longer dwell
    and a smaller share only help its condition), so no cell of bench/class_table.py's grid
    (tau 1, 2, 5, 10 s x s 0 .. 0.5)."""
    fd = design_fleet(load_scenario(example_path(n)))
    cls = scenario_class(fd, dwell_min=10.0, empty_share=0.3)
    assert class_certificate(fd, cls, "exact")["worst_case"]["verdict"] == "converges"
    best = paper_class(fd, scenario_class(fd, dwell_min=10.0, empty_share=0.0))
    assert not best["holds"] and best["verdict"] == "not certified", best
