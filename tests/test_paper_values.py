"""Every value printed in Section 6 of the paper, reproduced from the equations to the
printed rounding (1e-4 absolute), and the printed values the equations contradict."""
import numpy as np
import pytest

from scenario_util import example_path
from shared.design import design_fleet
from shared.regulator import regulator_equations
from shared.scenario import load_scenario

TOL = 1e-4      # the paper prints four decimals


@pytest.fixture(scope="module")
def fleets():
    return {n: design_fleet(load_scenario(example_path(n))) for n in (1, 2, 3)}


def close(a, b):
    np.testing.assert_allclose(np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float)), atol=TOL)


def test_example1_unified_design_reproduces_printed_values(fleets):
    c = fleets[1].continuous
    assert fleets[1].design == "unified"
    close(c[1].F, [[-1, -4.5, -6]])
    close(c[1].Pi, [[1, 1.0345, -0.4138], [0, 0.1379, 0.3448], [0, -0.1724, 0.0690]])
    close(c[1].Gamma, [[0, 0.0690, 0.1724]])
    close(c[2].Pi, [[0, 0.4, -0.2], [1, 0.6, 0.2]])
    close(c[2].Gamma, [[0, -0.2, 0.6]])
    close(c[3].F, [[0, -1]])
    close(c[3].Pi, [[1, 1, 0], [0, 0, 1]])
    close(c[3].Gamma, [[2, 1, 2]])


def test_example1_printed_F2_does_not_stabilise_agent_2():
    """The paper prints F_2 = [-2, -6]; A_2 + B_2 F_2 then has an eigenvalue +0.772."""
    A2 = np.array([[1.0, 0], [0, 0]]); B2 = np.array([[1.0], [1]])
    ev = np.linalg.eigvals(A2 + B2 @ np.array([[-2.0, -6]]))
    assert ev.real.max() == pytest.approx(0.772002, abs=1e-5)
    # the shipped replacement [-6, 2] places the poles at -1, -2
    ev2 = np.sort(np.linalg.eigvals(A2 + B2 @ np.array([[-6.0, 2]])).real)
    close(ev2, [-2, -1])
    sc = load_scenario(example_path(1))
    close(sc.agents[1].F, [[-6, 2]])


def test_example2_case1_reproduces_printed_values(fleets):
    c = fleets[2].continuous
    assert fleets[2].design == "case1"
    close(c[1].F, [[-1, -4.5, -6]])
    close(c[1].Pi, [[1.0345, -0.4138], [0.1379, 0.3448], [-0.1724, 0.0690]])    # Pi_21 (no w: x0 only)
    close(c[1].Gamma, [[0.0690, 0.1724]])
    close(c[2].F, [[-2, -3]]); close(c[2].Pi, np.eye(2)); close(c[2].Gamma, [[-1, 0]])
    close(c[3].F, [[0, -1]]); close(c[3].Pi, np.eye(2)); close(c[3].Gamma, [[1, 2]])
    # the printed K_ai are used as given and make Abar_i + K_ai Cbar_i Hurwitz
    close(c[1].gains["Ka"], [[-0.75], [-4], [-1.25]])
    close(c[2].gains["Ka"], [[-3], [-2]])
    close(c[3].gains["Ka"], [[-1], [2]])
    for i, a in enumerate(fleets[2].scenario.agents, start=1):
        red = c[i].reduction
        assert np.linalg.eigvals(red.Abar + c[i].gains["Ka"] @ red.Cbar).real.max() < 0


def test_example3_case2_reproduces_printed_values(fleets):
    c = fleets[3].continuous
    assert fleets[3].design == "case2"
    # Pi = [Pi_1i, Pi_2i] acting on [w_i; x0], Gamma likewise
    close(c[1].Pi, [[1, 1.0345, -0.4138], [0, 0.1379, 0.3448], [0, -0.1724, 0.0690]])
    close(c[1].Gamma, [[0, 0.0690, 0.1724]])
    close(c[2].F, [[-2, -3]])
    close(c[2].Pi, [[1, 1, 0], [0, 0, 1]]); close(c[2].Gamma, [[0, -1, 0]])
    close(c[3].Pi[:, 1:], np.eye(2)); close(c[3].Gamma[:, 1:], [[1, 2]])
    close(c[3].Pi[:, :1], [[1], [0]])
    for i in (1, 2, 3):
        close(c[i].gains["Ks"], [[1]])


def test_example3_printed_Gamma13_contradicts_the_regulator_equation(fleets):
    """The paper prints Gamma_13 = -2. With Pi_13 = [1; 0] (printed), S_3 = 0 the equation
    Pi S = A Pi + B Gamma reads 0 = [0; -2] + [0; 1] Gamma, so Gamma_13 = +2; -2 leaves a residual of 4."""
    A3 = np.array([[0.0, 1], [-2, -2]]); B3 = np.array([[0.0], [1]])
    Pi13 = np.array([[1.0], [0]])
    residual_printed = np.abs(Pi13 @ np.zeros((1, 1)) - A3 @ Pi13 - B3 @ np.array([[-2.0]])).max()
    assert residual_printed == pytest.approx(4.0)
    Pi, Gamma, res = regulator_equations(A3, B3, np.zeros((2, 1)), np.zeros((1, 1)), np.array([[1.0, 0]]),
                                         np.array([[-1.0]]), who="agent 3")
    close(Pi, Pi13); close(Gamma, [[2.0]]); assert res < 1e-12
    close(fleets[3].continuous[3].Gamma[:, :1], [[2.0]])


def test_every_regulator_solution_has_a_small_residual(fleets):
    for fd in fleets.values():
        for co in fd.continuous.values():
            assert co.regulator_residual < 1e-10
            assert co.riccati_residual < 1e-8
        for s in fd.sampled.values():
            assert s.regulator_residual < 1e-10
