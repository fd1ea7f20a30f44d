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
from .certificate import Certificate, continuous_monodromy, discrete_monodromy
from .errors import DesignError
from .linalg import unobservable_modes
from .observers import ContinuousObserver, case1, case2, unified
from .plant_model import with_plant
from .sampled import SampledDesign, emulate_bundle, exact_design, leader_bundle
from .scenario import Scenario
from .switching import SwitchSchedule

# [observer] values chosen when absent (or "auto"); docs/design.md, "eps and theta"
THETA_MARGIN = 0.5                                          # theta = THETA_MARGIN * its bound
NETWORK_WEIGHTS = (1e-4, 1e-2, 1e2, 1e4)     # tried (exact design) when the unit weight does not converge
EPS_TIE = 0.01                                              # rates within 1 % tie: largest eps
EPS_GRID = tuple(float(e) for e in np.round(np.arange(0.05, 1.0001, 0.05), 4))   # eps candidates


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
    certificate: Certificate | None = None  # of the executed fixed-step system on the switching signal
    choices: dict = field(default_factory=dict)   # "eps", "theta": value, whether chosen, why

    def bundles(self, discretization: str | None = None) -> dict[int, AgentBundle]:
        """Bundles for either discretisation (the scenario's by default)."""
        disc = discretization or self.scenario.discretization
        if disc == self.scenario.discretization:
            return self.agents
        return _bundles(self.scenario, disc, self.continuous, self.choices["network_weight"]["value"]
                        if disc == "exact" else 1.0)[0]


def choose_design(sc: Scenario) -> tuple[str, str]:
    if sc.design != "auto":
        return sc.design, f"design = \"{sc.design}\" in the scenario"
    if all(not unobservable_modes(a.A, a.Cs) for a in sc.agents):
        return "case1", "auto: every (A_i, C_si) is observable, so Case I (Corollary 1)"
    if all(not unobservable_modes(a.A, a.Cd) for a in sc.agents):
        return "case2", "auto: some (A_i, C_si) is not observable but every (A_i, C_di) is, so Case II (Corollary 2)"
    return "unified", "auto: neither every (A_i, C_si) nor every (A_i, C_di) is observable, so the unified observer"


def _bundles(sc: Scenario, disc: str, cont: dict[int, ContinuousObserver], network_weight: float = 1.0):
    bundles, sampled = {}, {}
    for a in sc.agents:
        with _numerics(f"agent {a.id}", f"the {disc} fixed-step design"):
            if disc == "exact":
                bundles[a.id], sampled[a.id] = exact_design(sc, a, cont[a.id].F, network_weight)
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
    choices = {}
    if sc.theta is None:
        theta = THETA_MARGIN * bound
        choices["theta"] = {"value": theta, "chosen": True,
                            "reason": f"{THETA_MARGIN:g} x its bound {bound_txt} = {bound:.4g} over the connected "
                                      f"graphs {sorted(connected)} ({design})"}
        sc = sc.with_overrides(theta=theta)
    else:
        choices["theta"] = {"value": sc.theta, "chosen": False, "reason": "[observer] theta in the scenario"}
    theta_ok = sc.theta < bound
    checks.append(ck.check("theta below its bound", theta_ok,
                           f"theta = {sc.theta:g} must be < {bound_txt} = {bound:.4g} over the connected graphs "
                           f"{sorted(connected)} ({design})", theta=sc.theta, bound=bound))
    if not theta_ok:
        raise DesignError(f"[observer] theta = {sc.theta:g} is outside its bound for design {design}: it must be "
                          f"< {bound_txt} = {bound:.4g} (smallest over the connected graphs {sorted(connected)}); "
                          f"omit theta (or theta = \"auto\") to have it chosen")
    if sc.eps is None:
        eps, why = choose_eps(sc, design)
        choices["eps"] = {"value": eps, "chosen": True, **why}
        sc = sc.with_overrides(eps=eps)
    else:
        choices["eps"] = {"value": sc.eps, "chosen": False, "reason": "[observer] eps in the scenario"}
    cont = _continuous_designs(sc, design)
    warnings: list[str] = [w for co in cont.values() for w in co.warnings]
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
    with _numerics("the fleet", "the certificate of the executed fixed-step system"):
        cert = executed_certificate(sc, bundles)
    choices["network_weight"] = {"value": 1.0, "chosen": False,
                                 "reason": "unit weights of the network gain's Riccati equation (default)"}
    if cert is not None and not cert.converges and sc.discretization == "exact":
        found = _search_network_weight(sc, cont, cert)
        if found is not None:
            w, bundles, sampled, best = found
            choices["network_weight"] = {
                "value": w, "chosen": True,
                "reason": f"with unit weights the executed system is certified not to converge (rho = {cert.rho:.3g}, "
                          f"decay rate {cert.decay_rate:+.3g} /s); of the weights {[1.0, *NETWORK_WEIGHTS]} of the "
                          f"network gain's Riccati equation, {w:g} gives the best certified decay, "
                          f"{best.decay_rate:+.3g} /s"}
            cert = best
    checks.append(_certificate_check(sc, cert))
    # sampled design warnings are the same reductions; keep one copy
    return FleetDesign(scenario=sc, design=design, design_reason=reason, continuous=cont, sampled=sampled,
                       agents=bundles, leader=leader_bundle(L, sc.dt), schedule=SwitchSchedule(sc),
                       graphs=graphs, checks=checks, dwell=dwell, warnings=warnings, certificate=cert,
                       choices=choices)


