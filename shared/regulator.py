"""Regulator equations (Lemma 1, eq:output-regulator), solved as one linear system.

    Pi A22 = A Pi + A12 + B Gamma,      0 = Ds Pi + D2

The same form serves the continuous design and the sampled one (with the ZOH matrices and
the exact discrete exosystem A22d = expm(A22 dt)). Unknowns vec(Pi), vec(Gamma) are found by
least squares (the minimum-norm solution when there are more inputs than outputs to
regulate) and the residual of both equations is checked.
"""
from __future__ import annotations

import numpy as np

from .errors import DesignError
from .linalg import fmt_eigs


def regulator_equations(A, B, A12, A22, Ds, D2, *, who: str) -> tuple[np.ndarray, np.ndarray, float]:
    n, m = B.shape
    r = A22.shape[0]
    pe = Ds.shape[0]
    if r == 0:
        return np.zeros((n, 0)), np.zeros((m, 0)), 0.0
    In, Ir = np.eye(n), np.eye(r)
    # column-major vec: vec(Pi A22) = (A22^T kron I) vec Pi, vec(A Pi) = (I kron A) vec Pi
    top = np.hstack([np.kron(A22.T, In) - np.kron(Ir, A), -np.kron(Ir, B)])
    bot = np.hstack([np.kron(Ir, Ds), np.zeros((pe * r, m * r))])
    M = np.vstack([top, bot])
    rhs = np.concatenate([A12.flatten(order="F"), -D2.flatten(order="F")])
    sol = np.linalg.lstsq(M, rhs, rcond=None)[0]
    Pi = sol[: n * r].reshape((n, r), order="F")
    Gamma = sol[n * r:].reshape((m, r), order="F")
    res = max(np.max(np.abs(Pi @ A22 - A @ Pi - A12 - B @ Gamma)), np.max(np.abs(Ds @ Pi + D2)))
    scale = max(1.0, np.max(np.abs(M)), np.max(np.abs(rhs)))
    if res > 1e-8 * scale:
        raise DesignError(
            f"{who}: the regulator equations Pi A22 = A Pi + A12 + B Gamma, Ds Pi + D2 = 0 have no solution "
            f"(least-squares residual {res:.3g}); typically an invariant zero of (A_i, B_i, D_si) coincides with an "
            f"exosystem eigenvalue {fmt_eigs(np.linalg.eigvals(A22))} (Assumption 4)")
    return Pi, Gamma, float(res)
