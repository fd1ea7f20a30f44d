"""Redundant-mode removal (Section 4.1) on scenarios that really have redundant modes."""
import numpy as np
import pytest

from scenario_util import modified, write
from shared.design import design_fleet, report
from shared.errors import DesignError
from shared.scenario import load_scenario

from coordinator.analysis.simulate import simulate


def _single_agent(agent: dict) -> dict:
    def f(d):
        d["agent"] = [agent]
        d["graph"] = [{"name": "g1", "edges": [[0, 1]]}, {"name": "g0", "edges": []}]
        d["switching"] = {"period": 20.0, "sequence": [["g1", 18.0], ["g0", 2.0]]}
        d["design"] = "unified"
        d["time"]["duration"] = 60.0
    return modified(1, f)


def test_plain_exosystem_mode_that_no_output_sees_is_removed(tmp_path):
    """w has a second constant mode that neither y_s nor e_d sees and e_i does not weight:
    it makes (S, Cw) unobservable (Assumption 3) yet is harmless, so it is removed with a warning."""
    doc = modified(1, lambda d: None)
    a = doc["agent"][2]
    a.update(S=[[0, 0], [0, 0]], Cw=[[-1, 0]], Dw=[[-1, 0]], w_init=[-6, 3])
    sc = load_scenario(write(tmp_path, doc))
    fd = design_fleet(sc)
    rep = report(fd)
    assert len(fd.continuous[3].reduction.removed) == 1
    W = np.array(rep["agents"]["3"]["W"])
    assert W.shape == (2 + 3, 2 + 2 + 2)          # [x; wbar; x0] from [x; w; x0]
    assert any("agent 3: removed redundant mode" in w and "exosystem mode" in w for w in rep["warnings"])
    ch = {c["name"]: c for c in rep["checks"]}
    assert not ch["agent 3: (S, Cw) observable"]["ok"]
    res = simulate(fd, steps=int(60 / sc.dt))
    # certificate decay rate ~ -0.26 /s from |e| ~ 10: about 1e-5 at 50 s
    assert res.max_abs_e_over(50.0) < 1e-4


def test_mixing_direction_is_removed(tmp_path):
    """x' = u, w' = 0, y_s = x - w, y_d = 0*x: the direction x = w = 1 is invisible to every
    output, mixes plant and exosystem, and e = x - w - x0_1 does not see it either."""
    agent = {"id": 1, "A": [[0]], "B": [[1]], "Cs": [[1]], "Cd": [[0]], "Ds": [[1]],
             "S": [[0]], "Cw": [[-1]], "Dw": [[-1]], "w_init": [2], "x_init": [0.5]}
    sc = load_scenario(write(tmp_path, _single_agent(agent)))
    fd = design_fleet(sc)
    red = fd.continuous[1].reduction
    assert red.mixing and len(red.removed) == 1 and abs(red.removed[0]) < 1e-9
    # e = [w; x0] (x0 two states): the removed direction [x; w; x0] = [1; 1; 0; 0] is [X v; v]
    # with v = [1, 0, 0], so X = [[1, 0, 0]] (xbar1 = x - w), and W maps it to zero
    np.testing.assert_allclose(red.X, [[1.0, 0.0, 0.0]], atol=1e-9)
    np.testing.assert_allclose(red.W @ np.array([1.0, 1.0, 0.0, 0.0]), np.zeros(red.W.shape[0]), atol=1e-9)
    assert any("mixing plant and exosystem" in w for w in fd.warnings)
    res = simulate(fd)
    assert res.max_abs_e_over(50.0) < 1e-8


def test_unobservable_mode_entering_the_error_is_refused(tmp_path):
    agent = {"id": 1, "A": [[0]], "B": [[1]], "Cs": [[1]], "Cd": [[0]], "Ds": [[1]],
             "S": [[0]], "Cw": [[-1]], "Dw": [[1]], "w_init": [2], "x_init": [0.5]}
    sc = load_scenario(write(tmp_path, _single_agent(agent)))
    with pytest.raises(DesignError, match=r"agent 1: the mode lambda = 0 .*enters e_i.*unsolvable"):
        design_fleet(sc)
