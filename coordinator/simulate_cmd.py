"""`cornet simulate SCENARIO [--dt DT] [--duration T] [--plot FILE.png] [--json] [--rrd FILE]`"""
from __future__ import annotations

import time

from shared.design import design_fleet

from . import recorder
from .cliutil import add_time_overrides, dumps, load_with_overrides, parser
from .simulate import inter_sample_ripple, simulate


def main(argv: list[str]) -> int:
    p = parser("cornet simulate", "Simulate the whole network in one process at the fixed step.")
    p.add_argument("scenario")
    add_time_overrides(p)
    p.add_argument("--plot", metavar="FILE.png", help="write output, error and log-error figures")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    recorder.add_arguments(p)          # the same recording options as `cornet run`
    args = p.parse_args(argv)
    sc = load_with_overrides(args.scenario, args)
    fd = design_fleet(sc)
    t0 = time.perf_counter()
    res = simulate(fd, progress=not args.json)
    wall = time.perf_counter() - t0
    doc = {"scenario": sc.name, "dt": sc.dt, "duration": sc.duration, "steps": res.steps,
           "discretization": sc.discretization, "delay": sc.delay, "agents": res.metrics(),
           "inter_sample_ripple": inter_sample_ripple(fd, res), "wall_time_s": wall}
    rec = recorder.from_args(fd, args, run_id=args.run_id or recorder.new_run_id(f"sim-{sc.name}"))
    if rec is not None:
        from .record_sim import record_simulation
        record_simulation(fd, res, rec)
    figs = []
    if args.plot:
        from .plots import save_figures
        figs = [str(f) for f in save_figures(fd, res, args.plot)]
        doc["figures"] = figs
    if args.json:
        print(dumps(doc))
        return 0
    print(f"{sc.name}: {res.steps} steps of {sc.dt:g} s ({sc.discretization}, delay {sc.delay}) in {wall:.2f} s "
          f"({res.steps / wall:,.0f} steps/s)")
    print(f"  {'agent':>5}  {'max|e| last 10%':>16}  {'converged (|e|<1e-3) at':>24}  {'peak |u|':>9}")
    for aid, m in doc["agents"].items():
        if not m["e_available"]:
            print(f"  {aid:>5}  {'n/a (no ground truth)':>16}  {'residual tail ' + format(m['max_abs_residual_tail'], '.3e'):>24}"
                  f"  {m['peak_abs_u']:9.3f}")
            continue
        ct = "never" if m["convergence_time"] is None else f"{m['convergence_time']:.2f} s"
        print(f"  {aid:>5}  {m['max_abs_e_tail']:16.3e}  {ct:>24}  {m['peak_abs_u']:9.3f}")
    print(f"  inter-sample ripple (max |e| between samples, last 10%): {doc['inter_sample_ripple']:.3e}")
    for f in figs:
        print(f"  figure: {f}")
    if args.rrd:
        print(f"  recording: {args.rrd}")
    return 0