def _search_network_weight(sc: Scenario, cont, unit: Certificate):
    """(weight, bundles, sampled, certificate) of NETWORK_WEIGHTS with the best certified
    decay rate, if it converges; None otherwise (the unit weight's refusal stands)."""
    best = None
    for w in NETWORK_WEIGHTS:
        b, smp = _bundles(sc, "exact", cont, w)
        with _numerics("the fleet", "the certificate of the executed fixed-step system"):
            c = executed_certificate(sc, b)
        if c.converges and (best is None or c.decay_rate < best[3].decay_rate):
            best = (w, b, smp, c)
    return best


def _continuous_designs(sc: Scenario, design: str) -> dict[int, ContinuousObserver]:
    """Every agent's continuous observer and controller for the scenario's eps and theta."""
    L = sc.leader
    n0 = L.A.shape[0]
    nbar_u = n0 + max(a.n + a.q for a in sc.agents)
    nbar_2 = n0 + max(a.n for a in sc.agents)
    cont = {}
    for a in sc.agents:
        with _numerics(f"agent {a.id}", f"the {design} design"):
            if design == "unified":
                cont[a.id] = unified(a, L, sc.eps, sc.theta, nbar_u)
            elif design == "case1":
                cont[a.id] = case1(a, L, sc.eps, sc.theta)
            else:
                cont[a.id] = case2(a, L, sc.eps, sc.theta, nbar_2)
    return cont


def signal_segments(sc: Scenario) -> tuple[list[tuple[str, float]], bool]:
    """(graph, duration) pairs whose product decides convergence, and whether they are one
    period of a periodic signal. A one-shot signal (repeat = false) and a recorded trace keep
    their last graph for ever after a finite transient, so that graph alone decides
    (duration: one step). A drawn or live signal has no such product: [] (its class
    certificate is `cornet certify`'s, shared/class_certificate.py)."""
    sw = sc.switching
    if sw.kind == "periodic":
        if sw.repeat:
            return list(sw.sequence), True
        return [(sw.sequence[-1][0], sc.dt)], False
    if sw.kind == "trace":
        return [(sw.trace[-1][1], sc.dt)], False
    return [], False


def _kept_graph(sc: Scenario) -> str:
    segs, _ = signal_segments(sc)
    return segs[-1][0]


def executed_certificate(sc: Scenario, bundles: dict[int, AgentBundle]) -> Certificate | None:
    """Monodromy of the fixed-step maps the agents execute (shared/certificate.py), over one
    period of the scenario's switching signal (or its last graph, for a one-shot signal or a
    trace); None for a drawn or live signal (no single product decides it)."""
    segs, _ = signal_segments(sc)
    if not segs:
        return None
    steps = [(sc.graphs[g].adjacency, max(1, int(round(d / sc.dt)))) for g, d in segs]
    return discrete_monodromy([bundles[i] for i in sc.agent_ids], steps, sc.dt, sc.delay)


def _certificate_check(sc: Scenario, cert: Certificate | None) -> dict:
    name = f"executed fixed-step system certified ({sc.discretization}, dt = {sc.dt:g} s, delay {sc.delay})"
    if cert is None:
        return ck.check(name, True, f"a {sc.switching.kind} signal has no single period: `cornet certify` gives the "
                                    f"certificate of its whole class (worst case and sampled rate)",
                        informational=True, periodic=False)
    _, periodic = signal_segments(sc)
    over = (f"over one {cert.period:g} s period of the switching signal" if periodic
            else f"under the last graph {_kept_graph(sc)!r}, which the signal keeps")
    verdict = "converges" if cert.converges else "does not converge"
    return ck.check(name, cert.converges, f"monodromy {over}: rho = {cert.rho:.4g}, decay rate {cert.decay_rate:+.4g} /s: "
                                          f"{verdict}", rho=cert.rho, decay_rate=cert.decay_rate, periodic=periodic)


