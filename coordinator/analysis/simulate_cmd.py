"""`cornet simulate SCENARIO [--dt DT] [--duration T] [--plot FILE.png] [--json] [--rrd FILE]
[--agent-path] [--faults FILE] [--force]`

A fault plan (the scenario's [[fault]] tables and --faults FILE, as `cornet run` reads them)
is simulated on the per-agent path with what the lockstep runtime enacts of it
(shared/faults.py simulated_effect); a fault the simulation models only in part is named on
stderr and under `faults` in --json.

The fused whole-network path by default (one matrix per graph; equal to the per-agent path
to rounding); `--agent-path` drives every agent's own `AgentStep`, bit for bit what a lockstep
run executes. A design certified not to converge is refused (exit 2) unless --force; a run
that diverges stops at the first non-finite value with one message and exit status 3.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from shared.errors import ScenarioError
from shared.design import certificate_doc, design_for_replay, require_convergent
from shared.limits import check_memory

from coordinator.record import options as recording
from coordinator.cliutil import (add_force, add_time_overrides, check_writable, dumps, load_with_overrides, parser,
                      with_switching_trace, write_atomic)
from coordinator.analysis.simulate import fused_unavailable, inter_sample_ripple, simulate, simulate_network

DIVERGED = 3          # exit status of a simulation stopped at a non-finite state


def main(argv: list[str]) -> int:
    from shared.cli_args import refuse_renamed
    refuse_renamed(argv, "cornet simulate")
    p = parser("cornet simulate", "Simulate the whole network in one process at the fixed step.")
    p.add_argument("scenario")
    add_time_overrides(p)
    p.add_argument("--plot", metavar="FILE.png", help="write output, error and log-error figures")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--agent-path", action="store_true",
                   help="drive every agent's own step function (bit for bit a lockstep run) instead of the "
                        "fused whole-network path")
    p.add_argument("--switching-trace", metavar="FILE.csv",
                   help="replay this recorded switching signal (rows time,graph; e.g. runs/<id>/switching.csv)")
    p.add_argument("--switching-out", metavar="FILE.csv", help="write the switching signal simulated, as a trace")
    p.add_argument("--faults", metavar="FILE", help="fault plan ([[fault]] tables, docs/faults.md), in addition to "
                   "the scenario's [[fault]]: simulated as the lockstep runtime enacts it")
    p.add_argument("--c-agents", metavar="IDS", help="with --agent-path: these agents (e.g. 2,3) run the generated "
                   "C kernel (agent/c_kernel.py, needs cffi), as `cornet run --c-agents` does")
    add_force(p)
    recording.add_arguments(p)          # the same recording options as `cornet run`
    args = p.parse_args(argv)
    check_writable(args.plot, "--plot")
    check_writable(args.switching_out, "--switching-out")
    recording.check_arguments(args)
    base = load_with_overrides(args.scenario, args)
    sc = with_switching_trace(base, args.switching_trace)
    check_memory(sc, sc.steps, hint="; shorten --duration")   # before any work
    from coordinator.runtime.faults import load_plan
    plan = load_plan(sc, args.faults)        # checked before any work
    c_agents = ()
    if args.c_agents:
        from coordinator.embedded.c_fleet import parse_ids
        if not args.agent_path:
            raise ScenarioError("--c-agents needs --agent-path (the fused path has no per-agent step)")
        c_agents = set(parse_ids(args.c_agents))
    fd, res, doc = run_simulation(sc, force=args.force, agent_path=args.agent_path, verbose=not args.json, base=base,
                                  plan=plan, c_agents=c_agents)
    sc, wall = fd.scenario, doc["wall_time_s"]
    with np.errstate(over="ignore", invalid="ignore"):      # a stopped run's last values may be huge
        if args.switching_out:
            from shared.trace import format_trace
            write_atomic(args.switching_out, format_trace(fd.schedule.switch_steps(res.steps), sc.dt))
        from coordinator.record.recorder import recorder_from_args
        from shared.names import run_id as make_run_id
        rec = recorder_from_args(fd, args, run_id=args.run_id or make_run_id(f"sim-{sc.name}"))
        if rec is not None:
            from coordinator.record.record_sim import record_simulation
            record_simulation(fd, res, rec)
        figs = []
        if args.plot:
            from coordinator.analysis.plots import save_figures
            figs = [str(f) for f in save_figures(fd, res, args.plot)]
            doc["figures"] = figs
    if res.stopped is not None:
        print(f"cornet simulate: {doc['diverged']['message']}", file=sys.stderr)
    if args.json:
        print(dumps(doc))
        return DIVERGED if res.stopped is not None else 0
    print(f"{sc.name}: {res.steps} steps of {sc.dt:g} s ({sc.discretization}, delay {sc.delay}, {res.path} path) "
          f"in {wall:.2f} s ({res.steps / max(wall, 1e-9):,.0f} steps/s)")
    for key, ch in fd.choices.items():
        if ch["chosen"]:
            print(f"  {key} = {ch['value']:.4g} chosen: {ch['reason']}")
    print(f"  {'agent':>5}  {'max|e| last 10%':>16}  {'converged (|e|<1e-3) at':>24}  {'peak |u|':>9}")
    for aid, m in doc["agents"].items():
        if not m["e_available"]:
            print(f"  {aid:>5}  {'n/a (no ground truth)':>16}  {'residual tail ' + format(m['max_abs_residual_tail'], '.3e'):>24}"
                  f"  {m['peak_abs_u']:9.3f}")
            continue
        ct = "never" if m["convergence_time"] is None else f"{m['convergence_time']:.2f} s"
        print(f"  {aid:>5}  {m['max_abs_e_tail']:16.3e}  {ct:>24}  {m['peak_abs_u']:9.4g}")
    print(f"  inter-sample ripple (max |e| between samples, last 10%): {doc['inter_sample_ripple']:.3e}")
    for f in figs:
        print(f"  figure: {f}")
    if args.rrd:
        print(f"  recording: {args.rrd}")
    return DIVERGED if res.stopped is not None else 0


def run_simulation(sc, force: bool = False, agent_path: bool = False, verbose: bool = False, base=None, plan=None,
                   c_agents=()):
    """What `cornet simulate` computes for a checked scenario: (fleet design, SimResult, the
    document `--json` prints). The one definition used by the command and by `cornet sweep`
    (coordinator/sweep/jobs.py), so that a study's job equals the command run by hand.
    `base`: the scenario before a replayed switching trace replaced its signal (its executed
    design is kept: shared.design.design_for_replay); None: `sc` itself. `plan`: the fault
    plan (coordinator/runtime/faults.py load_plan), simulated on the per-agent path; its faults that
    are modelled only in part are named on stderr. `verbose`: the per-agent path's note and
    progress bar on stderr."""
    fd = design_for_replay(sc if base is None else base, sc)
    sc = fd.scenario
    if not force:
        require_convergent(fd)
    fault_doc = _fault_doc(plan) if plan else None
    for line in (fault_doc or {}).get("not_exact", []):
        print(f"cornet simulate: {line}", file=sys.stderr)
    t0 = time.perf_counter()
    why_not_fused = None if agent_path else ("a fault plan is given" if plan else fused_unavailable(fd))
    if why_not_fused and verbose:
        print(f"cornet simulate: the per-agent path, since {why_not_fused}", file=sys.stderr)
    per_agent = agent_path or why_not_fused is not None
    res = simulate(fd, progress=verbose, faults=plan or None, c_agents=c_agents) if per_agent else simulate_network(fd)
    wall = time.perf_counter() - t0
    with np.errstate(over="ignore", invalid="ignore"):      # a stopped run's last values may be huge
        doc = {"scenario": sc.name, "dt": sc.dt, "duration": sc.duration, "steps": res.steps, "path": res.path,
               "discretization": sc.discretization, "delay": sc.delay, "eps": sc.eps, "theta": sc.theta,
               "observer_choices": fd.choices, "certificate": certificate_doc(fd),
               "agents": res.metrics(), "inter_sample_ripple": inter_sample_ripple(fd, res), "wall_time_s": wall,
               "diverged": None}
        if res.stopped is not None:
            doc["diverged"] = {**res.stopped, "message": diverged_message(fd, res)}
        if plan:
            doc["faults"] = fault_doc
    return fd, res, doc


def _fault_doc(plan) -> dict:
    """The plan as simulated: every fault, whether its effect is simulated exactly, and one
    line for each that is not (shared/faults.py simulated_effect)."""
    from shared.faults import simulated_effect
    rows, lines = [], []
    for f in plan.faults:
        exact, what = simulated_effect(f)
        rows.append({"index": f.index, "description": f.describe(), "exact": exact, "simulated": what})
        if not exact:
            lines.append(f"fault {f.index + 1} ({f.describe()}): {what}")
    return {"plan": rows, "not_exact": lines}


def diverged_message(fd, res) -> str:
    """One sentence: which agent, which quantity, which step, and the certificate's verdict."""
    s, c = res.stopped, fd.certificate
    head = (f"the simulation diverged: agent {s['agent']}'s {s['quantity']} is not finite at step {s['step']} "
            f"(t = {s['t']:.4g} s); stopped there. ")
    if c is None:
        return head + "The signal has no single period: see `cornet certify` for its class"
    verdict = "converges" if c.converges else "does not converge"
    return head + (f"The certificate of the executed design: rho = {c.rho:.4g}, "
                   f"decay rate {c.decay_rate:+.4g} /s ({verdict})")
