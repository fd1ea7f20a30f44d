"""The paper's continuous closed loop written directly from its equations, as an
independent reference for `coordinator.analysis.reference` (which builds its generator from the
project's generic observer form, `shared/observers.py`, and `shared/certificate.py`).

Only the *gains* come from the design under test (F_i, Pi_i, Gamma_i, P, L_i, K_ai, K_si),
and each is checked here against its defining equation first; every structural matrix
(the compact system of Section 4.1, T_i, the shift matrices, S(eps), C) is built here
from the scenario. Supports scenarios without redundant modes (the shipped examples),
where W_i = I and xbar_i is [x_i; w_i; x0] (unified), [x_i; w_i] (Case I), [x_i; x0]
(Case II).

    unified  eq:observer-full, eq:output-x-hat, eq:control-full
    case1    eq:x-w-hat-special1, eq:observer-x0-special1, eq:control-special1
    case2    eq:observer-special2, eq:w-hat-special2, eq:control-special2
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla


def _obsv(A, C, k):
    return np.vstack([C @ np.linalg.matrix_power(A, j) for j in range(k)])


def _shift(p, k):
    M = np.zeros((p * k, p * k))
    M[: p * (k - 1), p:] = np.eye(p * (k - 1))
    return M


def _S(eps, p, k):
    return np.diag(np.concatenate([np.full(p, eps ** -(j + 1)) for j in range(k)]))


def _left_inverse_apply(T, v):
    """(T^T T)^{-1} T^T v by least squares."""
    return np.linalg.lstsq(T, v, rcond=None)[0]


class PaperClosedLoop:
    """s = [x_1, obs_1, ..., x_n, obs_n, w_1, ..., w_n, x0]; `rhs(s, adjacency)` is s'."""

    def __init__(self, fd):
        sc = fd.scenario
        self.sc, self.design = sc, fd.design
        L = sc.leader
        self.n0, self.p2 = L.A.shape[0], L.C.shape[0]
        self.agents = sc.agents
        self.ag = []
        for a in sc.agents:
            co = fd.continuous[a.id]
            assert co.reduction is None or not co.reduction.removed, "scenarios with redundant modes not covered"
            self.ag.append(self._agent(a, co, fd))
        sizes = [a.n + g["nobs"] for a, g in zip(self.agents, self.ag)]
        self.offs = np.cumsum([0] + sizes)
        N0 = self.offs[-1]
        self.w_offs = N0 + np.cumsum([0] + [a.q for a in self.agents])
        self.x0_off = self.w_offs[-1]
        self.N = self.x0_off + self.n0

    # ---------------------------------------------------------------- per design
    def _agent(self, a, co, fd):
        sc, L = self.sc, self.sc.leader
        n, q, n0, p1, p2 = a.n, a.q, self.n0, a.Cs.shape[0], self.p2
        g = {"F": co.F, "Pi": co.Pi, "Gamma": co.Gamma}
        if self.design == "unified":
            # Section 4.1 compact form with W = I: xbar = [x; w; x0], outputs [y_s; y_d - y_d0]
            Ab = sla.block_diag(a.A, a.S, L.A)
            Bb = np.vstack([a.B, np.zeros((q + n0, a.m))])
            Cb = np.block([[a.Cs, a.Cw, np.zeros((p1, n0))], [a.Cd, np.zeros((p2, q)), -L.C]])
            p = p1 + p2
            nbar = n0 + max(b.n + b.q for b in sc.agents)
            T = _obsv(Ab, Cb, nbar)
            Li = co.gains["L"]
            assert np.allclose(Li @ T, Cb @ np.linalg.matrix_power(Ab, nbar), atol=1e-8 * (1 + abs(Li).max()))
            Acal = _shift(p, nbar) + np.vstack([np.zeros((p * (nbar - 1), p * nbar)), Li])
            C = np.hstack([np.eye(p), np.zeros((p, p * (nbar - 1)))])
            Theta = np.diag(np.r_[np.ones(p1), sc.theta * np.ones(p2)])
            self._check_P(co.P, _shift(p, nbar), C, Theta)
            g.update(nobs=p * nbar, T=T, Acal=Acal, Bcal=T @ Bb, K=_S(sc.eps, p, nbar) @ co.P @ C.T, C=C, p1=p1)
        elif self.design == "case1":
            Ab = sla.block_diag(a.A, a.S)
            Bb = np.vstack([a.B, np.zeros((q, a.m))])
            Cb = np.hstack([a.Cs, a.Cw])
            Ka = co.gains["Ka"]
            assert np.linalg.eigvals(Ab + Ka @ Cb).real.max() < 0
            T0 = _obsv(L.A, L.C, n0)
            L0 = L.C @ np.linalg.matrix_power(L.A, n0) @ np.linalg.solve(T0.T @ T0, T0.T)
            A0cal = _shift(p2, n0) + np.vstack([np.zeros((p2 * (n0 - 1), p2 * n0)), L0])
            C0 = np.hstack([np.eye(p2), np.zeros((p2, p2 * (n0 - 1)))])
            self._check_P(co.P, _shift(p2, n0), C0, sc.theta * np.eye(p2))
            g.update(nobs=n + q + p2 * n0, Ab=Ab, Bb=Bb, Cb=Cb, Ka=Ka, T0=T0, A0cal=A0cal,
                     K0=_S(sc.eps, p2, n0) @ co.P @ C0.T, C0=C0)
        else:   # case2
            Ab = sla.block_diag(a.A, L.A)
            Bb = np.vstack([a.B, np.zeros((n0, a.m))])
            Cb = np.hstack([a.Cd, -L.C])
            nbar = n0 + max(b.n for b in sc.agents)
            T = _obsv(Ab, Cb, nbar)
            Li = co.gains["L"]
            assert np.allclose(Li @ T, Cb @ np.linalg.matrix_power(Ab, nbar), atol=1e-8 * (1 + abs(Li).max()))
            Acal = _shift(p2, nbar) + np.vstack([np.zeros((p2 * (nbar - 1), p2 * nbar)), Li])
            C = np.hstack([np.eye(p2), np.zeros((p2, p2 * (nbar - 1)))])
            self._check_P(co.P, _shift(p2, nbar), C, sc.theta * np.eye(p2))
            Ks = co.gains["Ks"]
            if q:
                assert np.linalg.eigvals(a.S + Ks @ a.Cw).real.max() < 0
            g.update(nobs=p2 * nbar + q, T=T, Acal=Acal, Bcal=T @ Bb, K=_S(sc.eps, p2, nbar) @ co.P @ C.T, C=C,
                     Ks=Ks)
        return g

    @staticmethod
    def _check_P(P, A, C, Theta):
        res = A @ P + P @ A.T - 2 * P @ C.T @ Theta @ C @ P + np.eye(A.shape[0])
        assert np.abs(res).max() < 1e-7 * max(1.0, np.abs(P).max()), "P does not solve the paper's Riccati equation"

    # ---------------------------------------------------------------- the loop
    def split(self, s):
        out = []
        for i, a in enumerate(self.agents):
            x = s[self.offs[i]:self.offs[i] + a.n]
            obs = s[self.offs[i] + a.n:self.offs[i + 1]]
            w = s[self.w_offs[i]:self.w_offs[i + 1]]
            out.append((x, obs, w))
        return out, s[self.x0_off:]

    def _estimates(self, a, g, obs):
        """x_hat_i, the regulator's exosystem estimate xbar_hat_i2, and yhat_i (the value
        agent i shares)."""
        n, q = a.n, a.q
        if self.design == "unified":
            xb = _left_inverse_apply(g["T"], obs)                 # eq:output-x-hat
            return xb[:n], xb[n:], g["C"][g["p1"]:] @ obs           # yhat_i = C_2 chi_hat_i
        if self.design == "case1":
            xb, chi0 = obs[:n + q], obs[n + q:]
            x0h = _left_inverse_apply(g["T0"], chi0)
            return xb[:n], np.concatenate([xb[n:], x0h]), a.Cd @ xb[:n] - g["C0"] @ chi0
        chi, wh = obs[:-q or None], obs[len(obs) - q:]
        xb = _left_inverse_apply(g["T"], chi)
        return xb[:n], np.concatenate([wh, xb[n:]]), g["C"] @ chi

    def rhs(self, s, adj):
        sc, L = self.sc, self.sc.leader
        parts, x0 = self.split(s)
        ds = np.zeros_like(s)
        est = [self._estimates(a, g, obs) for a, g, (x, obs, w) in zip(self.agents, self.ag, parts)]
        yd = [L.C @ x0] + [a.Cd @ x for a, (x, _, _) in zip(self.agents, parts)]       # y_d0, y_d1, ...
        yh = [np.zeros(self.p2)] + [e[2] for e in est]                                  # yhat_0 = 0
        for i, (a, g, (x, obs, w)) in enumerate(zip(self.agents, self.ag, parts)):
            xh, xb2, _ = est[i]
            u = g["F"] @ xh + (g["Gamma"] - g["F"] @ g["Pi"]) @ xb2                   # eq:control-*
            ys = a.Cs @ x + (a.Cw @ w if a.q else 0.0)
            zeta = sum(adj[i + 1, j] * (yd[i + 1] - yd[j]) for j in range(len(yd)))
            zeta_hat = sum(adj[i + 1, j] * (yh[i + 1] - yh[j]) for j in range(len(yh)))
            if self.design == "unified":                                                 # eq:observer-full
                p1 = g["p1"]
                innov = np.concatenate([ys - g["C"][:p1] @ obs, zeta - zeta_hat])
                dobs = g["Acal"] @ obs + g["Bcal"] @ u + g["K"] @ innov
            elif self.design == "case1":
                n, q = a.n, a.q
                xb, chi0 = obs[:n + q], obs[n + q:]
                dxb = g["Ab"] @ xb + g["Bb"] @ u + g["Ka"] @ (g["Cb"] @ xb - ys)       # eq:x-w-hat-special1
                dchi0 = g["A0cal"] @ chi0 - g["K0"] @ (zeta - zeta_hat)                # eq:observer-x0-special1
                dobs = np.concatenate([dxb, dchi0])
            else:
                q = a.q
                chi, wh = obs[:len(obs) - q], obs[len(obs) - q:]
                dchi = g["Acal"] @ chi + g["Bcal"] @ u + g["K"] @ (zeta - zeta_hat)    # eq:observer-special2
                dwh = a.S @ wh + g["Ks"] @ (a.Cs @ xh + a.Cw @ wh - ys) if q else wh   # eq:w-hat-special2
                dobs = np.concatenate([dchi, dwh])
            ds[self.offs[i]:self.offs[i] + a.n] = a.A @ x + a.B @ u                     # eq:state
            ds[self.offs[i] + a.n:self.offs[i + 1]] = dobs
            ds[self.w_offs[i]:self.w_offs[i + 1]] = a.S @ w                             # eq:disturbance
        ds[self.x0_off:] = L.A @ x0                                                     # eq:leader
        return ds

    def state0(self):
        """Plants and exosystems at their initial values, every observer at zero."""
        s = np.zeros(self.N)
        for i, a in enumerate(self.agents):
            s[self.offs[i]:self.offs[i] + a.n] = a.x_init
            s[self.w_offs[i]:self.w_offs[i + 1]] = a.w_init
        s[self.x0_off:] = self.sc.leader.x_init
        return s

    def errors(self, S):
        """e_i = D_si x_i + D_wi w_i + D_0 x0 (eq:output-error) for states S (rows)."""
        out = {}
        X0 = S[:, self.x0_off:]
        for i, a in enumerate(self.agents):
            e = S[:, self.offs[i]:self.offs[i] + a.n] @ a.Ds.T + X0 @ self.sc.leader.D.T
            if a.q:
                e = e + S[:, self.w_offs[i]:self.w_offs[i + 1]] @ a.Dw.T
            out[a.id] = e
        return out

    def jacobian(self, adj):
        """The loop is linear: its Jacobian is rhs applied to the unit vectors (for Radau)."""
        return np.column_stack([self.rhs(col, adj) for col in np.eye(self.N)])
