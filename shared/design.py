"""The whole design of a fleet: choose the design, check the assumptions, design every
agent's observer and controller, and produce the bundles the agents will execute.

`design_fleet(scenario)` is pure (no I/O); the CLI prints its report.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field, replace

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
ALPHA_FACTORS = (0.0, 0.5, 1.0, 2.0, 4.0)   # observer decay alpha tried, in units of |plant floor|
SPEED_WEIGHTS = (1.0, 1e2)                  # network weights tried with every alpha
NETWORK_WEIGHTS = (1e-4, 1e-2, 1e2, 1e4)     # then these with alpha = 0 (the last resort)
RATE_FLOOR_TOL = 1e-3                       # a rate within 0.1 % of the plant's floor stops the search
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
    rates: dict = field(default_factory=dict)     # decay_rates: continuous and executed, their ratio

    def bundles(self, discretization: str | None = None) -> dict[int, AgentBundle]:
        """Bundles for either discretisation (the scenario's by default)."""
        disc = discretization or self.scenario.discretization
        if disc == self.scenario.discretization:
            return self.agents
        if disc == "emulate":
            return _bundles(self.scenario, disc, self.continuous)[0]
        # the scenario runs emulate: the exact design's speed chosen as for an exact scenario
        return choose_observer_speed(self.scenario.with_overrides(discretization="exact"), self.continuous)[0]


def choose_design(sc: Scenario) -> tuple[str, str]:
    if sc.design != "auto":
        return sc.design, f"design = \"{sc.design}\" in the scenario"
    if all(not unobservable_modes(a.A, a.Cs) for a in sc.agents):
        return "case1", "auto: every (A_i, C_si) is observable, so Case I (Corollary 1)"
    if all(not unobservable_modes(a.A, a.Cd) for a in sc.agents):
        return "case2", "auto: some (A_i, C_si) is not observable but every (A_i, C_di) is, so Case II (Corollary 2)"
    return "unified", "auto: neither every (A_i, C_si) nor every (A_i, C_di) is observable, so the unified observer"


def _design_key(a, F: np.ndarray) -> tuple:
    """What agent a's exact design depends on besides the scenario's dt, delay and leader
    (shared/sampled.py exact_design): its model matrices and its continuous F; not its id,
    initial state or plant options (filled in per agent)."""
    return tuple((x.shape, x.tobytes()) for x in (a.A, a.B, a.Cs, a.Cd, a.Ds, a.S, a.Cw, a.Dw, F))


def _bundles(sc: Scenario, disc: str, cont: dict[int, ContinuousObserver], network_weight: float = 1.0,
             alpha: float = 0.0):
    bundles, sampled = {}, {}
    # agents of one model share their exact design (a 1,000-agent fleet of three plant types
    # solves three sets of Riccati equations, not 1,000): computed once, its id and initial
    # state replaced
    done: dict[tuple, tuple] = {}
    for a in sc.agents:
        with _numerics(f"agent {a.id}", f"the {disc} fixed-step design"):
            if disc == "exact":
                key = _design_key(a, cont[a.id].F)
                if key not in done:
                    done[key] = exact_design(sc, a, cont[a.id].F, network_weight, alpha)
                b, smp = done[key]
                bundles[a.id] = replace(b, agent_id=a.id, x_init=a.x_init, w_init=a.w_init)
                sampled[a.id] = smp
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


def design_fleet(sc: Scenario, speed: tuple[float, float] | None = None) -> FleetDesign:
    """The whole design of the scenario. `speed` (observer decay, network weight): the
    executed exact design's speed given instead of chosen (`design_for_replay`)."""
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
    # theta enters only the continuous observer: the executed exact design does not use it,
    # so there its bound is a fact about the continuous reference, not a refusal
    uses_theta = sc.discretization == "emulate"
    checks.append(ck.check("theta below its bound", theta_ok,
                           f"theta = {sc.theta:g} must be < {bound_txt} = {bound:.4g} over the connected graphs "
                           f"{sorted(connected)} ({design})" +
                           ("" if uses_theta else "; theta is used by the continuous design only (the executed "
                                                  "exact design has no theta)"),
                           theta=sc.theta, bound=bound, **({} if uses_theta or theta_ok else {"informational": True})))
    theta_warning = None
    if not theta_ok and not uses_theta:
        theta_warning = (f"[observer] theta = {sc.theta:g} is outside its bound {bound_txt} = {bound:.4g}: the continuous "
                         f"design (the reference and the paper's conditions) is outside the paper's assumptions; the "
                         f"executed exact design does not use theta")
    if not theta_ok and uses_theta:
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
    warnings: list[str] = [w for co in cont.values() for w in co.warnings] + ([theta_warning] if theta_warning else [])
    P = next(iter(cont.values())).P          # the same for every agent (A, C, Theta are common)
    ev = np.linalg.eigvalsh(P)
    Ls = [co.gains["L"] if "L" in co.gains else co.gains.get("L0") for co in cont.values()]
    dwell = ck.dwell_time_quantities(sc, graphs, float(ev.max()), float(ev.min()), design,
                                     Ls=None if any(x is None for x in Ls) else Ls)
    checks.append(ck.check("paper's sufficient condition (Lemma 3 in full, alpha = 0.5)",
                           dwell["sufficient_condition_holds"],
                           ck.lemma3_detail(dwell, sc.eps) + "; sufficient only, it speaks about the continuous "
                           "design: `cornet certify` gives the exact verdicts", informational=True))
    with _numerics("the fleet", "the certificate of the executed fixed-step system"):
        bundles, sampled, cert, speed = choose_observer_speed(sc, cont, speed)
    if sc.discretization == "emulate":
        sampled = {}
    choices["network_weight"] = {"value": speed["network_weight"], "chosen": speed["chosen"], "reason": speed["reason"]}
    choices["observer_decay"] = {"value": speed["alpha"], "chosen": speed["chosen"], "reason": speed["reason"],
                                 "tried": speed["tried"]}
    checks.append(_certificate_check(sc, cert))
    with _numerics("the fleet", "the certificate of the continuous design"):
        rates = decay_rates(sc, cont, bundles)
    # sampled design warnings are the same reductions; keep one copy
    return FleetDesign(scenario=sc, design=design, design_reason=reason, continuous=cont, sampled=sampled,
                       agents=bundles, leader=leader_bundle(L, sc.dt), schedule=SwitchSchedule(sc),
                       graphs=graphs, checks=checks, dwell=dwell, warnings=warnings, certificate=cert,
                       choices=choices, rates=rates)


def decay_rates(sc: Scenario, cont: dict[int, ContinuousObserver], bundles) -> dict:
    """Certified decay rates (1/s) of the continuous design and of the executed fixed-step
    design over the same `objective_segments`, their ratio (executed / continuous: >= 1 means
    the executed loop is at least as fast), the plant's floor and the executed error's growth
    while the graph is empty (the empty-graph tolerance does not depend on the observer gains
    of the exact design: with no neighbour, the y_s-unseen part runs open loop)."""
    segs, over = objective_segments(sc)
    plants = [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents]
    c = continuous_monodromy([cont[i] for i in sc.agent_ids], plants,
                             [(sc.graphs[g].adjacency, d) for g, d in segs]).decay_rate
    e = _objective_rate(sc, bundles)
    empty = [g for g in sc.graphs if not ck.has_spanning_tree_from_leader(sc.graphs[g])]
    grow = None
    if empty:
        grow = discrete_monodromy([bundles[i] for i in sc.agent_ids], [(sc.graphs[empty[0]].adjacency, 1)], sc.dt,
                                  sc.delay).decay_rate
    return {"continuous": c, "executed": e, "ratio": (e / c) if c < 0 else None, "over": over,
            "plant_floor": plant_floor(sc, cont), "executed_growth_while_empty": grow,
            "certified": bool(signal_segments(sc)[0])}


def plant_floor(sc: Scenario, cont: dict[int, ContinuousObserver]) -> float:
    """max_i max Re eig(A_i + B_i F_i) (1/s): no design of the observers decays faster, since
    the plant's closed loop is a diagonal block of every step map (docs/design.md)."""
    return float(max(np.linalg.eigvals(a.A + a.B @ cont[a.id].F).real.max() for a in sc.agents))


def objective_segments(sc: Scenario) -> tuple[list[tuple[str, float]], str]:
    """(graph, seconds) over which the design's choices (eps, observer speed) are scored,
    and what they are: one period of a periodic signal; the kept last graph of a one-shot
    signal or trace (1 s of it); for a drawn or live signal, its graphs in turn, 1 s each
    (a proxy: no single product decides such a signal, `cornet certify` gives its class)."""
    segs, periodic = signal_segments(sc)
    if not segs:
        names = sc.switching.graphs or tuple(sc.graphs)
        return [(g, 1.0) for g in names], "its graphs in turn, 1 s each (proxy of the class)"
    if not periodic:
        return [(segs[0][0], 1.0)], f"the kept last graph {segs[0][0]!r}"
    return segs, f"one {sum(d for _, d in segs):g} s period of the switching signal"


def _objective_rate(sc: Scenario, bundles) -> float:
    segs, _ = objective_segments(sc)
    steps = [(sc.graphs[g].adjacency, max(1, int(round(d / sc.dt)))) for g, d in segs]
    return discrete_monodromy([bundles[i] for i in sc.agent_ids], steps, sc.dt, sc.delay).decay_rate


def speed_candidates(floor: float) -> list[tuple[float, float]]:
    """(alpha, network weight) in the order they are tried: gentlest first."""
    unit = max(abs(floor), 1e-3)
    out = [(f * unit, w) for f in ALPHA_FACTORS for w in SPEED_WEIGHTS]
    return out + [(0.0, w) for w in NETWORK_WEIGHTS if w not in SPEED_WEIGHTS]


def design_for_replay(base: Scenario, replay: Scenario) -> FleetDesign:
    """The design of `replay` (the scenario with a recorded or counterexample switching trace)
    with the executed design's speed of `base` (the scenario with its own signal): a replayed
    signal runs through the design the scenario gets, not one chosen for the trace."""
    if base is replay or base.discretization != "exact":
        return design_fleet(replay)
    ch = design_fleet(base).choices
    return design_fleet(replay, speed=(ch["observer_decay"]["value"], ch["network_weight"]["value"]))


def choose_observer_speed(sc: Scenario, cont: dict[int, ContinuousObserver], given: tuple[float, float] | None = None):
    """(bundles, sampled, certificate, choice) of the executed design. For the exact design,
    the observer decay alpha (shared.sampled.speed_gain) and the network weight are chosen
    among `speed_candidates` to maximise the certified decay rate of the executed closed loop
    over `objective_segments`; the search stops as soon as a candidate reaches the plant's
    own floor (`plant_floor`, within RATE_FLOOR_TOL): nothing decays faster. Ties within
    EPS_TIE of the best: the gentlest. The emulated design has no such choice."""
    if sc.discretization == "emulate":
        bundles, sampled = _bundles(sc, "emulate", cont)
        return bundles, sampled, executed_certificate(sc, bundles), {
            "alpha": 0.0, "network_weight": 1.0, "chosen": False, "tried": [],
            "reason": "the emulated continuous observer (no sampled gains to choose)"}
    floor = plant_floor(sc, cont)
    if given is not None:
        alpha, w = given
        bundles, sampled = _bundles(sc, "exact", cont, w, alpha)
        return bundles, sampled, executed_certificate(sc, bundles), {
            "alpha": alpha, "network_weight": w, "chosen": False, "tried": [], "floor": floor,
            "reason": "given: the executed design of the scenario's own switching signal (a replayed signal "
                      "keeps the design the scenario gets)"}
    tried, best = [], None
    for alpha, w in speed_candidates(floor):
        try:
            b, smp = _bundles(sc, "exact", cont, w, alpha)
        except DesignError:
            continue                         # no gain of this decay for some agent: the others still apply
        rate = _objective_rate(sc, b)
        tried.append({"alpha": alpha, "network_weight": w, "decay_rate": rate})
        if best is None or rate < best[0] - EPS_TIE * abs(best[0]):
            best = (rate, alpha, w, b, smp)
        if rate <= floor + RATE_FLOOR_TOL * abs(floor):
            break
    if best is None:
        raise DesignError("no observer gain of the exact design exists for any decay tried "
                          f"({sorted({t[0] for t in speed_candidates(floor)})} /s)")
    rate, alpha, w, bundles, sampled = best
    _, over = objective_segments(sc)
    at_floor = rate <= floor + RATE_FLOOR_TOL * abs(floor)
    reason = (f"the best certified decay rate of the executed closed loop over {over}, {rate:+.4g} /s, among "
              f"{len(tried)} (decay, network weight) pairs tried" +
              (f"; it is the plant's own floor max Re eig(A_i + B_i F_i) = {floor:+.4g} /s" if at_floor else
               f" (the plant's floor {floor:+.4g} /s is not reached)"))
    return bundles, sampled, executed_certificate(sc, bundles), {
        "alpha": alpha, "network_weight": w, "chosen": True, "reason": reason, "tried": tried,
        "floor": floor}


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
    if cert is None:        # never "certified": a drawn or live signal is decided by its class
        return ck.check(f"executed fixed-step system ({sc.discretization}, dt = {sc.dt:g} s, delay {sc.delay}) on a "
                        f"{sc.switching.kind} signal: not certified here", False,
                        f"a {sc.switching.kind} signal has no single period, so no certificate of this signal is "
                        f"given; the verdict is the class's: `cornet certify` (worst case over the class, worst "
                        f"member found, sampled rate)", informational=True, periodic=False)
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
                  f"(no observer decay and network weight tried converges either: "
                  f"{len(fd.choices['observer_decay']['tried'])} pairs, shared.design.speed_candidates)")
    _, periodic = signal_segments(sc)
    over = f"over one {c.period:g} s period" if periodic else f"under the last graph {_kept_graph(sc)!r}"
    raise DesignError(f"the executed fixed-step design ({sc.discretization}, dt = {sc.dt:g} s, delay {sc.delay}) is "
                      f"certified not to converge on the switching signal: monodromy {over} rho = {c.rho:.4g}, "
                      f"decay rate {c.decay_rate:+.4g} /s; {change}; --force runs it anyway")


def choose_eps(sc: Scenario, design: str) -> tuple[float, dict]:
    """eps of EPS_GRID with the best certified decay rate of the continuous design (the
    monodromy of `cornet certify --eps-sweep`) on the scenario's switching signal."""
    segs, _ = objective_segments(sc)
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
            "certificate": certificate_doc(fd), "decay_rates": fd.rates, "dt": sc.dt, "discretization": sc.discretization, "delay": sc.delay,
            "agents": agents,
            "graphs": {k: {"spanning_tree": v["spanning_tree"], "min_re_eig_L": v["min_re_eig_L"]}
                       for k, v in fd.graphs.items()},
            "dwell_time": fd.dwell, "checks": fd.checks, "warnings": fd.warnings}
