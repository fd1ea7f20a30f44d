"""`cornet certify SCENARIO [--eps-sweep] [--margins] [--trace FILE] [--dwell-min S]
[--empty-share S] [--json]`: the certificate of the switched closed loop.

- a periodic signal: the exact monodromy over one period (continuous design, both
  fixed-step discretisations), the paper's sufficient condition beside it;
- a recorded signal (`kind = "trace"` or `--trace FILE`): the exact product of its step maps;
- a class of signals (`kind` random, markov or live, or `--dwell-min` / `--empty-share`):
  the worst case over the class (a certified bound, the worst member found, the verdict and
  a counterexample trace when a member diverges), the sampled Lyapunov exponent of random
  members, and the paper's Lemma 3 for the same class.
"""
from __future__ import annotations

from shared.design import design_for_replay
from shared.limits import check_certificate_size
from shared.errors import ScenarioError

from coordinator.analysis.certify import (class_certificate, continuous_certificate, critical_empty_share, discrete_certificate,
                      empty_graph_growth, eps_sweep, intervals_certificate, paper_class, repeat_to, require_periodic,
                      scenario_class)
from coordinator.cliutil import add_time_overrides, dumps, load_with_overrides, parser, with_switching_trace, write_atomic


def main(argv: list[str]) -> int:
    p = parser("cornet certify", "Certificate of the switched closed loop: one period, one recorded signal, "
                                 "or a whole class of signals.")
    p.add_argument("scenario")
    add_time_overrides(p)
    p.add_argument("--eps", type=float, help="high-gain parameter (overrides [observer] eps)")
    p.add_argument("--eps-sweep", action="store_true", help="report the eps for which the continuous design converges")
    p.add_argument("--margins", action="store_true",
                   help="also find the largest empty-graph share of a period each mode tolerates (slower)")
    p.add_argument("--trace", metavar="FILE.csv", help="certify this recorded signal (rows time,graph) exactly")
    p.add_argument("--dwell-min", type=float, metavar="S",
                   help="certify the class: any of the scenario's graphs, each for at least S seconds")
    p.add_argument("--empty-share", type=float, metavar="S",
                   help="restrict the class to signals whose long-run empty-graph share is at most S (0..1)")
    p.add_argument("--samples", type=int, default=20, help="random members for the sampled exponent (default 20)")
    p.add_argument("--counterexample", metavar="FILE.csv",
                   help="where to write a diverging member (default runs/<id>/counterexample.csv)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.empty_share is not None and not 0.0 <= args.empty_share <= 1.0:
        raise ScenarioError(f"--empty-share = {args.empty_share:g} must be between 0 and 1")
    if args.dwell_min is not None and not args.dwell_min > 0:
        raise ScenarioError(f"--dwell-min = {args.dwell_min:g} must be positive (seconds)")
    if args.samples < 0:
        raise ScenarioError(f"--samples = {args.samples} must be >= 0")
    base = load_with_overrides(args.scenario, args)
    sc = with_switching_trace(base, args.trace)
    check_certificate_size(sc)
    fd = design_for_replay(base, sc)         # a recorded trace is certified for the scenario's executed design
    kind = sc.switching.kind
    if kind == "trace":
        return _trace(fd, args)
    if kind in ("random", "markov", "live") or args.dwell_min is not None or args.empty_share is not None:
        return _class(fd, args)
    return _periodic(fd, args)


def _fmt_rate(v) -> str:
    return "none" if v is None else f"{v:+.4f}"


def _class(fd, args) -> int:
    sc = fd.scenario
    if args.dwell_min is None and sc.switching.kind == "periodic":
        raise ScenarioError("--empty-share alone needs a class to restrict; give --dwell-min S too "
                            "(the class: any of the scenario's graphs, each for at least S seconds)")
    cls = scenario_class(fd, args.dwell_min, args.empty_share)
    samples = args.samples if (sc.switching.kind in ("random", "markov") and args.dwell_min is None) else 0
    runtime = sc.discretization
    res = {w: class_certificate(fd, cls, w, samples=samples) for w in ("continuous", runtime)}
    ex = res[runtime]
    worst = dict(ex["worst_case"])
    if worst["verdict"] == "diverges":
        path = args.counterexample or _default_path(sc.name)
        from shared.trace import format_trace
        steps = sc.steps
        member = [(g, int(round(t / sc.dt))) for g, t in worst["worst_member"]]
        write_atomic(path, format_trace(repeat_to(member, steps), sc.dt))
        worst["counterexample"] = str(path)
    doc = {"scenario": sc.name, "dt": sc.dt, "delay": sc.delay, "design": fd.design, "eps": sc.eps,
           "runtime_discretization": runtime, "kind": sc.switching.kind, "class": cls.describe(),
           "worst_case": worst, "sampled": ex.get("sampled"),
           "continuous": res["continuous"], "paper": paper_class(fd, cls),
           "empty_graph_growth_rate": {"continuous": empty_graph_growth(fd, "continuous"),
                                       runtime: empty_graph_growth(fd, runtime)}}
    if args.json:
        print(dumps(doc))
        return 0
    c = doc["class"]
    dmax = "unbounded" if c["dwell_max"] is None else f"{c['dwell_max']:g} s"
    print(f"{sc.name}: design {fd.design}, eps = {sc.eps:g}, dt = {sc.dt:g} s, delay {sc.delay}; class of "
          f"{sc.switching.kind if args.dwell_min is None else 'dwell-time'} signals over {c['graphs']}, dwell "
          f"{c['dwell_min']:g} s .. {dmax}, empty-graph share up to {c['empty_share_allowed']:.3g}")
    print(f"  {'system':<30} {'verdict':<14} {'rate bound':>11} {'worst found':>12} {'sampled (95% CI)':>28}")
    for name, r in (("continuous design (paper)", res["continuous"]), (f"fixed step, {runtime} (runtime)", ex)):
        w = r["worst_case"]
        smp = r.get("sampled")
        st = (f"{smp['rate_mean']:+.4f} [{smp['rate_ci'][0]:+.4f}, {smp['rate_ci'][1]:+.4f}]" if smp else "-")
        print(f"  {name:<30} {w['verdict']:<14} {_fmt_rate(w['rate_bound']):>11} {_fmt_rate(w['rate_lower']):>12} "
              f"{st:>28}")
    print("  rates in 1/s: the bound holds for every member of the class; 'worst found' is the fastest-growing "
          "periodic member found")
    gaps = [f"{n} {_fmt_rate(r['worst_case']['gap'])}" for n, r in (("continuous", res["continuous"]), (runtime, ex))
            if r["worst_case"].get("gap") is not None]
    if gaps:
        print("  gap, bound - worst found (the worst rate of the class lies in between): " + ", ".join(gaps))
    if worst["worst_member"]:
        print("  worst member found: " + ", ".join(f"{g} {t:g} s" for g, t in worst["worst_member"]) + " (repeated)")
    if worst["counterexample"]:
        print(f"  counterexample (diverges; replay with cornet simulate --switching-trace): {worst['counterexample']}")
    pp = doc["paper"]
    print(f"  paper's Lemma 3 for this class: T^c/T^d = {pp['Tc_over_Td']:.4g} >= kappa* = {pp['kappa_star']:.4g}? "
          f"and eps < {_fmt_bound(pp['eps_bound'])} (tau_d = {pp['tau_d']:g} s)? and ||L_eps|| < {_fmt_bound(pp['L_eps_bound'])} "
          f"(eps < {_fmt_bound(pp['eps_bound_coupling'])})? -> {pp['verdict']}"
          + ("" if pp["applicable"] else f" (not applicable: no P_k for {pp['not_applicable_reason']})"))
    return 0


def _fmt_bound(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _default_path(name: str):
    from pathlib import Path

    from shared.names import run_id
    return Path("runs") / run_id(f"certify-{name}") / "counterexample.csv"


def _trace(fd, args) -> int:
    sc = fd.scenario
    sw = sc.switching
    steps = max(sc.steps, int(round(sw.trace[-1][0] / sc.dt)) + 1)
    intervals = fd.schedule.intervals(steps)
    res = {w: intervals_certificate(fd, intervals, w) for w in ("continuous", "exact", "emulate")}
    doc = {"scenario": sc.name, "dt": sc.dt, "delay": sc.delay, "design": fd.design, "eps": sc.eps,
           "trace": sw.file, "intervals": len(intervals), "horizon": steps * sc.dt,
           "runtime_discretization": sc.discretization, "continuous": res["continuous"],
           "fixed_step": {d: res[d] for d in ("exact", "emulate")}}
    if args.json:
        print(dumps(doc))
        return 0
    print(f"{sc.name}: recorded signal {sw.file}, {len(intervals)} intervals over {steps * sc.dt:g} s "
          f"(dt = {sc.dt:g} s, delay {sc.delay}); exact product of the step maps")
    print(f"  {'system':<34} {'rho':>11} {'rate (1/s)':>11}  verdict (the signal repeated)")
    for name, key in (("continuous design (paper)", "continuous"), ("fixed step, exact", "exact"),
                      ("fixed step, emulate", "emulate")):
        r = res[key]
        tag = " (runtime)" if key == sc.discretization else ""
        print(f"  {name + tag:<34} {r['rho']:11.4g} {r['decay_rate']:11.4f}  "
              f"{'converges' if r['converges'] else 'DIVERGES'}")
    return 0


def _periodic(fd, args) -> int:
    sc = fd.scenario
    require_periodic(fd)
    cont = continuous_certificate(fd)
    fixed = {d: discrete_certificate(fd, d) for d in ("exact", "emulate")}
    dw = fd.dwell
    doc = {"scenario": sc.name, "dt": sc.dt, "delay": sc.delay, "period": sc.switching.period,
           "design": fd.design, "eps": sc.eps, "runtime_discretization": sc.discretization,
           "continuous": _c(cont), "fixed_step": {d: _c(c) for d, c in fixed.items()},
           "empty_graph_growth_rate": {"continuous": empty_graph_growth(fd, "continuous"),
                                       **{d: empty_graph_growth(fd, d) for d in fixed}},
           "paper_sufficient_condition": {
               "kappa_star": dw["kappa_star"], "Tc_over_Td": dw["Tc_over_Td"], "eps_bound": dw["eps_bound"],
               "L_eps_norm": dw["L_eps_norm"], "L_eps_bound": dw["L_eps_bound"],
               "eps_bound_coupling": dw["eps_bound_coupling"], "applicable": dw["applicable"],
               "not_applicable_reason": dw["not_applicable_reason"],
               "holds": dw["sufficient_condition_holds"],
               "empty_share_allowed": 1.0 / (1.0 + dw["kappa_star"])}}
    if args.margins:
        doc["critical_empty_share"] = {w: critical_empty_share(fd, w) for w in ("continuous", "exact", "emulate")}
    if args.eps_sweep:
        doc["eps_sweep"] = eps_sweep(fd)
    if args.json:
        print(dumps(doc))
        return 0
    print(f"{sc.name}: design {fd.design}, eps = {sc.eps:g}, period {sc.switching.period:g} s, dt = {sc.dt:g} s, delay {sc.delay}")
    print(f"  {'system':<34} {'rho':>11} {'decay rate (1/s)':>17}  verdict")
    rows = [("continuous design (paper)", cont)] + [
        (f"fixed step, {d}{' (runtime)' if d == sc.discretization else ''}", c) for d, c in fixed.items()]
    for name, c in rows:
        print(f"  {name:<34} {c.rho:11.4g} {c.decay_rate:17.4f}  {'converges' if c.converges else 'DIVERGES'}")
    g = doc["empty_graph_growth_rate"]
    if g["continuous"] is None:
        print("  error growth while the graph is empty: no empty graph (every graph has a spanning tree)")
    else:
        print(f"  error growth while the graph is empty (1/s): continuous {g['continuous']:+.3f}, "
              f"exact {g['exact']:+.3f}, emulate {g['emulate']:+.3f}")
    ps = doc["paper_sufficient_condition"]
    print(f"  paper's sufficient condition: T^c/T^d = {ps['Tc_over_Td']:.4g} >= kappa* = {ps['kappa_star']:.4g}? "
          f"and eps < {_fmt_bound(ps['eps_bound'])}? and eps < {_fmt_bound(ps['eps_bound_coupling'])} (||L_eps|| < "
          f"{_fmt_bound(ps['L_eps_bound'])})? -> {'holds' if ps['holds'] else 'does not hold'}; "
          f"it allows an empty-graph share of at most {ps['empty_share_allowed']:.2e} of each period"
          + ("" if ps["applicable"] else f" (Lemma 3 not applicable: no P_k for {ps['not_applicable_reason']})"))
    if args.margins:
        cs = doc["critical_empty_share"]
        print("  largest empty-graph share of a period that still converges (exact monodromy): " +
              ", ".join(f"{k} {'n/a' if v is None else f'{100 * v:.1f}%'}" for k, v in cs.items()))
    if args.eps_sweep:
        sw = doc["eps_sweep"]
        print(f"  eps sweep (0.05 .. 1.0): continuous design converges for eps in {sw['continuous_converges_for']}; "
              f"emulated at dt = {sc.dt:g}: {sw['emulate_converges_for']}")
    return 0


def _c(c) -> dict:
    return {"rho": c.rho, "decay_rate": c.decay_rate, "converges": c.converges}
