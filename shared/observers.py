"""The paper's three continuous-time designs, each written in one generic observer form

    z' = Ac z + Bc u + Ks (y_s - Hs z) + Kz nu,    nu = sum_j a_ij (r_i - r_j),
    r_i = y_di - Hd z,   u = Ku z,   xbar_hat = E z

(`ContinuousObserver`), so that one discretisation and one agent step serve all three:
- unified (Section 4, eq:observer-full, eq:P-full, eq:control-full): z = chi_hat_i;
- case1 (Corollary 1, eq:x-w-hat-special1, eq:observer-x0-special1): z = [xbar_hat_i; chi_hat_0i];
- case2 (Corollary 2, eq:observer-special2, eq:w-hat-special2): z = [chi_hat_i; w_hat_i].

Choices the paper leaves open (also in docs/design.md):
- L_i ("for some matrix L_i"): L_i = Cbar Abar^nbar T_i^+, with T_i^+ = (T_i^T T_i)^{-1} T_i^T, the
  unique choice that makes the chi-model exact on range(T_i) and uses no component orthogonal
  to it (the same formula the paper gives for L_0 in Case I).
- In Cases I and II, "p" in S(eps), A and C is the number of rows of the output the observer
  sees: p2 (zeta only).
- xbar_i2 is ordered [w_i; x0] (reduced), and Pi, Gamma act on it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .errors import DesignError
from .gains import observer_gain, state_feedback
from .linalg import fmt_eigs, obsv, pinv_left, rank, unobservable_modes
from .reduction import Reduction, redundant_modes
from .regulator import regulator_equations
from .scenario import AgentSpec, LeaderSpec


@dataclass
class ContinuousObserver:
    design: str
    Ac: np.ndarray
    Bc: np.ndarray
    Ks: np.ndarray
    Hs: np.ndarray
    Kz: np.ndarray
    Hd: np.ndarray
    Ku: np.ndarray
    E: np.ndarray
    W: np.ndarray            # [x; w; x0] -> xbar (report coordinates)
    F: np.ndarray
    Pi: np.ndarray
    Gamma: np.ndarray
    P: np.ndarray            # Riccati solution of the distributed observer
    riccati_residual: float
    regulator_residual: float
    gains: dict = field(default_factory=dict)       # Ka / Ks / L_i ...
    reduction: Reduction | None = None
    warnings: list = field(default_factory=list)


def exo_names(a: AgentSpec, L: LeaderSpec, with_w=True, with_x0=True) -> list[str]:
    names = []
    if with_w:
        names += [f"w_{a.id}[{k}]" for k in range(a.q)]
    if with_x0:
        names += [f"x0[{k}]" for k in range(L.A.shape[0])]
    return names


def unified_reduction(a: AgentSpec, L: LeaderSpec) -> Reduction:
    """Section 4.1: [x; w; x0] seen through [y_s; e_d], e_d = y_d - y_d0."""
    n0, p1, p2 = L.A.shape[0], a.Cs.shape[0], L.C.shape[0]
    Se = sla.block_diag(a.S, L.A)
    Cx = np.vstack([a.Cs, a.Cd])
    Ce = np.block([[a.Cw, np.zeros((p1, n0))], [np.zeros((p2, a.q)), -L.C]])
    return redundant_modes(a.A, a.B, Se, Cx, Ce, a.Ds, np.hstack([a.Dw, L.D]),
                           who=f"agent {a.id}", exo_names=exo_names(a, L),
                           outputs=f"y_s{a.id} and y_d{a.id} - y_d0")


def shift(p: int, k: int) -> np.ndarray:
    """The block shift matrix A = [[0, I_{p(k-1)}], [0, 0]] of size pk."""
    A = np.zeros((p * k, p * k))
    A[: p * (k - 1), p:] = np.eye(p * (k - 1))
    return A


def high_gain_scaling(eps: float, p: int, k: int) -> np.ndarray:
    """S(eps) = diag(I_p eps^-1, I_p eps^-2, ..., I_p eps^-k)."""
    return np.diag(np.repeat(eps ** -np.arange(1.0, k + 1), p))


def riccati(A: np.ndarray, C: np.ndarray, Theta: np.ndarray, who: str) -> tuple[np.ndarray, float]:
    """P = P^T > 0 with A P + P A^T - 2 P C^T Theta C P + I = 0 (eq:P-full, eq:P-special1/2),
    the CARE of the dual pair with R = (2 Theta)^{-1} (Theta diagonal, so R is exact).

    P does not depend on eps (only the gain S(eps) P C^T does) and is common to every agent,
    so solutions are remembered by their inputs: the eps choice designs the fleet for every
    eps of its grid (`shared.design.choose_eps`) without solving the same equation again."""
    key = (A.shape, C.shape, A.tobytes(), C.tobytes(), Theta.tobytes())
    hit = _RICCATI_MEMO.get(key)
    if hit is not None:
        return hit[0].copy(), hit[1]
    P, res = _riccati(A, C, Theta, who)
    if len(_RICCATI_MEMO) >= 64:
        _RICCATI_MEMO.clear()
    _RICCATI_MEMO[key] = (P.copy(), res)
    return P, res


_RICCATI_MEMO: dict = {}


def _riccati(A: np.ndarray, C: np.ndarray, Theta: np.ndarray, who: str) -> tuple[np.ndarray, float]:
    R = np.diag(1.0 / (2.0 * np.diag(Theta)))
    try:
        P = sla.solve_continuous_are(A.T, C.T, np.eye(A.shape[0]), R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{who}: the observer Riccati equation (eq:P-full) has no solution ({exc})") from None
    res = float(np.max(np.abs(A @ P + P @ A.T - 2 * P @ C.T @ Theta @ C @ P + np.eye(A.shape[0]))))
    if res > 1e-7 * max(1.0, np.max(np.abs(P))):
        raise DesignError(f"{who}: observer Riccati equation solved inaccurately (residual {res:.2e})")
    return P, res


def chi_model(Ab: np.ndarray, Cb: np.ndarray, nbar: int, who: str):
    """T_i, L_i of the pseudo-identical transformation chi_i = T_i xbar_i."""
    T = obsv(Ab, Cb, nbar)
    if rank(T) < Ab.shape[0]:
        raise DesignError(f"{who}: T_i is not of full column rank ({rank(T)} < {Ab.shape[0]}): "
                          f"(Abar_i, Cbar_i) is not observable")
    Tp = pinv_left(T)
    Lrow = Cb @ np.linalg.matrix_power(Ab, nbar)
    Li = Lrow @ Tp
    res = float(np.max(np.abs(Li @ T - Lrow)))
    if res > 1e-7 * max(1.0, np.max(np.abs(Lrow))):
        raise DesignError(f"{who}: L_i T_i = Cbar Abar^nbar has no exact solution (residual {res:.2e})")
    return T, Tp, Li


def _chi_matrices(T, Li, p, nbar):
    Acal = shift(p, nbar)
    Acal[p * (nbar - 1):, :] += Li
    return Acal


def _regulate(a: AgentSpec, A12, A22, D2, F_given):
    who = f"agent {a.id}"
    F = state_feedback(a.A, a.B, F_given, who=who)
    Pi, Gamma, res = regulator_equations(a.A, a.B, A12, A22, a.Ds, D2, who=who)
    return F, Pi, Gamma, res


def unified(a: AgentSpec, L: LeaderSpec, eps: float, theta: float, nbar: int) -> ContinuousObserver:
    who = f"agent {a.id}"
    p1, p2 = a.Cs.shape[0], L.C.shape[0]
    p = p1 + p2
    red = unified_reduction(a, L)
    F, Pi, Gamma, reg_res = _regulate(a, red.A12, red.A22, red.D2, a.F)
    T, Tp, Li = chi_model(red.Abar, red.Cbar, nbar, who)
    Acal = _chi_matrices(T, Li, p, nbar)
    C = np.hstack([np.eye(p), np.zeros((p, p * (nbar - 1)))])
    Theta = np.diag(np.r_[np.ones(p1), theta * np.ones(p2)])
    P, ric_res = riccati(shift(p, nbar), C, Theta, who)
    K = high_gain_scaling(eps, p, nbar) @ P @ C.T
    Ku = np.hstack([F, Gamma - F @ Pi]) @ Tp
    return ContinuousObserver(design="unified", Ac=Acal, Bc=T @ red.Bbar, Ks=K[:, :p1], Hs=C[:p1], Kz=K[:, p1:],
                              Hd=C[p1:], Ku=Ku, E=Tp, W=red.W, F=F, Pi=Pi, Gamma=Gamma, P=P,
                              riccati_residual=ric_res, regulator_residual=reg_res, gains={"L": Li},
                              reduction=red, warnings=list(red.warnings))


def _no_mixing(red: Reduction, who: str, case: str):
    if red.mixing:
        raise DesignError(f"{who}: {case} needs the redundant modes to be exosystem modes only, but a removed "
                          f"direction mixes plant and exosystem states; use design = \"unified\"")


def case1(a: AgentSpec, L: LeaderSpec, eps: float, theta: float) -> ContinuousObserver:
    who = f"agent {a.id}"
    n, n0, p1, p2 = a.n, L.A.shape[0], a.Cs.shape[0], L.C.shape[0]
    bad = unobservable_modes(a.A, a.Cs)
    if bad:
        raise DesignError(f"{who}: design = \"case1\" needs (A_i, C_si) observable; unobservable mode(s) {fmt_eigs(bad)}")
    if unobservable_modes(L.A, L.C):
        raise DesignError(f"leader: (A_0, C_0) is not observable; unobservable mode(s) {fmt_eigs(unobservable_modes(L.A, L.C))}")
    # Step I: redundant modes of [x; w] seen through y_s
    red1 = redundant_modes(a.A, a.B, a.S, a.Cs, a.Cw, a.Ds, a.Dw, who=who,
                           exo_names=exo_names(a, L, with_x0=False), outputs=f"y_s{a.id}")
    _no_mixing(red1, who, "Case I")
    qb = red1.Y.shape[0]
    A22 = sla.block_diag(red1.A22, L.A)
    D2 = np.hstack([red1.D2, L.D])
    F, Pi, Gamma, reg_res = _regulate(a, np.zeros((n, qb + n0)), A22, D2, a.F)
    # Step II: individual observer on xbar = [x; wbar]
    Ka_given = a.Ka
    if Ka_given is not None and Ka_given.shape[0] != n + qb:
        raise DesignError(f"{who}: Ka has {Ka_given.shape[0]} rows but the reduced [x; w] has dimension {n + qb}")
    Ka = observer_gain(red1.Abar, red1.Cbar, Ka_given, who=who, name="Ka")
    # Step III: group observer on chi_0 = T_0 x0
    T0, T0p, L0 = chi_model(L.A, L.C, n0, "leader")
    A0cal = _chi_matrices(T0, L0, p2, n0)
    C0cal = np.hstack([np.eye(p2), np.zeros((p2, p2 * (n0 - 1)))])
    P, ric_res = riccati(shift(p2, n0), C0cal, theta * np.eye(p2), who)
    K0 = high_gain_scaling(eps, p2, n0) @ P @ C0cal.T
    nx, nc = n + qb, p2 * n0
    Ac = sla.block_diag(red1.Abar, A0cal)
    Bc = np.vstack([red1.Bbar, np.zeros((nc, a.m))])
    Ks = np.vstack([-Ka, np.zeros((nc, p1))])
    Hs = np.hstack([red1.Cbar, np.zeros((p1, nc))])
    Kz = np.vstack([np.zeros((nx, p2)), -K0])
    Hd = np.hstack([a.Cd, np.zeros((p2, qb)), -C0cal])           # yhat_i = C_di xhat_i - C0 chi_hat_0i
    E = sla.block_diag(np.eye(nx), T0p)
    W = sla.block_diag(red1.W, np.eye(n0))
    Ku = np.hstack([F, Gamma - F @ Pi]) @ E
    return ContinuousObserver(design="case1", Ac=Ac, Bc=Bc, Ks=Ks, Hs=Hs, Kz=Kz, Hd=Hd, Ku=Ku, E=E, W=W, F=F,
                              Pi=Pi, Gamma=Gamma, P=P, riccati_residual=ric_res, regulator_residual=reg_res,
                              gains={"Ka": Ka, "L0": L0}, reduction=red1, warnings=list(red1.warnings))


def case2(a: AgentSpec, L: LeaderSpec, eps: float, theta: float, nbar: int) -> ContinuousObserver:
    who = f"agent {a.id}"
    n, n0, p1, p2, q = a.n, L.A.shape[0], a.Cs.shape[0], L.C.shape[0], a.q
    bad = unobservable_modes(a.A, a.Cd)
    if bad:
        raise DesignError(f"{who}: design = \"case2\" needs (A_i, C_di) observable; unobservable mode(s) {fmt_eigs(bad)}")
    # Step I: redundant modes of [x; x0] seen through e_d = C_d x - C_0 x0
    red2 = redundant_modes(a.A, a.B, L.A, a.Cd, -L.C, a.Ds, L.D, who=who,
                           exo_names=exo_names(a, L, with_w=False), outputs=f"y_d{a.id} - y_d0")
    _no_mixing(red2, who, "Case II")
    r0 = red2.Y.shape[0]
    A22 = sla.block_diag(a.S, red2.A22)
    D2 = np.hstack([a.Dw, red2.D2])
    F, Pi, Gamma, reg_res = _regulate(a, np.zeros((n, q + r0)), A22, D2, a.F)
    # Step II: coupled observer on chi_i = T_i xbar_i, xbar_i = [x; x0bar]
    T, Tp, Li = chi_model(red2.Abar, red2.Cbar, nbar, who)
    Acal = _chi_matrices(T, Li, p2, nbar)
    C = np.hstack([np.eye(p2), np.zeros((p2, p2 * (nbar - 1)))])
    P, ric_res = riccati(shift(p2, nbar), C, theta * np.eye(p2), who)
    K = high_gain_scaling(eps, p2, nbar) @ P @ C.T
    nc = p2 * nbar
    Txp, T0p = Tp[:n], Tp[n:]
    # Step III: individual observer w_hat' = S w_hat + Ks (C_s x_hat + C_w w_hat - y_s)
    if q:
        if unobservable_modes(a.S, a.Cw):
            raise DesignError(f"{who}: (S_i, C_wi) is not observable, so no K_si makes S_i + K_si C_wi Hurwitz "
                              f"(unobservable {fmt_eigs(unobservable_modes(a.S, a.Cw))}); use design = \"unified\"")
        Ksi = observer_gain(a.S, a.Cw, a.Ks, who=who, name="Ks")
        Ks = np.vstack([np.zeros((nc, p1)), -Ksi])
        Hs = np.hstack([a.Cs @ Txp, a.Cw])
    else:
        Ksi = np.zeros((0, p1))
        Ks = np.zeros((nc, p1))
        Hs = np.zeros((p1, nc))
    Ac = sla.block_diag(Acal, a.S)
    Bc = np.vstack([T @ red2.Bbar, np.zeros((q, a.m))])
    Kz = np.vstack([K, np.zeros((q, p2))])
    Hd = np.hstack([C, np.zeros((p2, q))])
    E = np.block([[Txp, np.zeros((n, q))], [np.zeros((q, nc)), np.eye(q)], [T0p, np.zeros((r0, q))]])
    W = np.block([[np.eye(n), np.zeros((n, q)), np.zeros((n, n0))],
                  [np.zeros((q, n)), np.eye(q), np.zeros((q, n0))],
                  [np.zeros((r0, n + q)), red2.Y]])
    Ku = np.hstack([F, Gamma - F @ Pi]) @ E
    return ContinuousObserver(design="case2", Ac=Ac, Bc=Bc, Ks=Ks, Hs=Hs, Kz=Kz, Hd=Hd, Ku=Ku, E=E, W=W, F=F,
                              Pi=Pi, Gamma=Gamma, P=P, riccati_residual=ric_res, regulator_residual=reg_res,
                              gains={"Ks": Ksi, "L": Li}, reduction=red2, warnings=list(red2.warnings))
