"""The result of a fleet run: the result document, the fault report, the theory check and
the summary table. Pure functions of what the coordinator collected (no process, no Zenoh):
`cornet run` (coordinator/launch/run_cmd.py) imports `summary_table` from here.
"""
from __future__ import annotations

import numpy as np

from shared.keys import node_label
from shared.metrics import error_metrics, with_measured


def stopped_short(mode: str, K: int, step: int) -> bool:
    """Whether a node's REPORT (its last step done) says it stopped before the end of the
    run: in lockstep every node that finishes does step K - 1 (a node that gave up waiting
    for a grant reports where it stopped); realtime nodes follow the clock to K."""
    return mode == "lockstep" and step < K - 1


def run_results(co, wall: float) -> dict:
    """The result document of a run (JSON-ready): per agent error metrics and counters,
    totals, losses, and (with faults) the fault report and the theory check."""
    fl, tel = co.fleet, co.tel
    E = tel.tracking_errors()
    agents = {}
    tot = {"invalid": 0, "stale": 0, "late": 0, "overruns": 0}
    for i in co.ids:
        b = fl.agents[i]
        both = tel.both(i)
        u = tel.U[i][both] if both.any() else np.zeros((0, b.m))
        row = with_measured(error_metrics(tel.row_dt, E[i], u), tel.R[i], tel.U[i])   # every kept row (--record-every)
        row["steps"] = int((tel.have[i] & (tel.have[0] | tel.computed0)).sum())   # every step, kept or not; x0 from the model where the leader was down
        c = co.reports.get(i) or co.counters.get(i) or {}
        for key in ("received", "invalid", "stale", "late", "overruns", "timeouts", "absent_dead", "rejoins", "held",
                    "plant_lost", "plant_older", "plant_resent", "plant_invalid", "revived", "resubscribed"):
            row[key] = int(c.get(key, 0))
        row["on_plant_loss"] = getattr(b, "on_plant_loss", "hold")
        row["invalid_by_reason"] = c.get("invalid_by_reason", {})
        for key in tot:
            tot[key] += row[key]
        agents[str(i)] = row
    lc = co.reports.get(0) or co.counters.get(0) or {}
    tot["overruns"] += int(lc.get("overruns", 0))
    # a node lost to a kill / pause fault of the plan and not back is expected, not a failure
    planned = co.book.planned_losses
    extra = {}
    if co.faults:
        extra = {"faults": fault_report(co.book, agents), "theory": theory(co, E)}
    return {**extra, "scenario": co.sc.name, "mode": co.mode, "secure": co.signer is not None,
            "signed_messages": co.signer.sealed if co.signer is not None else 0, "dt": co.dt,
            "duration": co.K * co.dt, "steps": co.K, "agents": agents,
            "leader": {"steps": int(tel.have[0].sum()), "overruns": int(lc.get("overruns", 0)),
                       "computed_steps": int(tel.computed0.sum()),
                       "invalid_by_reason": lc.get("invalid_by_reason", {})},
            "resumed": [{"t": t, "step": k} for t, k in co.book.resumed],
            "steps_per_s": (co.K / wall) if wall > 0 else None, "wall_s": wall,
            "invalid": tot["invalid"], "stale": tot["stale"], "late": tot["late"], "overruns": tot["overruns"],
            "late_switches": co.late_switches, "coordinator_invalid": co.invalid,
            "coordinator_invalid_by_reason": {**co.liveness.refused, **co.tel_guard.refused},
            "switching": co.switching_report(),
            "died": sorted(n for n in co.died if n not in planned),
            "lost_by_fault": sorted(n for n in co.died if n in planned),
            # nodes that reported the end of their run short of K steps (gave up): a failed run
            "stopped_early": {str(n): int(k) for n, k in sorted(co.report_step.items())
                              if stopped_short(co.mode, co.K, k) and n not in planned}}


