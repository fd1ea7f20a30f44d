"""Scenario-level certificates: the exact verdicts of the monodromy for the continuous
design and the fixed-step maps the runtime executes, beside the paper's sufficient
conditions, and how much empty-graph time each tolerates; for a class of signals
(random, markov, live, or "dwell >= tau, empty share <= s") the worst-case bound, the worst
member found and the sampled Lyapunov exponent (shared.class_certificate); for one
recorded signal the exact product of its step maps."""
from __future__ import annotations

import numpy as np

from shared.certificate import Certificate, continuous_monodromy, discrete_monodromy
from shared.design import EPS_GRID, FleetDesign, design_fleet
from shared.errors import ScenarioError


def require_periodic(fd: FleetDesign) -> None:
    sw = fd.scenario.switching
    if sw.kind != "periodic":
        raise ScenarioError(f"a periodic certificate needs [switching] kind = \"periodic\", not {sw.kind!r}; "
                            f"`cornet certify` evaluates the class of a {sw.kind} signal instead")
    if not sw.repeat:
        raise ScenarioError("certify needs a periodic switching signal, but [switching] repeat = false "
                            "(the sequence plays once and then keeps its last graph); the monodromy is defined "
                            "for periodic signals only. Use the paper's dwell-time quantities in `cornet design`.")


def _segments(fd: FleetDesign, sequence=None):
    sc = fd.scenario
    seq = sequence if sequence is not None else sc.switching.sequence
    return [(sc.graphs[g].adjacency, d) for g, d in seq]


def continuous_certificate(fd: FleetDesign, sequence=None) -> Certificate:
    sc = fd.scenario
    return continuous_monodromy([fd.continuous[i] for i in sc.agent_ids],
                                [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents], _segments(fd, sequence))


def discrete_certificate(fd: FleetDesign, discretization: str | None = None, sequence=None) -> Certificate:
    sc = fd.scenario
    bundles = fd.bundles(discretization)
    segs = [(adj, max(1, int(round(d / sc.dt)))) for adj, d in _segments(fd, sequence)]
    return discrete_monodromy([bundles[i] for i in sc.agent_ids], segs, sc.dt, sc.delay)


def with_empty_share(fd: FleetDesign, share: float):
    """The switching sequence with the same period, the empty-graph (no spanning tree)
    intervals taking `share` of it and the connected ones shrunk proportionally."""
    seq = fd.scenario.switching.sequence
    conn = [fd.graphs[g]["spanning_tree"] for g, _ in seq]
    P = sum(d for _, d in seq)
    Tc = sum(d for (g, d), c in zip(seq, conn) if c)
    Td = P - Tc
    if Td == 0 or Tc == 0:
        return None
    return [(g, d * (share * P / Td if not c else (1 - share) * P / Tc)) for (g, d), c in zip(seq, conn)]


def critical_empty_share(fd: FleetDesign, which: str, tol: float = 0.005) -> float | None:
    """Largest share of each period the empty graphs may take with the monodromy still
    contracting (bisection; the certificate is exact, the share is resolved to `tol`)."""
    def ok(share):
        seq = with_empty_share(fd, share)
        if which == "continuous":
            return continuous_certificate(fd, seq).converges
        return discrete_certificate(fd, which, seq).converges
    if with_empty_share(fd, 0.5) is None:
        return None
    lo, hi = 0.0, 0.999
    if ok(hi):
        return hi
    if not ok(lo + tol):
        return 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def eps_sweep(fd: FleetDesign, grid=None) -> dict:
    sc = fd.scenario
    grid = EPS_GRID if grid is None else grid
    rows = []
    for eps in grid:
        f2 = design_fleet(sc.with_overrides(eps=float(eps)))
        c = continuous_certificate(f2)
        e = discrete_certificate(f2, "emulate")
        rows.append({"eps": float(eps), "continuous_rate": c.decay_rate, "continuous_converges": c.converges,
                     "emulate_rate": e.decay_rate, "emulate_converges": e.converges})

    def ranges(key):
        out, start, prev = [], None, None
        for r in rows + [{"eps": None, key: False}]:
            if r[key] and start is None:
                start = r["eps"]
            if not r[key] and start is not None:
                out.append([start, prev])
                start = None
            prev = r["eps"]
        return out
    return {"grid": rows, "continuous_converges_for": ranges("continuous_converges"),
            "emulate_converges_for": ranges("emulate_converges")}


