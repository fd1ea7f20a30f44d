"""`cornet design SCENARIO [--json] [--bundle DIR] [--force]`: design and report; optionally
write each agent's bundle (what `cornet agent --bundle FILE` runs). A design whose executed
fixed-step system is certified not to converge is refused (exit 2) unless --force."""
from __future__ import annotations

from pathlib import Path

from shared.bundle import to_bytes
from shared.design import design_fleet, report, require_convergent
from shared.names import bundle_file

from coordinator.cliutil import add_force, add_time_overrides, check_writable, dumps, fmt_matrix, load_with_overrides, parser, write_atomic


def main(argv: list[str]) -> int:
    p = parser("cornet design", "Design every agent's observer and controller; print the report.")
    p.add_argument("scenario")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--bundle", metavar="DIR", help="write agent-<id>.bundle and leader.bundle into DIR")
    add_time_overrides(p)
    add_force(p)
    args = p.parse_args(argv)
    check_writable(args.bundle, "--bundle", directory=True)
    sc = load_with_overrides(args.scenario, args)
    fd = design_fleet(sc)
    if not args.force:
        require_convergent(fd)
    doc = report(fd)
    if args.bundle:
        out = Path(args.bundle)
        for aid, b in fd.agents.items():
            write_atomic(out / bundle_file(aid), to_bytes(b))
        write_atomic(out / bundle_file(0), to_bytes(fd.leader))
    if args.json:
        print(dumps(doc))
    else:
        print(render(doc))
        if args.bundle:
            print(f"\nbundles written to {args.bundle}/ (agent-<id>.bundle, leader.bundle)")
    return 0


def render(doc: dict) -> str:
    L = [f"scenario {doc['scenario']}: design {doc['design']}  ({doc['design_reason']})",
         f"eps = {doc['eps']:g}, theta = {doc['theta']:g}, dt = {doc['dt']:g} s, "
         f"discretization = {doc['discretization']}, delay = {doc['delay']}"]
    for key, ch in doc["observer_choices"].items():
        if ch["chosen"]:
            L.append(f"  {key} = {ch['value']:.4g} chosen: {ch['reason']}")
    L.append("")
    for aid, a in doc["agents"].items():
        L.append(f"agent {aid}")
        for key in ("F", "Pi", "Gamma", "Ka", "Ks"):
            if key in a:
                L.append(f"  {key} =")
                L.append(fmt_matrix(a[key]))
        if a["removed_modes"]:
            L.append(f"  removed redundant modes: {a['removed_modes']}")
        if "sampled" in a:
            s = a["sampled"]
            L.append("  sampled design: F_d =")
            L.append(fmt_matrix(s["Fd"]))
            L.append(f"  ({s['y_s_unobservable_dim']} state(s) of xbar not seen by y_s are corrected over the network)")
        L.append("")
    L.append("graphs")
    for g, v in doc["graphs"].items():
        L.append(f"  {g:<8} spanning tree from leader: {'yes' if v['spanning_tree'] else 'no '}   "
                 f"min Re eig(L) = {v['min_re_eig_L']:.4f}")
    L.append("")
    L.append("checks")
    for c in doc["checks"]:
        mark = "ok  " if c["ok"] else ("info" if c.get("informational") else "FAIL")
        L.append(f"  [{mark}] {c['name']}: {c['detail']}")
    r = doc["decay_rates"]
    if r:
        how = "certified" if r["certified"] else "scored on a proxy, not certified (see `cornet certify`)"
        ratio = "n/a (the continuous design does not converge)" if r["ratio"] is None else f"{r['ratio']:.3f}"
        L.append("")
        L.append(f"decay rates over {r['over']} ({how}): continuous design {r['continuous']:+.4f} /s, executed "
                 f"fixed-step design {r['executed']:+.4f} /s; executed / continuous = {ratio}; the plant's floor "
                 f"max Re eig(A_i + B_i F_i) = {r['plant_floor']:+.4f} /s")
        if r["executed_growth_while_empty"] is not None:
            L.append(f"  while the graph is empty the executed error grows at {r['executed_growth_while_empty']:+.3g} /s "
                     f"(`cornet certify --margins` gives the empty share each design tolerates)")
    dw = doc["dwell_time"]
    L.append("")
    from shared.checks import lemma3_detail
    L.append(f"Lemma 3 (alpha = {dw['alpha']}, lambda_max(P) = {dw['lambda_max_P']:.4g}): {lemma3_detail(dw, doc['eps'])} "
             f"-> the paper's sufficient condition is {'met' if dw['sufficient_condition_holds'] else 'not met'} "
             f"(run `cornet certify` for the exact answer)")
    for w in doc["warnings"]:
        L.append(f"warning: {w}")
    return "\n".join(L)