def fault_report(book, agents: dict) -> list[dict]:
    """Per fault: what was planned, when it was enacted (injector), when liveliness
    detected it, when the node was back in step, and its effect."""
    out = []
    t_of = lambda i, ev: next((d for d in book.injected if d.get("i") == i and d.get("ev") == ev), None)
    for f in book.plan.faults:
        st, en = t_of(f.index, "start"), t_of(f.index, "end")
        row = {"index": f.index, "kind": f.kind, "description": f.describe(), "start_step": f.start,
               "end_step": f.end, "every": f.every, "enacted_step": st and st.get("k"),
               "detected_at": None, "recovered_at": None, "effect": ""}
        if f.kind == "drop_link":
            row["detected_at"] = 0.0
            row["effect"] = (f"edge {f.src} -> {f.dst} absent from step {f.start}"
                             + (f" to {f.end}" if f.end is not None else " for good")
                             + (f", every {f.every} steps" if f.every else "")
                             + " (announced ahead as an assignment; the receiver's subscription removed)")
            if f.end is not None:
                row["recovered_at"] = 0.0
        elif f.kind in ("kill", "pause") and f.agent is None and st is not None:
            row.update(_coordinator_row(book, f, st, en))
        elif f.kind in ("kill", "pause") and st is not None:
            lost = [t for t, _ in book.lost.get(f.agent, []) if t >= st["t"] - 0.05]
            if lost:
                row["detected_at"] = round(lost[0] - st["t"], 4)
            back = [(t, k) for t, k in book.rejoined_at.get(f.agent, []) if en is not None and t >= en["t"]]
            rj = [J for t, J in book.back.get(f.agent, []) if en is not None and t >= en["t"]]
            if back:
                row["recovered_at"] = round(back[0][0] - en["t"], 4)
            row["effect"] = (f"{node_label(f.node)} {'killed' if f.kind == 'kill' else 'paused'} at step {st.get('k')}"
                             + (f", lost by liveliness after {row['detected_at']:.3f} s" if lost else
                                ", not seen lost by liveliness")
                             + (f"; rejoined at step {rj[0]}" if rj else ("; did not come back" if en is None
                                                                         else "; not back in step"))
                             + "; edges absent at its neighbours (dead or rejoining): "
                             + str(sum(r.get("absent_dead", 0) for r in agents.values())))
        elif f.kind == "inject":
            bad = {}
            for r in agents.values():
                for k, v in r.get("invalid_by_reason", {}).items():
                    bad[k] = bad.get(k, 0) + v
            sent = en.get("sent") if en else None
            row["detected_at"] = 0.0 if bad else None
            row["recovered_at"] = 0.0 if en else None
            row["effect"] = (f"bad samples on {node_label(f.node)}'s output key"
                             + (f" ({sent} sent)" if sent is not None else "")
                             + f"; dropped by the receivers, by reason: {bad}")
        elif f.kind == "partition":
            row["effect"] = "transport-level; enacted by the network-namespace tooling, not by cornet run"
        out.append(row)
    return out


def _coordinator_row(book, f, st: dict, en: dict | None) -> dict:
    """Detection: the injector seeing the coordinator's liveliness token go (as every node
    does); recovery: from the restart (kill; `--resume`) or SIGCONT (pause) to the
    coordinator having taken the fleet over again (its first grant or announcement)."""
    ev = lambda name: [d for d in book.injected if d.get("i") == f.index and d.get("ev") == name]
    lost, back = ev("lost"), ev("back")
    out = {"detected_at": round(lost[0]["t"] - st["t"], 4) if lost else None, "recovered_at": None}
    took = [(t, k) for t, k in book.resumed if en is not None and t >= en["t"]]
    if took:
        out["recovered_at"] = round(took[0][0] - en["t"], 4)
    elif back and en is not None:
        out["recovered_at"] = round(max(0.0, back[-1]["t"] - en["t"]), 4)
    out["effect"] = (f"coordinator {'killed' if f.kind == 'kill' else 'paused'} at step {st.get('k')}"
                     + (f", its token gone after {out['detected_at']:.3f} s" if lost else "")
                     + (f"; resumed (--resume), took the fleet over at step {took[0][1]}" if took else
                        "; back" if back else "; not back")
                     + "; no edge removed (lockstep: the fleet waited; realtime: the agents followed "
                       "the announced schedule)")
    return out


