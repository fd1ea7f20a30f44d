"""Every bad input of `cornet design` gives exit status 2 and one clear message that names
the agent, the matrix and the condition with the numbers found - never a traceback."""
import subprocess
import sys

import pytest

from scenario_util import ROOT, example_path, modified, write
from shared.design import design_fleet
from shared.scenario import parse_scenario


def cornet(*args, timeout=60):
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def assert_user_error(tmp_path, doc, *needles, cmd="design"):
    path = write(tmp_path, doc)
    rc, out, err = cornet(cmd, path)
    assert rc == 2, (rc, out, err)
    assert "Traceback" not in err
    assert err.count("\n") == 1, err          # one message
    for n in needles:
        assert n in err, (n, err)
    return err


def test_wrong_dimensions(tmp_path):
    def f(d): d["agent"][1]["B"] = [[1], [1], [1]]
    assert_user_error(tmp_path, modified(1, f), "agent 2", "B has 3 rows, expected 2")


def test_unknown_graph_name(tmp_path):
    def f(d): d["switching"]["sequence"][1] = ["g7", 6.0]
    assert_user_error(tmp_path, modified(1, f), "unknown graph 'g7'", "g0")


def test_missing_key(tmp_path):
    def f(d): del d["time"]["dt"]
    assert_user_error(tmp_path, modified(1, f), "[time]", "missing key 'dt'")


def test_non_numeric_entry(tmp_path):
    def f(d): d["agent"][2]["A"] = [[0, "one"], [-2, -2]]
    assert_user_error(tmp_path, modified(1, f), "agent 3", "A[0][1]", "'one'", "not a finite number")


def test_non_stabilisable_plant(tmp_path):
    def f(d):
        d["agent"][2]["A"] = [[1, 0], [0, -2]]
        d["agent"][2]["B"] = [[0], [1]]
        del d["agent"][2]["F"]
    assert_user_error(tmp_path, modified(1, f), "agent 3", "not stabilisable", "uncontrollable mode", "[1]")


def test_unsolvable_regulator_equation(tmp_path):
    # agent 3 regulates its velocity: Ds (sI - A)^-1 B = s / (s^2 + 2s + 2) has a zero at s = 0,
    # an eigenvalue of the constant offset exosystem S_3 = 0 (Assumption 4)
    def f(d):
        d["agent"][2]["Ds"] = [[0, 1]]
    assert_user_error(tmp_path, modified(1, f), "agent 3", "invariant zero", "coincide: [0]")


def test_user_gain_that_does_not_stabilise(tmp_path):
    def f(d): d["agent"][1]["F"] = [[-2, -6]]          # the paper's printed F_2 of Example 1
    assert_user_error(tmp_path, modified(1, f), "agent 2", "given F does not stabilise", "0.772")


def test_user_observer_gain_that_does_not_stabilise(tmp_path):
    def f(d): d["agent"][1]["Ka"] = [[3], [2]]
    assert_user_error(tmp_path, modified(2, f), "agent 2", "given Ka does not stabilise", "eig(A + Ka C)")


def test_no_graph_with_a_spanning_tree(tmp_path):
    def f(d):
        d["graph"] = [{"name": "g1", "edges": [[1, 2], [2, 3]]}, {"name": "g0", "edges": []}]
        d["switching"] = {"period": 20.0, "sequence": [["g1", 18.0], ["g0", 2.0]]}
    assert_user_error(tmp_path, modified(1, f), "no graph has a directed spanning tree rooted at the leader",
                      "g1 (min Re eig L = 0")


@pytest.mark.parametrize("eps", [0.0, 1.5, -0.2])
def test_eps_outside_unit_interval(tmp_path, eps):
    def f(d): d["observer"]["eps"] = eps
    assert_user_error(tmp_path, modified(1, f), "eps", "outside (0, 1]")


def test_theta_outside_its_bound_is_refused_only_where_theta_is_executed(tmp_path):
    """Case I needs theta < 0.382 / 2. The emulated design executes the continuous observer,
    which uses theta: refused. The exact design does not use theta: accepted, with the bound
    reported as an informational check and a warning about the continuous reference."""
    def f(d):
        d["observer"]["theta"] = 0.3
        d["time"]["discretization"] = "emulate"
    assert_user_error(tmp_path, modified(2, f), "theta = 0.3", "case1", "0.191")
    doc = modified(2, lambda d: d["observer"].__setitem__("theta", 0.3))
    fd = design_fleet(parse_scenario(doc))
    chk = next(c for c in fd.checks if c["name"] == "theta below its bound")
    assert not chk["ok"] and chk["informational"] and chk["bound"] == pytest.approx(0.191, abs=1e-3)
    assert any("theta = 0.3 is outside its bound" in w for w in fd.warnings)


def test_not_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = [unclosed\n")
    rc, out, err = cornet("design", p)
    assert rc == 2 and "not valid TOML" in err and "Traceback" not in err


def test_missing_file(tmp_path):
    rc, out, err = cornet("design", tmp_path / "nope.toml")
    assert rc == 2 and "not found" in err


def test_bad_option():
    rc, out, err = cornet("design", example_path(1), "--dt", "abc")
    assert rc == 2 and "--dt" in err and "Traceback" not in err


def test_bundle_dir_not_written_on_error(tmp_path):
    def f(d): d["agent"][1]["F"] = [[-2, -6]]
    path = write(tmp_path, modified(1, f))
    rc, _, _ = cornet("design", path, "--bundle", tmp_path / "b")
    assert rc == 2 and not (tmp_path / "b").exists()
