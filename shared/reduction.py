"""Redundant-mode removal (Section 4.1, Step 1 of Grip et al. 2012).

The plant x (kept whole) is stacked with exosystem states e (w_i and/or x0). The modes of
[x; e] that the measured outputs cannot see form the unobservable subspace U; because the
plant part (A, C_x) is observable, U = {[X v; v] : v in V} for a subspace V of the exosystem
space. The reduced state is

    xbar = W [x; e],   W = [[I, -X], [0, Y]],   xbar1 = x - X e,   xbar2 = Y e,

with rows of Y an orthonormal basis of V-perp (Y = I when nothing is removed, so xbar2 is
then e itself, in the given order). Then xbar' = Abar xbar + [B; 0] u with
Abar = [[A, A12], [0, A22]], and the outputs and the error are functions of xbar.

A removed mode must not enter the error e_i = D_x x + D_e e: such a mode can be neither
estimated nor ignored, so the problem is unsolvable and we refuse, naming the mode.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .errors import DesignError
from .linalg import fmt_eigs, unobservable_subspace

TOL = 1e-9


@dataclass(frozen=True)
class Reduction:
    W: np.ndarray        # (n + r2, n + ne)
    X: np.ndarray        # (n, ne): xbar1 = x - X e
    Y: np.ndarray        # (r2, ne): xbar2 = Y e
    Abar: np.ndarray
    Bbar: np.ndarray
    Cbar: np.ndarray     # outputs on xbar
    Dbar: np.ndarray     # error map on xbar: e_i = Dbar xbar
    removed: list[complex] = field(default_factory=list)   # eigenvalues of removed modes
    warnings: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.Abar.shape[0] - self.Y.shape[0]

    @property
    def A12(self) -> np.ndarray:
        return self.Abar[: self.n, self.n:]

    @property
    def A22(self) -> np.ndarray:
        return self.Abar[self.n:, self.n:]

    @property
    def D2(self) -> np.ndarray:
        return self.Dbar[:, self.n:]

    @property
    def mixing(self) -> bool:
        """True when a removed direction mixes plant and exosystem states (X != 0)."""
        return bool(self.X.size and np.max(np.abs(self.X)) > TOL)


def redundant_modes(A: np.ndarray, B: np.ndarray, Se: np.ndarray, Cx: np.ndarray, Ce: np.ndarray,
                    Dx: np.ndarray, De: np.ndarray, *, who: str, exo_names: list[str],
                    outputs: str) -> Reduction:
    """Remove the modes of [x; e] unobservable from y = Cx x + Ce e.

    Parameters
    ----------
    A, B : plant; Se : exosystem matrix (block diagonal of S_i and/or A_0)
    Cx, Ce : measured outputs on x and e; Dx, De : the error e_i on x and e
    who, exo_names, outputs : for messages ("agent 2", ["w_2[0]", "x0[0]", ...], "y_s2 and y_d2 - y_d0")

    Notes
    -----
    Implements the state transformation of Section 4.1 (eq:new-trans-closed).
    """
    n, ne = A.shape[0], Se.shape[0]
    Az = sla.block_diag(A, Se)
    Cz = np.hstack([Cx, Ce])
    Dz = np.hstack([Dx, De])
    U = unobservable_subspace(Az, Cz)
    r = U.shape[1]
    if r == 0:
        W = np.eye(n + ne)
        Bbar = np.vstack([B, np.zeros((ne, B.shape[1]))])
        return Reduction(W=W, X=np.zeros((n, ne)), Y=np.eye(ne), Abar=Az, Bbar=Bbar, Cbar=Cz, Dbar=Dz)
    Ux, Ue = U[:n], U[n:]
    R = U.T @ Az @ U                          # A restricted to U (U orthonormal and invariant)
    modes = np.linalg.eigvals(R)
    # a direction of U with no exosystem part is an unobservable plant mode
    s = np.linalg.svd(Ue, compute_uv=False) if ne else np.zeros(0)
    if ne == 0 or s.size < r or s[-1] < TOL:
        raise DesignError(f"{who}: a plant mode is unobservable from {outputs} "
                          f"(unobservable modes {fmt_eigs(modes)}); Assumption 3 requires (A_i, [C_si; C_di]) observable")
    # a removed mode must not enter e_i
    leak = Dz @ U
    if np.max(np.abs(leak)) > 1e-8 * max(1.0, np.max(np.abs(Dz))):
        lam, V = np.linalg.eig(R)
        bad = [(lam[j], U @ V[:, j]) for j in range(r) if np.linalg.norm(Dz @ U @ V[:, j]) > 1e-8]
        lam_b, vec = bad[0] if bad else (modes[0], U[:, 0])
        desc = _describe(vec, n, exo_names)
        raise DesignError(f"{who}: the mode lambda = {fmt_eigs([lam_b])[1:-1]} (direction {desc}) cannot be seen in "
                          f"{outputs} but enters e_i (|D v| = {np.linalg.norm(Dz @ vec):.3g}); "
                          f"the coordinated output regulation problem is unsolvable for this agent")
    X = np.linalg.lstsq(Ue.T, Ux.T, rcond=None)[0].T      # X Ue = Ux
    Y = sla.null_space(Ue.T).T                           # orthonormal rows spanning V-perp
    W = np.block([[np.eye(n), -X], [np.zeros((Y.shape[0], n)), Y]])
    A12 = (A @ X - X @ Se) @ Y.T
    A22 = Y @ Se @ Y.T
    Abar = np.block([[A, A12], [np.zeros((Y.shape[0], n)), A22]])
    Bbar = np.vstack([B, np.zeros((Y.shape[0], B.shape[1]))])
    Cbar = np.hstack([Cx, (Cx @ X + Ce) @ Y.T])
    Dbar = np.hstack([Dx, (Dx @ X + De) @ Y.T])
    # the transformation must be exact: Abar W = W Az, Cbar W = Cz, Dbar W = Dz
    res = max(np.max(np.abs(Abar @ W - W @ Az)), np.max(np.abs(Cbar @ W - Cz)), np.max(np.abs(Dbar @ W - Dz)))
    if res > 1e-8 * max(1.0, np.max(np.abs(Az))):
        raise DesignError(f"{who}: redundant-mode removal is numerically inexact (residual {res:.2e})")
    lam, V = np.linalg.eig(R)
    warns = []
    for j in range(r):
        vec = U @ V[:, j]
        kind = "a direction mixing plant and exosystem states" if np.linalg.norm(vec[:n]) > 1e-8 else "an exosystem mode"
        warns.append(f"{who}: removed redundant mode lambda = {fmt_eigs([lam[j]])[1:-1]} ({kind}, direction "
                     f"{_describe(vec, n, exo_names)}): not seen in {outputs} and does not enter e_i")
    return Reduction(W=W, X=X, Y=Y, Abar=Abar, Bbar=Bbar, Cbar=Cbar, Dbar=Dbar,
                     removed=[complex(v) for v in modes], warnings=warns)


def _describe(vec: np.ndarray, n: int, exo_names: list[str]) -> str:
    vec = np.asarray(vec)
    if np.iscomplexobj(vec):
        vec = vec.real if np.linalg.norm(vec.real) > 1e-9 else vec.imag
    vec = vec / max(np.max(np.abs(vec)), 1e-300)
    names = [f"x[{i}]" for i in range(n)] + list(exo_names)
    terms = [f"{c:+.3g}*{nm}" for c, nm in zip(vec, names) if abs(c) > 1e-6]
    return " ".join(terms) if terms else "0"
