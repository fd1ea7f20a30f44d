"""Feedback and observer gains: designed when absent, validated when given.

Choices the paper leaves open, stated here and in docs/design.md:
- F_i (A_i + B_i F_i Hurwitz), when absent: continuous LQR with Q = I, R = I
  (scipy.linalg.solve_continuous_are), F = -R^{-1} B^T X.
- K_ai, K_si (observer gains of Cases I and II), when absent: the dual LQR
  (stationary Kalman gain with unit weights): K = -X C^T, X the CARE solution of the dual.
- Sampled design: F_d places eig(A_d + B_d F_d) at exp(dt * eig(A + B F)) (pole mapping, so
  the discrete closed loop has the continuous design's poles). Single-input: the unique
  gain of Ackermann's formula, solved against the controllability matrix (no inverse) and
  checked by its closed-loop eigenvalues; multi-input: scipy.signal.place_poles (imported
  only then - scipy.signal alone costs ~0.5 s of start-up);
  where placement is impossible (repeated poles beyond rank B) it falls back to the
  discrete LQR with Q = dt I, R = I / dt.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import DesignError
from .linalg import fmt_eigs, is_hurwitz, is_schur, uncontrollable_modes


def _care(A, B, Q, R, who):
    try:
        X = sla.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{who}: the continuous Riccati equation has no stabilising solution ({exc}); "
                          f"the pair is not stabilisable/detectable, eig(A) = {fmt_eigs(np.linalg.eigvals(A))}") from None
    res = np.max(np.abs(A.T @ X + X @ A - X @ B @ np.linalg.solve(R, B.T @ X) + Q))
    if res > 1e-7 * max(1.0, np.max(np.abs(X))):
        raise DesignError(f"{who}: continuous Riccati equation solved inaccurately (residual {res:.2e})")
    return X


def _dare(A, B, Q, R, who):
    try:
        X = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{who}: the discrete Riccati equation has no stabilising solution ({exc}); "
                          f"eig(A) = {fmt_eigs(np.linalg.eigvals(A))} (|.| = "
                          f"{fmt_eigs(np.abs(np.linalg.eigvals(A)))}): a mode on or outside the unit circle "
                          f"cannot be corrected by this output") from None
    S = R + B.T @ X @ B
    res = np.max(np.abs(A.T @ X @ A - X - A.T @ X @ B @ np.linalg.solve(S, B.T @ X @ A) + Q))
    if res > 1e-7 * max(1.0, np.max(np.abs(X))):
        raise DesignError(f"{who}: discrete Riccati equation solved inaccurately (residual {res:.2e})")
    return X


def state_feedback(A, B, F_given, *, who: str) -> np.ndarray:
    """F with A + B F Hurwitz (given and checked, or LQR)."""
    unstab = [lam for lam in uncontrollable_modes(A, B) if lam.real >= 0]
    if unstab:
        raise DesignError(f"{who}: (A, B) is not stabilisable: uncontrollable mode(s) {fmt_eigs(unstab)} in the "
                          f"closed right half-plane (Assumption 4)")
    if F_given is not None:
        ev = np.linalg.eigvals(A + B @ F_given)
        if not is_hurwitz(A + B @ F_given):
            raise DesignError(f"{who}: the given F does not stabilise the plant: eig(A + B F) = {fmt_eigs(ev)} "
                              f"(max real part {ev.real.max():.4g} >= 0)")
        return F_given
    X = _care(A, B, np.eye(A.shape[0]), np.eye(B.shape[1]), who)
    return -B.T @ X


def observer_gain(A, C, K_given, *, who: str, name: str) -> np.ndarray:
    """K with A + K C Hurwitz (given and checked, or dual LQR)."""
    if K_given is not None:
        ev = np.linalg.eigvals(A + K_given @ C)
        if not is_hurwitz(A + K_given @ C):
            raise DesignError(f"{who}: the given {name} does not stabilise the observer: eig(A + {name} C) = "
                              f"{fmt_eigs(ev)} (max real part {ev.real.max():.4g} >= 0)")
        return K_given
    X = _care(A.T, C.T, np.eye(A.shape[0]), np.eye(C.shape[0]), who)
    return -X @ C.T


def discrete_feedback(Ad, Bd, F_cont, A, B, dt, *, who: str) -> np.ndarray:
    """F_d with A_d + B_d F_d Schur: pole mapping of the continuous design, else DLQR."""
    poles = np.exp(dt * np.linalg.eigvals(A + B @ F_cont))
    try:
        Fd = _ackermann(Ad, Bd, poles) if Bd.shape[1] == 1 else _place(Ad, Bd, poles)
        if is_schur(Ad + Bd @ Fd) and np.allclose(np.sort_complex(np.linalg.eigvals(Ad + Bd @ Fd)),
                                                    np.sort_complex(poles), atol=1e-6):
            return Fd
    except (ValueError, np.linalg.LinAlgError):
        pass
    n, m = Bd.shape
    X = _dare(Ad, Bd, dt * np.eye(n), np.eye(m) / dt, who)
    return -np.linalg.solve(np.eye(m) / dt + Bd.T @ X @ Bd, Bd.T @ X @ Ad)


def _ackermann(A, B, poles) -> np.ndarray:
    """F with eig(A + B F) = poles for single-input (A, B): F = -e_n^T C^{-1} phi(A), C the
    controllability matrix, phi the desired characteristic polynomial; solved, not inverted."""
    n = A.shape[0]
    coeffs = np.real(np.poly(poles))                  # phi(s) = s^n + c1 s^(n-1) + ... + cn
    phiA = np.zeros_like(A)
    for c in coeffs:
        phiA = phiA @ A + c * np.eye(n)
    C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    en = np.zeros((1, n)); en[0, -1] = 1.0
    return -np.linalg.solve(C.T, en.T).T @ phiA


def _place(A, B, poles) -> np.ndarray:
    from scipy.signal import place_poles
    return -place_poles(A, B, poles).gain_matrix


def kalman_predictor_gain(Ad, C, q: float, r: float, *, who: str) -> np.ndarray:
    """G for xhat+ = Ad xhat + G (y - C xhat): the stationary Kalman predictor gain with
    process noise q I and measurement noise r I (discrete Riccati equation of the dual)."""
    n, p = Ad.shape[0], C.shape[0]
    X = _dare(Ad.T, C.T, q * np.eye(n), r * np.eye(p), who)
    S = C @ X @ C.T + r * np.eye(p)
    return np.linalg.solve(S.T, (Ad @ X @ C.T).T).T
