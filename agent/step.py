"""One agent's fixed-step update: observers and controller, nothing else.

The in-process simulator (coordinator/analysis/simulate.py) and the agent process
(agent/process.py) both drive this class, so a lockstep distributed run reproduces the
simulation bit for bit. It knows the math; the loop around it knows time and messages.

Per step k (see shared/bundle.py for the equations):

    observe(k, y_s, y_d)   -> u[k], yhat[k], r[k] = y_d[k] - yhat[k]   (publish y_d, yhat)
    advance(count, w, r)   -> z[k+1] from the neighbour values of step m = k - delay

Arrays are preallocated; a step performs no allocation and no dictionary lookup (the
observer mode and the network gain - Gd, or Gd / d for a bundle whose innovation is
"normalised" - are looked up only when the in-degree d changes, i.e. at a switch or fault).
"""
from __future__ import annotations

import numpy as np

from shared.bundle import AgentBundle


class AgentStep:
    def __init__(self, bundle: AgentBundle, max_neighbours: int = 16):
        b = bundle
        self.bundle = b
        self.delay = int(b.delay)
        self.z = np.zeros(b.nz)
        self.u = np.zeros(b.m)
        self.yhat = np.zeros(b.p2)
        self.r = np.zeros(b.p2)
        self.k = -1
        # own values by step index, for the delayed innovation (ring of delay + 1 slots)
        slots = self.delay + 1
        self._own_hist = np.zeros((slots, b.p2))   # r_i (exact) or y_di (emulate) of step m
        self._ys_cur = np.zeros(b.p1)
        self._use_residual = b.own_ref == "residual"
        self._nu = np.zeros(b.p2)
        self._tmp_p2 = np.zeros(b.p2)
        self._z_next = np.zeros(b.nz)
        self._acc = np.zeros(b.nz)
        self.max_neighbours = max_neighbours
        self._degree = None
        self._set_mode(0.0)

    # ------------------------------------------------------------------ per step
    def observe(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> None:
        """Take the measurements of step k; compute u[k], yhat[k] and r[k]."""
        b = self.bundle
        self.k = k
        np.matmul(b.Ku, self.z, out=self.u)
        np.matmul(b.Hd, self.z, out=self.yhat)
        np.subtract(y_d, self.yhat, out=self.r)
        self._ys_cur[:] = y_s
        self._own_hist[k % (self.delay + 1)] = self.r if self._use_residual else y_d

    def advance(self, count: int, weights: np.ndarray, r_nb: np.ndarray) -> None:
        """z[k] -> z[k+1] using the `count` neighbour values of step m = k - delay:
        weights[j] = a_ij(m) > 0 and r_nb[j] = r_j[m] (the leader's r_0 is y_d0).
        Before step `delay` there is no step m: pass count = 0."""
        degree = 0.0
        for j in range(count):
            degree += weights[j]
        if degree != self._degree:
            self._set_mode(degree)
        nu = self._nu
        if count:
            own = self._own_hist[(self.k - self.delay) % (self.delay + 1)]
            np.multiply(own, degree, out=nu)
            for j in range(count):
                np.multiply(r_nb[j], weights[j], out=self._tmp_p2)
                np.subtract(nu, self._tmp_p2, out=nu)
        else:
            nu.fill(0.0)
        zn = self._z_next
        np.matmul(self._Phi, self.z, out=zn)
        np.matmul(self._Gamma, self.u, out=self._acc); np.add(zn, self._acc, out=zn)
        np.matmul(self._Gs, self._ys_cur, out=self._acc); np.add(zn, self._acc, out=zn)
        np.matmul(self._Gd, nu, out=self._acc); np.add(zn, self._acc, out=zn)
        self.z, self._z_next = zn, self.z

    def predict(self) -> None:
        """A step the agent could not execute (an overrun, a pause): propagate its model
        alone, z+ = Phi_open z + Gamma_open u with the held u, no measurement, no message.
        For the exact design this is the sampled plant and exosystems themselves, so the
        estimate error is what it was; without it the estimate would stand still while
        plant and exosystems move on. Not a catch-up: nothing is published or received."""
        b = self.bundle
        if b.Phi_open is None:
            return
        zn = self._z_next
        np.matmul(b.Phi_open, self.z, out=zn)
        np.matmul(b.Gamma_open, self.u, out=self._acc)
        np.add(zn, self._acc, out=zn)
        self.z, self._z_next = zn, self.z

    # ------------------------------------------------------------------ helpers
    def _set_mode(self, degree: float) -> None:
        b = self.bundle
        mode = b.mode_of(degree)
        # the mode's matrices as views held until the next change (no view made per step)
        self._Phi, self._Gamma, self._Gs = b.Phi[mode], b.Gamma[mode], b.Gs[mode]
        self._Gd = b.network_gain(degree)      # Gd, or Gd / degree (normalised)
        self._degree = degree

    def estimate(self) -> np.ndarray:
        """xbar_hat = E z (telemetry only)."""
        return self.bundle.E @ self.z
