"""Small numerical building blocks on top of numpy/scipy (pure functions).

Names follow control usage (obsv, ctrb, zoh); every solve is followed by a residual
check by the caller or here, and nothing is inverted that can be solved.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

RANK_TOL = 1e-9


def obsv(A: np.ndarray, C: np.ndarray, k: int | None = None) -> np.ndarray:
    """[C; CA; ...; CA^(k-1)], k = dim A by default."""
    k = A.shape[0] if k is None else k
    rows, M = [], C
    for _ in range(k):
        rows.append(M)
        M = M @ A
    return np.vstack(rows) if rows else np.zeros((0, A.shape[0]))


def ctrb(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return obsv(A.T, B.T).T


def rank(M: np.ndarray, tol: float = RANK_TOL) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * max(1.0, s[0])))


def unobservable_subspace(A: np.ndarray, C: np.ndarray, tol: float = RANK_TOL) -> np.ndarray:
    """Orthonormal basis (columns) of ker obsv(A, C); shape (n, r)."""
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 0))
    O = obsv(A, C)
    if O.size == 0:
        return np.eye(n)
    _, s, Vt = np.linalg.svd(O)
    r = int(np.sum(s > tol * max(1.0, s[0] if s.size else 0.0)))
    return Vt[r:].T.copy()


_MODES_CACHE: dict = {}
_MODES_CACHE_MAX = 4096


def unobservable_modes(A: np.ndarray, C: np.ndarray, tol: float = 1e-7) -> list[complex]:
    """Eigenvalues lam of A failing the PBH test rank [A - lam I; C] < n. Remembered by the
    matrices' bytes: a fleet of many agents of few models (1,000 agents of Example 1's three
    types: 6,000 calls) computes each distinct pair once."""
    A, C = np.asarray(A), np.asarray(C)
    key = (A.shape, A.dtype.str, A.tobytes(), C.shape, C.dtype.str, C.tobytes(), tol)
    hit = _MODES_CACHE.get(key)
    if hit is None:
        if len(_MODES_CACHE) >= _MODES_CACHE_MAX:
            _MODES_CACHE.clear()
        hit = _MODES_CACHE[key] = _unobservable_modes(A, C, tol)
    return list(hit)


def _unobservable_modes(A: np.ndarray, C: np.ndarray, tol: float) -> list[complex]:
    n = A.shape[0]
    out = []
    for lam in np.linalg.eigvals(A) if n else []:
        M = np.vstack([A - lam * np.eye(n), C])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= tol * max(1.0, s[0]):
            if not any(abs(lam - o) < 1e-6 for o in out):
                out.append(complex(lam))
    return out


def uncontrollable_modes(A: np.ndarray, B: np.ndarray, tol: float = 1e-7) -> list[complex]:
    return unobservable_modes(A.T, B.T, tol)


def is_hurwitz(A: np.ndarray, margin: float = 0.0) -> bool:
    return A.shape[0] == 0 or bool(np.max(np.linalg.eigvals(A).real) < -margin)


def is_schur(A: np.ndarray) -> bool:
    return A.shape[0] == 0 or bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (expm(A dt), int_0^dt expm(A s) ds B),
    both from one matrix exponential of the augmented matrix [[A, B], [0, 0]]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n].copy(), E[:n, n:].copy()


def pinv_left(T: np.ndarray) -> np.ndarray:
    """(T^T T)^{-1} T^T for full-column-rank T, computed by least squares (no inverse)."""
    return np.linalg.lstsq(T, np.eye(T.shape[0]), rcond=None)[0]


def fmt_eigs(vals) -> str:
    parts = []
    for v in vals:
        v = complex(v)
        if abs(v.imag) < 1e-9:
            parts.append(f"{v.real:.4g}")
        else:
            parts.append(f"{v.real:.4g}{v.imag:+.4g}j")
    return "[" + ", ".join(parts) + "]"
