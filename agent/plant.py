"""Ground truth behind a small interface a hardware adapter could implement later.

An agent process owns one `Plant`: it reads y_s and y_d from it once per step and writes
u once per step. `SimulatedPlant` integrates the plant and its individual exosystem
exactly under zero-order hold (x[k+1] = Ad x + Bd u, w[k+1] = Sd w).
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from shared.bundle import AgentBundle, LeaderBundle


class Plant(Protocol):
    def measure(self, y_s: np.ndarray, y_d: np.ndarray) -> None: ...
    def actuate(self, u: np.ndarray) -> None: ...


class SimulatedPlant:
    def __init__(self, bundle: AgentBundle):
        b = bundle
        self.b = b
        self.x = np.array(b.x_init, dtype=float)
        self.w = np.array(b.w_init, dtype=float)
        self._xn = np.zeros_like(self.x)
        self._tmp = np.zeros_like(self.x)
        self._wn = np.zeros_like(self.w)
        self._tmp_p1 = np.zeros(b.p1)

    def measure(self, y_s: np.ndarray, y_d: np.ndarray) -> None:
        b = self.b
        np.matmul(b.Cs, self.x, out=y_s)
        if b.q:
            np.matmul(b.Cw, self.w, out=self._tmp_p1)
            np.add(y_s, self._tmp_p1, out=y_s)
        np.matmul(b.Cd, self.x, out=y_d)

    def actuate(self, u: np.ndarray) -> None:
        b = self.b
        np.matmul(b.Ad, self.x, out=self._xn)
        np.matmul(b.Bd, u, out=self._tmp)
        np.add(self._xn, self._tmp, out=self._xn)
        self.x, self._xn = self._xn, self.x
        if b.q:
            np.matmul(b.Sd, self.w, out=self._wn)
            self.w, self._wn = self._wn, self.w


class LeaderStep:
    """The group exosystem x0[k+1] = A0d x0[k], y_d0 = C0 x0 (the leader's r_0 = y_d0)."""

    def __init__(self, bundle: LeaderBundle):
        self.b = bundle
        self.x0 = np.array(bundle.x_init, dtype=float)
        self._xn = np.zeros_like(self.x0)
        self.y = np.zeros(bundle.C0.shape[0])

    def output(self) -> np.ndarray:
        np.matmul(self.b.C0, self.x0, out=self.y)
        return self.y

    def advance(self) -> None:
        np.matmul(self.b.A0d, self.x0, out=self._xn)
        self.x0, self._xn = self._xn, self.x0


def tracking_error(b: AgentBundle, x: np.ndarray, w: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """e_i = Ds x + Dw w + D0 x0 of one step (recorder and simulator side; agents never see x0)."""
    e = b.Ds @ x + b.D0 @ x0
    if b.q:
        e = e + b.Dw @ w
    return e


def tracking_error_rows(Ds: np.ndarray, Dw: np.ndarray, D0: np.ndarray, X: np.ndarray, W: np.ndarray,
                        X0: np.ndarray) -> np.ndarray:
    """e_i = Ds x + Dw w + D0 x0 of many steps at once, one step a row of X, W, X0."""
    e = X @ Ds.T + X0 @ D0.T
    if W.shape[1]:          # q = 0: no offset exosystem
        e += W @ Dw.T
    return e
