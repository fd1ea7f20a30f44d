"""`cornet plan SCENARIO [run options] [--json]`: the launch plan `cornet run` would start
with the same options (coordinator/launch/plan.py), printed: every process, its role, the
agents it holds, its plant binding, how it joins Zenoh, its certificate directory, what it
runs again when a fault plan kills it. Nothing is started or written; the ports are free
loopback ports chosen now (a run chooses its own)."""
from __future__ import annotations

from pathlib import Path

from shared import json_out


def main(argv: list[str]) -> int:
    from coordinator.launch.run_cmd import parse_run_args, plan_of, prepare_run
    args = parse_run_args("cornet plan", argv, "print the launch plan of `cornet run` with the same options")
    sc, faults, _fd, run_id, out = prepare_run(args, writes=False)
    plan = plan_of(args, sc, faults, run_id, Path("<work>"), out, show=False)
    if args.json:
        print(json_out.dumps(plan.doc(), indent=1))
        return 0
    print(f"fleet {plan.fleet}, run {plan.run_id}: {plan.run_mode}, {plan.steps} steps, topology {plan.topology}, "
          f"{len(plan.children())} processes (budget {plan.budget_s:.0f} s)")
    for n in plan.nodes:
        z = n.zenoh
        how = f"config {z['config']}" if "config" in z else \
            f"{z.get('mode', 'peer')} listen {','.join(z.get('listen', [])) or '-'} connect {len(z.get('connect', []))}"
        held = f" agents {','.join(map(str, n.agents))}" if n.agents else ""
        plant = f" plants {','.join(n.plants)}" if n.plants else ""
        print(f"  {n.name:<16} {n.role:<11} {n.node:<14}{held}{plant}  [{how}]")
        print(f"  {'':<16} cornet {' '.join(n.argv)}")
    return 0
