"""From a design to the fixed-step maps an agent executes (an `AgentBundle`).

Two discretisations (`[time] discretization`), see docs/design.md:

"emulate" - the paper's continuous observer run at a fixed step. Over one step the agent
    integrates its own observer exactly, including its own innovation self-terms
    (-Ks Hs z and -d Kz Hd z, d = in-degree), with u, y_s, y_d and the neighbours' r_j held
    (zero-order hold). So Phi depends on d: one matrix set per in-degree that can occur.

"exact" - a sampled-data design that regulates e_i[k] to zero at the samples:
    * the reduced plant+exosystem xbar (Section 4.1) sampled exactly: Abar_d = expm(Abar dt),
      Bbar_d = ZOH (the exosystem block of Abar_d is the exact discrete exosystem);
    * discrete regulator equations Pi A22d = Ad Pi + A12d + Bd Gamma, Ds Pi + D2 = 0 and
      F_d with Ad + Bd F_d Schur (pole mapping of the continuous F), u = F_d xhat1 + (Gamma - F_d Pi) xhat2;
    * one observer on xbar itself (no chi coordinates, so no extraneous modes):
          xhat+ = Abar_d xhat + Bbar_d u + Gs (y_s - Cbar_s xhat) + Gd nu,  nu = zeta - zetahat.
      Gs corrects only the part of xbar that the agent's own y_s observes (a Kalman
      predictor gain on the observable block of the orthonormal Kalman decomposition of
      (Abar_d, Cbar_s)); Gd corrects only the complementary, y_s-unobservable part Vu
      (a Kalman predictor gain for (Auu, Cbar_2 Vu)). Both gains are Kalman predictor gains
      with a prescribed degree of stability alpha >= 0 (Anderson & Moore): the DARE of
      (A / r, C), r = exp(-alpha dt), gives G' with A / r - G' C Schur, and G = r G' puts
      every eigenvalue of A - G C inside the circle of radius r, i.e. each observer mode
      decays at least at alpha /s (alpha = 0: the plain stationary Kalman predictor).
      shared.design chooses alpha and the network weight to maximise the certified decay
      of the executed closed loop (docs/design.md, "Observer speed"). While the graph is empty the
      unobservable part therefore evolves exactly with Auu: its error grows no faster than
      the exosystem / unseen plant modes themselves, and what y_s sees keeps being corrected.
    * delay 1: nu of step k-1 is applied at step k with gain Phi Gd (the correction it would
      have made one step earlier, propagated by the observer map).
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
import scipy.linalg as sla

from .bundle import AgentBundle, LeaderBundle
from .errors import DesignError
from .gains import discrete_feedback, kalman_predictor_gain
from .linalg import is_schur, unobservable_subspace, zoh
from .observers import ContinuousObserver, unified_reduction
from .regulator import regulator_equations
from .scenario import AgentSpec, LeaderSpec, Scenario

# weights of the network gain's Riccati equation, per unit time (Q = q dt I, R = r / dt I)
LOCAL_Q, LOCAL_R = 1.0, 1.0
NETWORK_Q, NETWORK_R = 1.0, 1.0


@dataclass
class SampledDesign:
    """The exact sampled-data design of one agent (reported beside the continuous one)."""
    Fd: np.ndarray
    Pid: np.ndarray
    Gammad: np.ndarray
    Gs: np.ndarray
    Gd: np.ndarray
    Vu: np.ndarray
    regulator_residual: float


def plant_matrices(a: AgentSpec, dt: float):
    Ad, Bd = zoh(a.A, a.B, dt)
    Sd = sla.expm(a.S * dt) if a.q else np.zeros((0, 0))
    return Ad, Bd, Sd


def leader_bundle(L: LeaderSpec, dt: float) -> LeaderBundle:
    return LeaderBundle(dt=dt, A0d=sla.expm(L.A * dt), C0=L.C.copy(), x_init=L.x_init.copy())


def possible_degrees(sc: Scenario, agent_id: int) -> np.ndarray:
    """Every in-degree agent i can see: subset sums of each graph's in-edge weights
    (a fault can remove any subset of the active in-edges)."""
    idx = sc.node_index[agent_id]
    out = {0.0}
    for g in sc.graphs.values():
        w = [float(v) for v in g.adjacency[idx] if v > 0]
        for k in range(1, len(w) + 1):
            for c in combinations(w, k):
                out.add(float(sum(c)))
    return np.array(sorted(out))


def emulate_bundle(sc: Scenario, a: AgentSpec, co: ContinuousObserver) -> AgentBundle:
    dt = sc.dt
    degrees = possible_degrees(sc, a.id)
    Phis, Gams, Gss, Gds = [], [], [], []
    for d in degrees:
        M = co.Ac - co.Ks @ co.Hs - d * co.Kz @ co.Hd
        Phi, Psi = zoh(M, np.eye(M.shape[0]), dt)
        Phis.append(Phi); Gams.append(Psi @ co.Bc); Gss.append(Psi @ co.Ks); Gds.append(Psi @ co.Kz)
    Ad, Bd, Sd = plant_matrices(a, dt)
    Phi_open, Gamma_open = zoh(co.Ac, co.Bc, dt)          # the continuous observer's model alone
    return AgentBundle(agent_id=a.id, dt=dt, delay=sc.delay, discretization="emulate", own_ref="output",
                       Ad=Ad, Bd=Bd, Sd=Sd, Cs=a.Cs, Cw=a.Cw, Cd=a.Cd, Ds=a.Ds, Dw=a.Dw, D0=sc.leader.D,
                       x_init=a.x_init, w_init=a.w_init, degrees=degrees, Phi=np.array(Phis), Gamma=np.array(Gams),
                       Gs=np.array(Gss), Gd=np.array(Gds), Ku=co.Ku, Hd=co.Hd, W=co.W, E=co.E,
                       Phi_open=Phi_open, Gamma_open=Gamma_open)


def speed_gain(Ad: np.ndarray, C: np.ndarray, q: float, r: float, alpha: float, dt: float, *, who: str) -> np.ndarray:
    """Kalman predictor gain G with every eigenvalue of Ad - G C inside |z| < exp(-alpha dt)
    (the DARE of the scaled pair (Ad / rr, C), rr = exp(-alpha dt), Anderson & Moore's
    prescribed degree of stability); alpha = 0 is `kalman_predictor_gain` itself. Checked:
    the spectral radius of Ad - G C is below rr (to 1e-9)."""
    rr = float(np.exp(-alpha * dt))
    G = rr * kalman_predictor_gain(Ad / rr, C, q, r, who=who)
    rad = float(np.max(np.abs(np.linalg.eigvals(Ad - G @ C)))) if Ad.size else 0.0
    if rad > rr * (1 + 1e-9):
        raise DesignError(f"{who}: the observer gain for decay {alpha:g} /s leaves a mode of modulus {rad:.6g} "
                          f">= {rr:.6g}")
    return G


def exact_design(sc: Scenario, a: AgentSpec, F_cont: np.ndarray, network_weight: float = 1.0,
                 alpha: float = 0.0) -> tuple[AgentBundle, SampledDesign]:
    """The exact sampled-data design of agent `a` (module docstring). `network_weight`
    multiplies the process-noise weight of the network gain's Riccati equation (Q = w q dt I):
    above 1 a faster, below 1 a gentler correction from the neighbours; `alpha` (1/s) is the
    prescribed degree of stability of both observer gains (`speed_gain`). shared.design
    chooses both by the certificate of the executed closed loop."""
    dt, L = sc.dt, sc.leader
    who = f"agent {a.id} (sampled design)"
    red = unified_reduction(a, L)
    n, p1 = a.n, a.Cs.shape[0]
    Abd, Bbd = zoh(red.Abar, red.Bbar, dt)
    Ad, Bd = Abd[:n, :n], Bbd[:n]
    A12d, A22d = Abd[:n, n:], Abd[n:, n:]
    Fd = discrete_feedback(Ad, Bd, F_cont, a.A, a.B, dt, who=who)
    Pid, Gamd, reg_res = regulator_equations(Ad, Bd, A12d, A22d, a.Ds, red.D2, who=who)
    Cs_b, Cd_b = red.Cbar[:p1], red.Cbar[p1:]
    N = Abd.shape[0]
    # split xbar into what y_s observes (Vo) and what it does not (Vu)
    Vu = unobservable_subspace(Abd, Cs_b)
    Vo = sla.null_space(Vu.T) if Vu.shape[1] else np.eye(N)
    Gs = np.zeros((N, p1))
    if Vo.shape[1]:
        Go = speed_gain(Vo.T @ Abd @ Vo, Cs_b @ Vo, LOCAL_Q * dt, LOCAL_R / dt, alpha, dt, who=who)
        Gs = Vo @ Go
    Gd = np.zeros((N, Cd_b.shape[0]))
    if Vu.shape[1]:
        Hu = speed_gain(Vu.T @ Abd @ Vu, Cd_b @ Vu, network_weight * NETWORK_Q * dt, NETWORK_R / dt, alpha, dt,
                        who=who)
        Gd = Vu @ Hu
    Phi = Abd - Gs @ Cs_b
    Gd_used = Phi @ Gd if sc.delay == 1 else Gd
    Ku = np.hstack([Fd, Gamd - Fd @ Pid])
    Sd = sla.expm(a.S * dt) if a.q else np.zeros((0, 0))
    Ad_plant, Bd_plant = zoh(a.A, a.B, dt)
    bundle = AgentBundle(agent_id=a.id, dt=dt, delay=sc.delay, discretization="exact", own_ref="residual",
                         Ad=Ad_plant, Bd=Bd_plant, Sd=Sd, Cs=a.Cs, Cw=a.Cw, Cd=a.Cd, Ds=a.Ds, Dw=a.Dw, D0=L.D,
                         x_init=a.x_init, w_init=a.w_init, degrees=np.array([0.0]), Phi=Phi[None], Gamma=Bbd[None],
                         Gs=Gs[None], Gd=Gd_used[None], Ku=Ku, Hd=Cd_b, W=red.W, E=np.eye(N),
                         Phi_open=Abd, Gamma_open=Bbd, innovation="normalised")
    if not is_schur(Ad + Bd @ Fd):       # discrete_feedback guarantees it; keep the promise checked
        raise DesignError(f"{who}: no F_d makes A_d + B_d F_d Schur")
    return bundle, SampledDesign(Fd=Fd, Pid=Pid, Gammad=Gamd, Gs=Gs, Gd=Gd, Vu=Vu, regulator_residual=reg_res)