def certificate_doc(fd: FleetDesign) -> dict | None:
    """The executed system's certificate as JSON: rho, period, decay rate, verdict."""
    c = fd.certificate
    if c is None:
        return None
    return {"rho": c.rho, "period": c.period, "decay_rate": c.decay_rate, "converges": c.converges,
            "periodic": signal_segments(fd.scenario)[1]}


def require_convergent(fd: FleetDesign) -> None:
    """Refuse (DesignError, exit 2) a design whose executed system is certified not to
    converge, naming the system, rho, the decay rate and what to change."""
    c, sc = fd.certificate, fd.scenario
    if c is None or c.converges:
        return
    if sc.discretization == "emulate":
        change = ("use discretization = \"exact\" (the sampled-data design) or a smaller dt or eps: the emulated "
                  "high-gain observer is a stiff explicit coupling at this step")
    else:
        change = ("give the graphs with a spanning tree more of each period (the agents' unseen modes grow while no "
                  "information reaches them), or check that every agent is reached by the leader in the signal "
                  f"(no weight of the network gain's Riccati equation in {[1.0, *NETWORK_WEIGHTS]} converges either)")
    _, periodic = signal_segments(sc)
    over = f"over one {c.period:g} s period" if periodic else f"under the last graph {_kept_graph(sc)!r}"
    raise DesignError(f"the executed fixed-step design ({sc.discretization}, dt = {sc.dt:g} s, delay {sc.delay}) is "
                      f"certified not to converge on the switching signal: monodromy {over} rho = {c.rho:.4g}, "
                      f"decay rate {c.decay_rate:+.4g} /s; {change}; --force runs it anyway")


def choose_eps(sc: Scenario, design: str) -> tuple[float, dict]:
    """eps of EPS_GRID with the best certified decay rate of the continuous design (the
    monodromy of `cornet certify --eps-sweep`) on the scenario's switching signal."""
    segs, periodic = signal_segments(sc)
    if not segs:           # a drawn or live signal: its graphs in turn, 1 s each, as the proxy period
        segs = [(g, 1.0) for g in sc.switching.used_graphs]
    elif not periodic:
        segs = [(segs[0][0], 1.0)]
    adj = [(sc.graphs[g].adjacency, d) for g, d in segs]
    plants = [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents]
    rates = []
    for eps in EPS_GRID:
        cont = _continuous_designs(sc.with_overrides(eps=eps), design)
        with _numerics("the fleet", f"the continuous certificate at eps = {eps:g}"):
            c = continuous_monodromy([cont[i] for i in sc.agent_ids], plants, adj)
        rates.append(c.decay_rate)
    # ties (the slowest mode is often the plant's own A + B F, whatever eps): within 1 % of
    # the best rate, the largest eps, i.e. the lowest observer gain
    top = min(rates)
    k = max(j for j, r in enumerate(rates) if r <= top + EPS_TIE * abs(top))
    best, rate = EPS_GRID[k], rates[k]
    grid = f"eps in {EPS_GRID[0]:g}..{EPS_GRID[-1]:g} step {EPS_GRID[1] - EPS_GRID[0]:g}"
    tied = [EPS_GRID[j] for j, r in enumerate(rates) if r <= top + EPS_TIE * abs(top) and j != k]
    tie = f" (tied within 1 % by eps = {', '.join(f'{e:g}' for e in tied)}: the largest, lowest-gain one)" if tied else ""
    if rate < 0:
        reason = f"the best certified decay rate of the continuous design, {rate:+.4g} /s, over {grid}{tie}"
    else:
        reason = (f"no eps of {grid} makes the continuous design converge; the least growth, {rate:+.4g} /s "
                  f"(the executed {sc.discretization} design is certified on its own)")
    return best, {"reason": reason, "continuous_decay_rate": rate,
                  "sweep": [{"eps": e, "continuous_decay_rate": r} for e, r in zip(EPS_GRID, rates)]}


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
            "theta": sc.theta, "observer_choices": fd.choices,
            "certificate": certificate_doc(fd), "dt": sc.dt, "discretization": sc.discretization, "delay": sc.delay,
            "agents": agents,
            "graphs": {k: {"spanning_tree": v["spanning_tree"], "min_re_eig_L": v["min_re_eig_L"]}
                       for k, v in fd.graphs.items()},
            "dwell_time": fd.dwell, "checks": fd.checks, "warnings": fd.warnings}