def empty_graph_growth(fd: FleetDesign, which: str) -> float | None:
    """Growth rate (1/s) of the closed-loop error while the graph is empty: ln rho(M_empty)/dt
    for fixed-step maps, max Re eig of the generator for the continuous design. None when
    the scenario has no empty graph (no graph without a spanning tree)."""
    sc = fd.scenario
    empty = [g for g, v in fd.graphs.items() if not v["spanning_tree"]]
    if not empty:
        return None
    g = empty[0]
    if which == "continuous":
        c = continuous_certificate(fd, [(g, 1.0)])
        return c.decay_rate
    c = discrete_certificate(fd, which, [(g, sc.dt)])
    return c.decay_rate


def experienced_certificate(fd: FleetDesign, plan, total_steps: int) -> dict:
    """Theory check of a fault plan. Finite faults leave the asymptotic signal unchanged;
    faults for good and periodic ones (period a multiple of the switching period) make a
    periodic experienced signal, certified exactly by its monodromy over the common period.
    Beside it, T^c/T^d of the signal actually experienced over the run (paper's quantities)."""
    from math import lcm

    from shared.certificate import discrete_monodromy
    from shared.checks import has_spanning_tree_from_leader
    from shared.faults import experienced_adjacency, removed_edges
    from shared.scenario import GraphSpec
    sc = fd.scenario
    sched = fd.schedule
    if not sched.repeat:
        return {"exact": False, "reason": "switching signal is not periodic"}
    P = sched.period_steps
    H = P
    k0 = 0
    for f in plan.faults:
        if f.every:
            H = lcm(H, f.every)
            k0 = max(k0, f.start)
        elif f.end is None:
            k0 = max(k0, f.start)
        else:
            k0 = max(k0, f.end)
    k0 = -(-k0 // H) * H
    ids = sc.agent_ids
    segs, cur, n = [], None, 0
    for k in range(k0, k0 + H):
        A = experienced_adjacency(sc.graphs[sched.graph_at(k)].adjacency, ids, removed_edges(plan, k))
        if cur is not None and np.array_equal(A, cur):
            n += 1
        else:
            if cur is not None:
                segs.append((cur, n))
            cur, n = A, 1
    segs.append((cur, n))
    bundles = [fd.agents[i] for i in ids]
    cert = discrete_monodromy(bundles, segs, sc.dt, sc.delay)
    # experienced T^c / T^d over the run
    tc = td = 0
    for k in range(total_steps):
        A = experienced_adjacency(sc.graphs[sched.graph_at(k)].adjacency, ids, removed_edges(plan, k))
        if has_spanning_tree_from_leader(GraphSpec("x", A)):
            tc += 1
        else:
            td += 1
    connected_ever = any(has_spanning_tree_from_leader(GraphSpec("x", A)) for A, _ in segs)
    return {"exact": True, "from_step": k0, "period_steps": H, "rho": cert.rho, "decay_rate": cert.decay_rate,
            "converges": cert.converges, "asymptotic_signal_has_spanning_tree": connected_ever,
            "Tc_over_Td_experienced": (tc / td) if td else float("inf"),
            "kappa_star": fd.dwell["kappa_star"]}


# ------------------------------------------------------------------ classes and traces
SYSTEMS = ("continuous", "exact", "emulate")
DIVERGE_TOL = 1e-3          # 1/s


def families(fd: FleetDesign, which: str, graphs=None):
    """Diagonal blocks (shared.certificate) of the step maps of `which` system under every
    graph (or `graphs`): the bundles' maps for "exact"/"emulate", expm(G dt) of the
    continuous design."""
    from shared.certificate import continuous_families, discrete_families
    sc = fd.scenario
    names = list(sc.graphs) if graphs is None else list(graphs)
    named = {g: sc.graphs[g].adjacency for g in names}
    if which == "continuous":
        return continuous_families([fd.continuous[i] for i in sc.agent_ids],
                                   [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents], named, sc.dt)
    bundles = fd.bundles(which)
    return discrete_families([bundles[i] for i in sc.agent_ids], named, sc.delay)


def scenario_class(fd: FleetDesign, dwell_min: float | None = None, empty_share: float | None = None):
    from shared.switching import signal_class
    empty = {g: not v["spanning_tree"] for g, v in fd.graphs.items()}
    return signal_class(fd.scenario, empty, dwell_min=dwell_min, empty_share=empty_share)


def sampled_signals(fd: FleetDesign, n: int, steps: int) -> list[list[tuple[str, int]]]:
    """n signals of the scenario's random or markov kind, seeds seed .. seed + n - 1, as
    (graph, steps) intervals covering `steps`."""
    from dataclasses import replace

    from shared.switching import draw_segments
    sc = fd.scenario
    out = []
    for i in range(n):
        sw = replace(sc.switching, seed=sc.switching.seed + i)
        sig, total = [], 0
        for g, k in draw_segments(sw, sc.dt):
            k = min(k, steps - total)
            sig.append((g, k))
            total += k
            if total >= steps:
                break
        out.append(sig)
    return out


def class_certificate(fd: FleetDesign, cls, which: str, samples: int = 0, horizon_steps: int | None = None,
                      max_len: int = 3, sdp: bool = True) -> dict:
    """The worst case over the class (bound, worst member found, verdict) and, given
    samples > 0, the sampled Lyapunov exponent, for one system. `sdp`: also the SDP's
    common metric (shared.lmi_metric, the tightest bound; seconds of CPU per block)."""
    from shared.class_certificate import growth_resolved, sampled_exponent, worst_case_bound, worst_case_lower
    fams = families(fd, which, cls.graphs)
    lower = worst_case_lower(fams, cls, max_len=max_len)
    bounds = [worst_case_bound(f, cls, target=lower["rate"] if sdp else None) for f in fams]
    ub = [b for b in bounds if b["rate_bound"] is not None]
    rate_bound = max(b["rate_bound"] for b in ub) if ub else None
    # a rate within DIVERGE_TOL of zero is growth when its eigenvalue is simple and rounding
    # cannot move it that far (shared.class_certificate.growth_resolved); a defective
    # eigenvalue on the unit circle is not resolved and leaves the class "not certified"
    if lower["rate"] is not None and lower["rate"] > 0 and (
            lower["rate"] > DIVERGE_TOL or growth_resolved(fams, lower["signal"])["resolved"]):
        verdict = "diverges"
    elif rate_bound is not None and rate_bound < -1e-9:
        verdict = "converges"
    else:
        verdict = "not certified"
    worst = {"verdict": verdict, "rate_bound": rate_bound, "rate_lower": lower["rate"],
             "worst_member": [[g, k * cls.dt] for g, k in lower["signal"]] if lower["signal"] else None,
             "method": "multiple quadratic Lyapunov functions (metrics: "
                       + ", ".join(sorted({b["metric"] for b in ub})) + ") evaluated exactly over every dwell; "
                       "max cycle ratio with the empty-share constraint by Lagrange duality; lower: worst periodic "
                       f"member of up to {max_len} intervals (exact monodromy): a dwell grid, share-tight cycles, the best "
                       "refined at the sampling step and stretched",
             "gap": (rate_bound - lower["rate"]) if rate_bound is not None and lower["rate"] is not None else None,
             "counterexample": None, "blocks": len(fams),
             "words_of": max((b["words_of"] for b in ub), default=1)}
    out = {"worst_case": worst}
    if samples:
        steps = horizon_steps or fd.scenario.steps
        sig = sampled_signals(fd, samples, steps)
        sm = sampled_exponent(fams, sig, fd.scenario.dt)
        out["sampled"] = {"rate_mean": sm["rate_mean"], "rate_ci": sm["rate_ci"], "n": sm["n"],
                          "horizon": steps * fd.scenario.dt}
    return out


def paper_class(fd: FleetDesign, cls) -> dict:
    """Lemma 3 for the class: T^c/T^d of its worst member (1 - s)/s with s the largest
    empty share it allows, against kappa*, and eps against the bound of the proof with
    tau_d its minimum dwell."""
    dw = fd.dwell
    s = cls.empty_share_allowed()
    ratio = float("inf") if s == 0 else (1 - s) / s
    tau = cls.kmin * cls.dt
    from shared.checks import lemma3_eps_bound
    eps_bound = lemma3_eps_bound(dw["alpha"], tau, dw["lambda_max_P"], float(dw["a"])) if dw["applicable"] \
        else None
    holds = bool(dw["applicable"] and ratio >= dw["kappa_star"] and fd.scenario.eps < eps_bound and dw["coupling_ok"])
    return {"kappa_star": dw["kappa_star"], "Tc_over_Td": ratio, "eps_bound": eps_bound, "tau_d": tau,
            "L_eps_norm": dw["L_eps_norm"], "L_eps_bound": dw["L_eps_bound"],
            "eps_bound_coupling": dw["eps_bound_coupling"], "coupling_ok": dw["coupling_ok"],
            "applicable": dw["applicable"], "not_applicable_reason": dw["not_applicable_reason"],
            "holds": holds, "empty_share_allowed_by_lemma3": 1.0 / (1.0 + dw["kappa_star"]),
            "verdict": "converges" if holds else "not certified"}


def intervals_certificate(fd: FleetDesign, intervals: list[tuple[str, int]], which: str) -> dict:
    """Exact growth of one signal given as (graph, steps) intervals: rho of the product of
    its step maps (blockwise), ln rho / T (the rate if the signal repeated)."""
    from shared.certificate import log_rho_product
    fams = families(fd, which, dict.fromkeys(g for g, _ in intervals))
    T = sum(k for _, k in intervals) * fd.scenario.dt
    lr = max(log_rho_product(f.maps, intervals) for f in fams)
    rate = max(lr, -1e6) / T
    return {"rho": float(np.exp(min(lr, 700.0))), "decay_rate": float(rate), "horizon": T,
            "converges": bool(lr < -1e-9)}


def repeat_to(signal: list[tuple[str, int]], steps: int) -> list[tuple[int, str]]:
    """(start step, graph) of a periodic signal repeated to cover `steps`."""
    out, k = [], 0
    while k < steps:
        for g, n in signal:
            if k >= steps:
                break
            out.append((k, g))
            k += n
    return out


def measured_decay_rate(dt: float, errors: dict, window: float = 2.0, floor: float = 1e-9) -> float | None:
    """Decay rate (1/s) of max_i |e_i(t)| measured from a run: least-squares slope of the
    log of its maximum over consecutive windows, after the first 10 % of the run and
    before it first reaches `floor` (rounding or the O(dt) steady state). None when fewer
    than three windows qualify. Steps without telemetry (NaN) are ignored."""
    E = np.stack([np.nanmax(np.abs(np.asarray(e, dtype=float)), axis=1) if np.asarray(e).ndim == 2
                  else np.abs(np.asarray(e, dtype=float)) for e in errors.values()])
    with np.errstate(all="ignore"):
        r = np.nanmax(E, axis=0)
    n = max(1, int(round(window / dt)))
    k0 = int(0.1 * r.size)
    ts, ls = [], []
    for a in range(k0, r.size - n + 1, n):
        seg = r[a:a + n]
        if not np.isfinite(seg).any():
            continue
        m = float(np.nanmax(seg))
        if not m > floor:
            break
        ts.append((a + n / 2) * dt)
        ls.append(np.log(m))
    if len(ts) < 3:
        return None
    return float(np.polyfit(ts, ls, 1)[0])


def run_against_certificate(fd: FleetDesign, errors: dict, switches, samples: int = 10) -> dict:
    """For the summary of a run with a non-periodic signal: the measured decay rate beside
    the exact rate of the signal it experienced, the class certificate and the sampled
    rate, and whether they agree (the measured rate is no faster-growing than the class
    bound, and decays when the class or the experienced signal is certified to converge).
    The class bound is the closed-form metrics' (`cornet certify` adds the SDP's)."""
    sc = fd.scenario
    steps = sc.steps
    rows = [(int(k), g) for k, g in switches] + [(steps, None)]
    intervals = [(g, b - a) for (a, g), (b, _) in zip(rows[:-1], rows[1:]) if b > a]
    runtime = sc.discretization
    measured = measured_decay_rate(sc.dt, errors)
    exp = intervals_certificate(fd, intervals, runtime)
    out = {"measured_rate": measured, "experienced": exp, "class": None}
    if sc.switching.kind in ("random", "markov", "live"):
        cls = scenario_class(fd)
        # closed-form metrics only: the SDP's metric (`cornet certify`, the tightest bound) took
        # 6 s of the 8 s this summary cost on Example 1, after every random or live run
        c = class_certificate(fd, cls, runtime, samples=samples if sc.switching.kind != "live" else 0, sdp=False)
        out["class"] = {"verdict": c["worst_case"]["verdict"], "rate_bound": c["worst_case"]["rate_bound"],
                        "rate_lower": c["worst_case"]["rate_lower"], "sampled": c.get("sampled"),
                        "sdp_metric": False}
    agree = None
    if measured is not None:
        # 0.05 1/s: the windowed fit of a run's error is not exact (transients, the floor)
        tol = 0.05
        agree = True
        cl = out["class"]
        if cl and cl["rate_bound"] is not None and measured > cl["rate_bound"] + tol:
            agree = False
        if cl and cl["verdict"] == "converges" and measured > tol:
            agree = False
        if exp["converges"] and measured > tol:
            agree = False
    out["agree"] = agree
    return out
