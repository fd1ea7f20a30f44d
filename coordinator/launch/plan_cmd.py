"""`cornet plan SCENARIO [run options] [--json]`: the launch plan `cornet run` would start
with the same options (coordinator/launch/plan.py), printed: every process, its role, the
agents it holds, its plant binding, how it joins Zenoh, its certificate directory, what it
runs again when a fault plan kills it. Nothing is started; the ports are free loopback
ports chosen now (a run chooses its own).

With `--deploy HOSTS.toml --out DIR [--pki DIR]`, the same plan placed on real hosts
(coordinator/launch/deploy.py): one directory per host with its commands, systemd units,
Zenoh configs and (with --pki) only its own nodes' keys.
"""
from __future__ import annotations

from pathlib import Path

from shared import json_out
from shared.errors import ScenarioError


def _more(p) -> None:
    g = p.add_argument_group("deployment on real hosts")
    g.add_argument("--deploy", metavar="HOSTS.toml", help="place the plan on the hosts of HOSTS.toml (the file "
                   "`cornet configs` reads) and write one directory per host into --out DIR")
    g.add_argument("--pki", metavar="DIR", help="with --deploy: a secure fleet, the CA and node certificates of "
                   "`cornet pki` (every one checked; each host gets its own nodes' keys only)")


def main(argv: list[str]) -> int:
    from coordinator.launch.run_cmd import parse_run_args, plan_of, prepare_run
    args = parse_run_args("cornet plan", argv, "print the launch plan of `cornet run` with the same options", _more)
    if args.deploy:
        return _deploy(args)
    if args.pki:
        raise ScenarioError("--pki is for --deploy (a loopback --secure run makes its own certificates)")
    sc, faults, _fd, run_id, out = prepare_run(args, writes=False)
    plan = plan_of(args, sc, faults, run_id, Path("<work>"), out, show=False)
    if args.json:
        print(json_out.dumps(plan.doc(), indent=1))
        return 0
    _print(plan)
    return 0


def _print(plan) -> None:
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


def _deploy(args) -> int:
    from coordinator.cliutil import check_writable, load_with_overrides
    from coordinator.launch.configs_cmd import load_hosts
    from coordinator.launch.deploy import deploy_files, deploy_plan, write_deploy
    from coordinator.launch.plan import RunOptions
    from coordinator.runtime.faults import load_plan
    from shared.names import run_id as make_run_id
    if not args.out:
        raise ScenarioError("--deploy needs --out DIR (one directory per host is written there)")
    if args.secure:
        raise ScenarioError("--deploy: a secure deployment is --pki DIR (the fleet's certificates), not --secure")
    check_writable(args.out, "--out", directory=True)
    hosts = load_hosts(args.deploy)
    sc = load_with_overrides(args.scenario, args)
    faults = load_plan(sc, args.faults)
    opts = RunOptions.of(args)
    # one recording id per fleet and scenario: a regenerated deployment is the same files
    plan = deploy_plan(opts, sc, faults, hosts, run_id=make_run_id(sc.name, hosts["fleet"]), pki_dir=args.pki)
    files = deploy_files(plan, sc, hosts, args.pki)        # every certificate checked before a file is written
    if args.json:
        print(json_out.dumps(plan.doc(), indent=1))
    else:
        _print(plan)
    write_deploy(files, Path(args.out))
    hosts_written = sorted({f.split("/", 1)[0] for f in files})
    print(f"{len(files)} files for hosts {', '.join(hosts_written)} in {args.out}/", flush=True)
    return 0