def theory(co, E: dict) -> dict:
    """experienced_certificate of the plan vs. the measured run: converging when, for
    every agent, max |e_i| over the last switching period of the run is below half its
    max over the period before (or below 1e-6). Whole periods, because |e| need not
    decrease within one (an empty graph lets it grow)."""
    try:
        from coordinator.analysis.certify import experienced_certificate
        fd = co.fleet
        if not hasattr(fd, "dwell"):          # bundles from a directory: design for the theory
            from shared.design import design_fleet
            fd = design_fleet(co.sc)
        cert = experienced_certificate(fd, co.faults, co.K)
    except Exception as exc:
        cert = {"exact": False, "reason": f"{type(exc).__name__}: {exc}"}
    K = co.K
    P = co.fleet.schedule.period_steps if co.fleet.schedule.repeat else K // 10
    W = max(1, min(P, K // 2))
    a, b = K - 2 * W, K - W
    prev_rows, tail_rows = co.tel.rows(a, b), co.tel.rows(b, K)      # kept rows (--record-every)
    measured, windows = True, {}
    for i in co.ids:
        e = E[i]
        ep, et = e[prev_rows], e[tail_rows]
        prev = float(np.nanmax(np.abs(ep))) if np.isfinite(ep).any() else float("nan")
        tail = float(np.nanmax(np.abs(et))) if np.isfinite(et).any() else float("nan")
        ok = (tail <= 1e-6) or (tail <= 0.5 * prev)
        windows[str(i)] = {"max_abs_e_prev_window": prev, "max_abs_e_tail": tail, "converging": bool(ok)}
        measured = measured and bool(ok)
    pred = cert.get("converges")
    return {"predicted_converges": pred, "measured_converges": measured,
            "agree": None if pred is None else bool(pred) == measured, "certificate": {
                k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in cert.items()},
            "per_agent": windows}


def summary_table(res: dict) -> str:
    lines = [f"{res['scenario']}: {res['mode']} run, {res['steps']} steps of {res['dt']:g} s "
             f"({res['steps_per_s'] or 0:.0f} steps/s)"
             + ("; secure: mutual TLS, access control per node, signed ASSIGN/CLOCK" if res.get("secure") else ""),
             f"{'agent':>6} {'final |e|':>11} {'tail |e|':>11} {'conv t':>8} {'steps':>7} {'recv':>8} "
             f"{'invalid':>8} {'stale':>7} {'late':>6} {'overruns':>9}"]
    for aid, r in res["agents"].items():
        fe = "-" if r["final_abs_e"] is None else f"{r['final_abs_e']:.3e}"
        te = "-" if r["max_abs_e_tail"] is None else f"{r['max_abs_e_tail']:.3e}"
        if not r.get("e_available", True):
            fe, te = "n/a", "n/a"
        ct = "-" if r["convergence_time"] is None else f"{r['convergence_time']:.2f}"
        lines.append(f"{aid:>6} {fe:>11} {te:>11} {ct:>8} {r['steps']:>7} {r['received']:>8} "
                     f"{r['invalid']:>8} {r['stale']:>7} {r.get('late', 0):>6} {r['overruns']:>9}")
    lines.append(f"leader: {res['leader']['steps']} steps, {res['leader']['overruns']} overruns; "
                 f"late switches {res['late_switches']}")
    for aid, r in res["agents"].items():
        if not r.get("e_available", True):
            rt = r.get("max_abs_residual_tail")
            lines.append(f"agent {aid}: e: n/a (no ground truth from its plant); measured residual |y_d - yhat| "
                         f"tail {'-' if rt is None else format(rt, '.3e')}")
        if r.get("plant_lost"):
            lines.append(f"agent {aid}: PLANT LOST for {r['plant_lost']} step(s): safe action "
                         f"on_plant_loss = {r['on_plant_loss']!r} (u {'held' if r['on_plant_loss'] == 'hold' else 'zero'})")
    for pid, pl in sorted(res.get("plants", {}).items()):
        lat = pl.get("latency", {})
        if pl.get("lost"):
            lines.append(f"plant {pid}: lost (its process ended without a report)")
        elif lat.get("samples"):
            lines.append(f"plant {pid}: {pl['commands']} commands; sensor-to-actuator latency p50 {lat['p50_ms']:.2f} ms, "
                         f"p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms; late {pl['late']}")
        else:
            lines.append(f"plant {pid}: {pl['commands']} commands, {pl['repeats']} repeated, "
                         f"{pl['invalid']} invalid")
    rc = res.get("rejected_control") or {}
    if rc.get("total"):          # coordinator/launch/attack_report.py
        lines.append(f"REFUSED CONTROL: {rc['total']} ("
                     + ", ".join(f"{r} {n}" for r, n in sorted(rc["by_reason"].items())) + "; "
                     + ", ".join(f"{n} {k}" for n, k in sorted(rc["by_node"].items())) + ")")
    if res["died"]:
        lines.append(f"DIED: {res['died']} (0 = leader)")
    for n, k in res.get("stopped_early", {}).items():
        lines.append(f"STOPPED EARLY: {node_label(int(n))} at step {k} of {res['steps']} (it gave up waiting "
                     f"for a grant): the run is incomplete")
    for n, router in res.get("unreachable", {}).items():
        lines.append(f"UNREACHABLE: {node_label(int(n))} (its process ran on; {router}, "
                     f"the router it is a client of, failed)")
    if res.get("lost_by_fault"):
        lines.append(f"lost to the fault plan and not back: {res['lost_by_fault']}")
    fmt = lambda v: "-" if v is None else f"{v:.3f} s"
    for f in res.get("faults", []):
        lines.append(f"fault {f['index'] + 1}: {f['description']}; detected {fmt(f['detected_at'])}, "
                     f"recovered {fmt(f['recovered_at'])}: {f['effect']}")
    cert = res.get("certificate")
    if cert:
        f = lambda v: "-" if v is None else f"{v:+.3f}"
        sw = res.get("switching", {})
        line = (f"switching: {sw.get('kind')} signal, {len(sw.get('switches', []))} intervals; measured decay rate "
                f"{f(cert['measured_rate'])} 1/s, experienced signal (exact) {f(cert['experienced']['decay_rate'])}")
        cl = cert.get("class")
        if cl:
            line += f"; class: {cl['verdict']}, bound {f(cl['rate_bound'])}"
            if cl.get("sampled"):
                sm = cl["sampled"]
                line += f", sampled {f(sm['rate_mean'])} [{f(sm['rate_ci'][0])}, {f(sm['rate_ci'][1])}]"
        line += {True: ": AGREE", False: ": DISAGREE", None: ""}[cert["agree"]]
        lines.append(line)
    live = [d for d in res.get("switching", {}).get("live", [])]
    for d in live:
        lines.append(f"live switch (asked at step {d['asked_at']}): {d['message']}")
    th = res.get("theory")
    if th:
        pc, mc = th["predicted_converges"], th["measured_converges"]
        verdict = "AGREE" if th["agree"] else ("DISAGREE" if th["agree"] is not None else "no prediction")
        lines.append(f"theory: the experienced signal {'converges' if pc else 'does not converge' if pc is not None else '?'}"
                     f" (certificate); measured: {'converging' if mc else 'NOT converging'}: {verdict}")
    return "\n".join(lines)
