"""The plant as it is run: the exact ZOH model and the effects of shared/plant_options.py.

`SimulatedPlant` integrates the plant and its individual exosystem exactly under zero-order
hold (x[k+1] = Ad x + B_d u_applied, w[k+1] = Sd w) with the bundle's true matrices (the
mismatched ones when `mismatch` > 0). `PlantEffects` is the one definition of measurement
noise, saturation and input disturbance; the simulator, the in-agent plant, the plant
process and the MuJoCo adapter all apply it, so the same seed gives the same numbers
everywhere. The adapter protocol around plants is in agent/adapters.py.

numpy only (the agent and plant processes import this module).
"""
from __future__ import annotations

import numpy as np

from shared.bundle import AgentBundle, LeaderBundle
from shared.exosystem import advance as _exo_advance, leader_state
from shared.plant_options import NOISE_STREAM, stream


class PlantEffects:
    """What lies between the controller and the plant (docs/plants.md):

        u_applied = clip(u, -u_max, u_max) + d,   y_meas = y + noise_std * n[k]

    n[k] is drawn from the agent's noise stream once per measurement, y_s first, then y_d,
    so the k-th measurement gets the same noise in `cornet simulate` and in a lockstep run.
    Preallocated; no allocation per step. `saturated` counts the steps a bound was active."""

    def __init__(self, b: AgentBundle):
        self.noise_std = float(b.noise_std)
        self.rng = stream(b.noise_seed, b.agent_id, NOISE_STREAM) if self.noise_std > 0 else None
        self.u_max = None if b.u_max is None else np.asarray(b.u_max, dtype=float)
        self.u_dist = None if b.u_dist is None else np.asarray(b.u_dist, dtype=float)
        self.nominal_input = self.u_max is None and self.u_dist is None
        self.u_applied = np.zeros(b.m)
        self._ns = np.zeros(b.p1)
        self._nd = np.zeros(b.p2)
        self.saturated = 0

    def corrupt(self, y_s: np.ndarray, y_d: np.ndarray) -> None:
        """Add this measurement's noise to y_s and y_d in place."""
        if self.rng is None:
            return
        self.rng.standard_normal(out=self._ns)
        self.rng.standard_normal(out=self._nd)
        self._ns *= self.noise_std
        self._nd *= self.noise_std
        y_s += self._ns
        y_d += self._nd

    def applied(self, u: np.ndarray) -> np.ndarray:
        """The input the plant receives for the controller's u (u itself when nominal)."""
        if self.nominal_input:
            return u
        ua = self.u_applied
        if self.u_max is not None:
            np.clip(u, -self.u_max, self.u_max, out=ua)
            if not np.array_equal(ua, u):
                self.saturated += 1
        else:
            ua[:] = u
        if self.u_dist is not None:
            ua += self.u_dist
        return ua


class SimulatedPlant:
    """Ground truth x, w of one agent; `measure` reads y_s, y_d (with noise), `actuate`
    advances one step (`fine`: one sub-step of dt / bundle.substeps) with u held."""

    def __init__(self, bundle: AgentBundle, fine: bool = False):
        b = bundle
        self.b = b
        self.effects = PlantEffects(b)
        if fine:
            if not b.substeps:
                raise ValueError(f"agent {b.agent_id}: the bundle has no sub-step matrices (designed before they existed)")
            self.Ad, self.Bd, self.Sd = b.sub_Ad, b.sub_Bd, b.sub_Sd
        else:
            self.Ad = b.Ad if b.plant_Ad is None else b.plant_Ad
            self.Bd = b.Bd if b.plant_Bd is None else b.plant_Bd
            self.Sd = b.Sd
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
        self.effects.corrupt(y_s, y_d)

    def actuate(self, u: np.ndarray) -> None:
        u = self.effects.applied(u)
        np.matmul(self.Ad, self.x, out=self._xn)
        np.matmul(self.Bd, u, out=self._tmp)
        np.add(self._xn, self._tmp, out=self._xn)
        self.x, self._xn = self._xn, self.x
        if self.b.q:
            np.matmul(self.Sd, self.w, out=self._wn)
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
        _exo_advance(self.b.A0d, self.x0, self._xn)
        self.x0, self._xn = self._xn, self.x0

    def restore(self, k: int) -> None:
        """The exact state of step k from the model and x0(0) (a restarted leader; no
        checkpoint needed: shared.exosystem.leader_state)."""
        np.copyto(self.x0, leader_state(self.b.A0d, self.b.x_init, k))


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
