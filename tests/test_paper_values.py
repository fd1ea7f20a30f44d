"""Section 6 of the paper against the equations.

What is *derived* here is checked against the print: Pi_i and Gamma_i (the regulator
equations, solved by the design from the plants alone) to the printed rounding (1e-4
absolute). The gains F_i, K_ai, K_si are *inputs*: the scenario files ship the printed
values and the design uses them unchanged, so comparing them with the print proves
nothing; what is checked instead is what they produce, the closed-loop eigenvalues
eig(A_i + B_i F_i), eig(Abar_i + K_ai Cbar_i), eig(S_i + K_si C_wi). Also shown: the two
printed values the equations contradict."""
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


def test_example1_unified_design_reproduces_printed_Pi_and_Gamma(fleets):
    c = fleets[1].continuous
    assert fleets[1].design == "unified"
    close(c[1].Pi, [[1, 1.0345, -0.4138], [0, 0.1379, 0.3448], [0, -0.1724, 0.0690]])
    close(c[1].Gamma, [[0, 0.0690, 0.1724]])
    close(c[2].Pi, [[0, 0.4, -0.2], [1, 0.6, 0.2]])
    close(c[2].Gamma, [[0, -0.2, 0.6]])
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


def test_example2_case1_reproduces_printed_Pi_and_Gamma(fleets):
    c = fleets[2].continuous
    assert fleets[2].design == "case1"
    close(c[1].Pi, [[1.0345, -0.4138], [0.1379, 0.3448], [-0.1724, 0.0690]])    # Pi_21 (no w: x0 only)
    close(c[1].Gamma, [[0.0690, 0.1724]])
    close(c[2].Pi, np.eye(2)); close(c[2].Gamma, [[-1, 0]])
    close(c[3].Pi, np.eye(2)); close(c[3].Gamma, [[1, 2]])


def test_example3_case2_reproduces_printed_Pi_and_Gamma(fleets):
    c = fleets[3].continuous
    assert fleets[3].design == "case2"
    # Pi = [Pi_1i, Pi_2i] acting on [w_i; x0], Gamma likewise
    close(c[1].Pi, [[1, 1.0345, -0.4138], [0, 0.1379, 0.3448], [0, -0.1724, 0.0690]])
    close(c[1].Gamma, [[0, 0.0690, 0.1724]])
    close(c[2].Pi, [[1, 1, 0], [0, 0, 1]]); close(c[2].Gamma, [[0, -1, 0]])
    close(c[3].Pi[:, 1:], np.eye(2)); close(c[3].Gamma[:, 1:], [[1, 2]])
    close(c[3].Pi[:, :1], [[1], [0]])


def _canonical(values):
    """Complex values in a canonical order: by real part rounded to 1e-6, then imaginary part
    (a plain sort on the real part puts -2 - 0.71j before -2 + 0j when rounding leaves the
    complex pair at -2.0000000000000027: the order must not depend on the last bits)."""
    v = np.asarray(values, dtype=complex)
    return v[np.lexsort((np.round(v.imag, 6), np.round(v.real, 6)))]


def assert_poles(M, poles, atol):
    """eig(M) equals ``poles`` as a multiset: both sides in the same canonical order."""
    np.testing.assert_allclose(_canonical(np.linalg.eigvals(M)), _canonical(poles), atol=atol)


# (example, agent) -> the printed gain the scenario ships, and the closed-loop poles it
# places. The paper prints no poles; these are the roots of small integer characteristic
# polynomials (e.g. Ex. 2 agent 1: det(sI - Abar - Ka Cbar) = (s + 2)(s^2 + 4 s + 4.5),
# poles -2, -2 +- 0.7071j), so an independent 1e-9 agreement is meaningful.
PRINTED_F = {1: {1: ([[-1, -4.5, -6]], [-3, -2, -1]), 3: ([[0, -1]], [-2, -1])},
             2: {1: ([[-1, -4.5, -6]], [-3, -2, -1]), 2: ([[-2, -3]], [-2, -1]), 3: ([[0, -1]], [-2, -1])},
             3: {1: ([[-1, -4.5, -6]], [-3, -2, -1]), 2: ([[-2, -3]], [-2, -1]), 3: ([[0, -1]], [-2, -1])}}
PRINTED_KA = {1: ([[-0.75], [-4], [-1.25]], [-2, -2 - 0.5 ** 0.5 * 1j, -2 + 0.5 ** 0.5 * 1j]),
              2: ([[-3], [-2]], [-2, -1]), 3: ([[-1], [2]], [-2, -1])}


@pytest.mark.parametrize("n", [1, 2, 3])
def test_printed_state_feedback_gains_place_these_poles(fleets, n):
    """eig(A_i + B_i F_i) of the design, for the printed F_i (Example 1's F_2 is wrong in
    the paper and replaced, see below). 1e-9: eigenvalues of a 2x2 / 3x3 integer matrix."""
    for a in fleets[n].scenario.agents:
        co = fleets[n].continuous[a.id]
        if a.id in PRINTED_F[n]:
            F, poles = PRINTED_F[n][a.id]
            close(a.F, F)                                    # the scenario ships the print (input)
            assert_poles(a.A + a.B @ co.F, poles, atol=1e-9)
        assert np.linalg.eigvals(a.A + a.B @ co.F).real.max() < 0


def test_printed_individual_observer_gains_of_example_2_place_these_poles(fleets):
    c = fleets[2].continuous
    for a in fleets[2].scenario.agents:
        Ka, poles = PRINTED_KA[a.id]
        close(a.Ka, Ka)
        red = c[a.id].reduction
        assert_poles(red.Abar + c[a.id].gains["Ka"] @ red.Cbar, poles, atol=1e-9)


def test_printed_exosystem_observer_gains_of_example_3_place_these_poles(fleets):
    """K_si = 1 with S_i = 0, C_wi = -1: S_i + K_si C_wi = -1 for every agent."""
    for a in fleets[3].scenario.agents:
        close(a.Ks, [[1]])
        np.testing.assert_allclose(np.linalg.eigvals(a.S + fleets[3].continuous[a.id].gains["Ks"] @ a.Cw), [-1.0],
                                   atol=1e-12)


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
