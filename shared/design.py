"""The whole design of a fleet: choose the design, check the assumptions, design every
agent's observer and controller, and produce the bundles the agents will execute.

`design_fleet(scenario)` is pure (no I/O); the CLI prints its report.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from . import checks as ck
from .bundle import AgentBundle, LeaderBundle
from .errors import DesignError
from .linalg import unobservable_modes
from .observers import ContinuousObserver, case1, case2, unified
from .plant_model import with_plant
from .sampled import SampledDesign, emulate_bundle, exact_design, leader_bundle
from .scenario import Scenario
from .switching import SwitchSchedule


@dataclass
class FleetDesign:
    scenario: Scenario
    design: str
    design_reason: str
    continuous: dict[int, ContinuousObserver]
    sampled: dict[int, SampledDesign]
    agents: dict[int, AgentBundle]          # the bundles of the scenario's discretisation
    leader: LeaderBundle
    schedule: SwitchSchedule
    graphs: dict
    checks: list
    dwell: dict
    warnings: list = field(default_factory=list)

    def bundles(self, discretization: str | None = None) -> dict[int, AgentBundle]:
        """Bundles for either discretisation (the scenario's by default)."""
        disc = discretization or self.scenario.discretization
        if disc == self.scenario.discretization:
            return self.agents
        return _bundles(self.scenario, disc, self.continuous)[0]


def choose_design(sc: Scenario) -> tuple[str, str]:
    if sc.design != "auto":
        return sc.design, f"design = \"{sc.design}\" in the scenario"
    if all(not unobservable_modes(a.A, a.Cs) for a in sc.agents):
        return "case1", "auto: every (A_i, C_si) is observable, so Case I (Corollary 1)"
    if all(not unobservable_modes(a.A, a.Cd) for a in sc.agents):
        return "case2", "auto: some (A_i, C_si) is not observable but every (A_i, C_di) is, so Case II (Corollary 2)"
    return "unified", "auto: neither every (A_i, C_si) nor every (A_i, C_di) is observable, so the unified observer"


def _bundles(sc: Scenario, disc: str, cont: dict[int, ContinuousObserver]):
    bundles, sampled = {}, {}
    for a in sc.agents:
        with _numerics(f"agent {a.id}", f"the {disc} fixed-step design"):
            if disc == "exact":
                bundles[a.id], sampled[a.id] = exact_design(sc, a, cont[a.id].F)
            else:
                bundles[a.id] = emulate_bundle(sc, a, cont[a.id])
            bundles[a.id] = with_plant(bundles[a.id], a, sc.dt)     # the plant as it is run
    return bundles, sampled


@contextmanager
def _numerics(who: str, what: str):
    """A numerical failure deep in scipy (singular system, overflow) still reaches the user
    as one message naming the agent, not as a traceback."""
    try:
        yield
    except (np.linalg.LinAlgError, ValueError, FloatingPointError, OverflowError) as exc:
        raise DesignError(f"{who}: {what} failed numerically: {exc}") from None


def design_fleet(sc: Scenario) -> FleetDesign:
    design, reason = choose_design(sc)
    L = sc.leader
    checks = [ck.leader_observable(L)]
    for a in sc.agents:
        checks += ck.assumption3(a, L)
        checks += ck.assumption4(a, L)
    for c in checks:
        if not c["ok"] and "fail" in c:
            raise DesignError(c["fail"])
    graphs = ck.graph_facts(sc)
    connected = {k: v for k, v in graphs.items() if v["spanning_tree"]}
    if not connected:
        detail = ", ".join(f"{k} (min Re eig L = {v['min_re_eig_L']:.4g})" for k, v in graphs.items())
        raise DesignError(f"no graph has a directed spanning tree rooted at the leader (node 0): {detail}; "
                          f"the leader's information can never reach every agent")
    min_re = min(v["min_re_eig_L"] for v in connected.values())
    bound = min_re if design == "unified" else 0.5 * min_re
    bound_txt = "min Re eig(L_k)" if design == "unified" else "min Re eig(L_k) / 2"
    theta_ok = sc.theta < bound
    checks.append(ck.check("theta below its bound", theta_ok,
                           f"theta = {sc.theta:g} must be < {bound_txt} = {bound:.4g} over the connected graphs "
                           f"{sorted(connected)} ({design})", theta=sc.theta, bound=bound))
    if not theta_ok:
        raise DesignError(f"[observer] theta = {sc.theta:g} is outside its bound for design {design}: it must be "
                          f"< {bound_txt} = {bound:.4g} (smallest over the connected graphs {sorted(connected)})")
    n0 = L.A.shape[0]
    nbar_u = n0 + max(a.n + a.q for a in sc.agents)
    nbar_2 = n0 + max(a.n for a in sc.agents)
    cont: dict[int, ContinuousObserver] = {}
    warnings: list[str] = []
    for a in sc.agents:
        with _numerics(f"agent {a.id}", f"the {design} design"):
            if design == "unified":
                co = unified(a, L, sc.eps, sc.theta, nbar_u)
            elif design == "case1":
                co = case1(a, L, sc.eps, sc.theta)
            else:
                co = case2(a, L, sc.eps, sc.theta, nbar_2)
        cont[a.id] = co
        warnings += co.warnings
    P = next(iter(cont.values())).P          # the same for every agent (A, C, Theta are common)
    ev = np.linalg.eigvalsh(P)
    dwell = ck.dwell_time_quantities(sc, graphs, float(ev.max()), float(ev.min()), design)
    checks.append(ck.check("paper's sufficient dwell-time condition (Lemma 3, alpha = 0.5)",
                           dwell["sufficient_condition_holds"],
                           f"T^c/T^d = {dwell['Tc_over_Td']:.4g} vs kappa* = {dwell['kappa_star']:.4g}; "
                           f"eps = {sc.eps:g} vs eps bound {dwell['eps_bound']:.4g} "
                           f"(lambda_max(P) = {dwell['lambda_max_P']:.4g}); sufficient only, see `cornet certify`",
                           informational=True))
    bundles, sampled = _bundles(sc, sc.discretization, cont)
    if sc.discretization == "emulate":
        sampled = {}
    # sampled design warnings are the same reductions; keep one copy
    return FleetDesign(scenario=sc, design=design, design_reason=reason, continuous=cont, sampled=sampled,
                       agents=bundles, leader=leader_bundle(L, sc.dt), schedule=SwitchSchedule(sc),
                       graphs=graphs, checks=checks, dwell=dwell, warnings=warnings)


def _m(M: np.ndarray) -> list:
    return np.asarray(M, dtype=float).tolist()


def report(fd: FleetDesign) -> dict:
    """The JSON document of `cornet design --json`."""
    sc = fd.scenario
    agents = {}
    for a in sc.agents:
        co = fd.continuous[a.id]
        d = {"F": _m(co.F), "Pi": _m(co.Pi), "Gamma": _m(co.Gamma), "W": _m(co.W),
             "removed_modes": [[z.real, z.imag] for z in (co.reduction.removed if co.reduction else [])],
             "regulator_residual": co.regulator_residual, "riccati_residual": co.riccati_residual}
        if "Ka" in co.gains:
            d["Ka"] = _m(co.gains["Ka"])
        if "Ks" in co.gains and co.gains["Ks"].size:
            d["Ks"] = _m(co.gains["Ks"])
        if a.id in fd.sampled:
            s = fd.sampled[a.id]
            d["sampled"] = {"Fd": _m(s.Fd), "Pi": _m(s.Pid), "Gamma": _m(s.Gammad),
                            "y_s_unobservable_dim": int(s.Vu.shape[1]), "regulator_residual": s.regulator_residual}
        agents[str(a.id)] = d
    return {"scenario": sc.name, "design": fd.design, "design_reason": fd.design_reason, "eps": sc.eps,
            "theta": sc.theta, "dt": sc.dt, "discretization": sc.discretization, "delay": sc.delay,
            "agents": agents,
            "graphs": {k: {"spanning_tree": v["spanning_tree"], "min_re_eig_L": v["min_re_eig_L"]}
                       for k, v in fd.graphs.items()},
            "dwell_time": fd.dwell, "checks": fd.checks, "warnings": fd.warnings}
