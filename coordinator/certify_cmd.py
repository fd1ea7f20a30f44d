"""`cornet certify SCENARIO [--eps-sweep] [--json]`: the monodromy certificate."""
from __future__ import annotations

from shared.design import design_fleet
from shared.limits import check_certificate_size

from .certify import (continuous_certificate, critical_empty_share, discrete_certificate, empty_graph_growth,
                      eps_sweep, require_periodic)
from .cliutil import add_time_overrides, dumps, load_with_overrides, parser


def main(argv: list[str]) -> int:
    p = parser("cornet certify", "Monodromy certificate of the switched closed loop over one period.")
    p.add_argument("scenario")
    add_time_overrides(p)
    p.add_argument("--eps", type=float, help="high-gain parameter (overrides [observer] eps)")
    p.add_argument("--eps-sweep", action="store_true", help="report the eps for which the continuous design converges")
    p.add_argument("--margins", action="store_true",
                   help="also find the largest empty-graph share of a period each mode tolerates (slower)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    sc = load_with_overrides(args.scenario, args)
    check_certificate_size(sc)
    fd = design_fleet(sc)
    sc = fd.scenario                       # with eps and theta resolved when the file leaves them to the design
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
    print(f"  error growth while the graph is empty (1/s): continuous {g['continuous']:+.3f}, "
          f"exact {g['exact']:+.3f}, emulate {g['emulate']:+.3f}")
    ps = doc["paper_sufficient_condition"]
    print(f"  paper's sufficient condition: T^c/T^d = {ps['Tc_over_Td']:.4g} >= kappa* = {ps['kappa_star']:.4g}? "
          f"and eps < {ps['eps_bound']:.3g}? -> {'holds' if ps['holds'] else 'does not hold'}; "
          f"it allows an empty-graph share of at most {ps['empty_share_allowed']:.2e} of each period")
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
