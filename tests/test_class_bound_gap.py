"""How close the class bound comes to the truth (issue 24): against a brute-force enumeration
of switching sequences on a small fleet, at Example 1's dwell >= 10 s, share <= 0.3 class, and
whether a small positive rate of a member is growth or rounding."""
import itertools

import numpy as np
import pytest

from coordinator.analysis.certify import class_certificate, families, scenario_class
from shared.certificate import BlockFamily, log_rho_product
from shared.class_certificate import growth_resolved
from shared.design import design_fleet
from shared.scenario import load_scenario, parse_scenario
from tests.scenario_util import example_doc, example_path

import cvxpy  # noqa: F401,E402  (the SDP's metric, shared/lmi_metric.py: in the test extra, so never skipped)


def _brute(fams, cls, max_len=3):
    """The fastest-growing periodic member of up to max_len intervals over every dwell
    kmin .. kmax (exact monodromies), the class's empty-share bound respected."""
    ks = range(cls.kmin, cls.kmax + 1)
    best = -np.inf
    for L in range(1, max_len + 1):
        for gs in itertools.product(range(len(cls.graphs)), repeat=L):
            for kk in itertools.product(ks, repeat=L):
                emp = sum(k for g, k in zip(gs, kk) if cls.empty[g])
                if cls.max_empty_share is not None and emp > cls.max_empty_share * sum(kk) + 1e-12:
                    continue
                sig = [(cls.graphs[g], k) for g, k in zip(gs, kk)]
                best = max(best, max(log_rho_product(f.maps, sig) for f in fams) / (sum(kk) * cls.dt))
    return best


def _small(graphs, dwell, share=None):
    d = example_doc(1)
    d["switching"] = {"kind": "random", "graphs": graphs, "dwell": dwell, "seed": 1}
    d["time"]["dt"] = 0.1
    fd = design_fleet(parse_scenario(d))
    return fd, scenario_class(fd, empty_share=share)


@pytest.mark.parametrize("graphs,dwell,share,gap", [
    # connected graphs only: the bound is the truth to 1e-3 (measured 0.0009 /s)
    (["g1", "g3"], [2.0, 2.2], None, 0.005),
    # with the empty graph and a short bounded dwell the transient at each switch is what a
    # quadratic metric pays for: bound -0.298 against -0.484 (measured 0.185 /s); stated, and
    # asserted so that a looser bound fails
    (["g1", "g0"], [10.0, 10.4], 0.3, 0.25),
])
def test_class_bound_against_brute_force_enumeration_on_a_small_fleet(graphs, dwell, share, gap):
    """Example 1's three agents at dt = 0.1 s, dwell 2.0-2.2 s (3 lengths) or 10.0-10.4 s (5),
    every periodic member of up to three intervals enumerated: the bound is above every one
    (it is an upper bound) and within the stated gap of the worst; the search finds the worst."""
    fd, cls = _small(graphs, dwell, share)
    w = class_certificate(fd, cls, "exact")["worst_case"]
    brute = _brute(families(fd, "exact", cls.graphs), cls)
    assert w["rate_bound"] >= brute - 1e-9, (w, brute)
    assert w["rate_bound"] - brute < gap, (w["rate_bound"], brute)
    assert abs(w["rate_lower"] - brute) < 1e-9 and w["verdict"] == "converges"


def test_example_1_dwell_10_s_share_0_3_bound_within_0_03_of_the_worst_member():
    """Issue 24's must-show: Example 1's executed design over every signal with dwell >= 10 s
    and empty share <= 0.3 is certified with a bound within 0.03 /s of the worst member found.
    The worst rate is a limit: the slowest connected mode (-1 /s, plant pole and observer decay
    together) decays for 70 % of the time and nothing decays while the graph is empty, so
    members with ever longer intervals approach -0.7 /s (measured -0.7004, the bound -0.6946)."""
    fd = design_fleet(load_scenario(example_path(1)))
    cls = scenario_class(fd, dwell_min=10.0, empty_share=0.3)
    w = class_certificate(fd, cls, "exact")["worst_case"]
    assert w["verdict"] == "converges" and "lmi" in w["method"], w
    assert w["rate_lower"] <= w["rate_bound"] < w["rate_lower"] + 0.01, w
    # the long-dwell limit -(1 - 0.3) * 1 /s is approached from below
    assert -0.705 < w["rate_lower"] < -0.7, w


def test_growth_of_a_simple_eigenvalue_is_resolved_and_of_a_jordan_block_is_not():
    dt = 0.01
    jordan = BlockFamily([1], {"a": np.array([[1.0, dt], [0.0, 1.0]])})     # t grows linearly
    simple = BlockFamily([1], {"a": np.diag([1.00001, 0.5])})                # 1e-3 /s, exact
    j = growth_resolved([jordan], [("a", 100)])
    s = growth_resolved([simple], [("a", 100)])
    assert not j["resolved"] and s["resolved"] and s["kappa"] == pytest.approx(1.0), (j, s)


def test_example_3_member_with_a_tiny_positive_rate_grows_for_real():
    """Example 3 designed for a Markov signal over g1, g2, g3, g0 (dwell 1-2 s): the member g1
    2.41 s, g0 1.87 s grows at +0.00052 /s with a simple eigenvalue -1.0022 (next 0.09,
    condition number 1.7): rounding moves it by ~1e-15, not 2e-3. `cornet simulate
    --switching-trace` of it repeated agrees: max |e| 33.5 over 4500-5000 s, 445 over
    9000-10000 s, ln(445/33.5)/5000 s = +0.00052 /s (docs/design.md)."""
    d = example_doc(3)
    d["switching"] = {"kind": "markov", "graphs": ["g1", "g2", "g3", "g0"], "dwell": [1.0, 2.0],
                      "initial": "g1", "seed": 2,
                      "P": [[0, 0.6, 0.3, 0.1], [0.3, 0, 0.6, 0.1], [0.6, 0.3, 0, 0.1], [1, 0, 0, 0]]}
    fd = design_fleet(parse_scenario(d))
    fams = families(fd, "exact", ["g1", "g0"])
    sig = [("g1", 241), ("g0", 187)]
    rate = max(log_rho_product(f.maps, sig) for f in fams) / (428 * fd.scenario.dt)
    g = growth_resolved(fams, sig)
    assert 0 < rate < 1e-3 and g["resolved"] and g["kappa"] < 10 and g["shift"] < 1e-8, (rate, g)
