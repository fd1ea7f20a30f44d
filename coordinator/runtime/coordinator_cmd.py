"""`cornet coordinator SCENARIO`: parse the options, open the session and the recorder,
run the `Coordinator` (coordinator/runtime/coordinator.py), print and write its result."""
from __future__ import annotations

import sys
import uuid
from pathlib import Path

import zenoh

from shared.errors import ScenarioError
from shared.keys import FleetKeys
from shared.limits import check_memory
from shared.names import safe_name
from agent.secure_io import setup as setup_secure
from agent.zenoh_io import add_zenoh_args, make_config
from coordinator.runtime.faults import load_plan
from coordinator.runtime.journal import Journal, read_journal
from coordinator.runtime.grant import DEFAULT_STALE, DEFAULT_TIMEOUT, DEFAULT_WINDOW
from coordinator.runtime.results import summary_table
from coordinator.runtime.bundles import load_fleet
from coordinator.runtime.coordinator import Coordinator
from coordinator.runtime.takeover import replay, take_over
from coordinator.analysis.trajectories import TrajectorySlots, slot_steps_for
from shared import json_out


def open_recorder(fleet, run_id: str, rrd=None, connect=None, serve=False, **long_run):
    """The Rerun recorder (coordinator/record/recorder.py) when a sink is asked for; else None.
    `long_run`: record_every, rotate_bytes, rotate_seconds (docs/rerun.md, long runs)."""
    if not (rrd or connect or serve):
        return None
    try:
        from coordinator.record.recorder import FleetRecorder
    except ImportError as exc:
        print(f"cornet: recorder unavailable ({exc}); running without it", file=sys.stderr)
        return None
    return FleetRecorder(fleet, run_id, rrd=rrd, connect=connect, serve=serve, **long_run)


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    from coordinator.cliutil import add_time_overrides, int_in, parser, positive_float
    from coordinator.record.options import add_decimation_arguments
    p = parser("cornet coordinator", "run the switching coordinator of a fleet")
    p.add_argument("scenario", help="scenario TOML file")
    add_time_overrides(p)
    add_zenoh_args(p)
    p.add_argument("--bundle-dir", metavar="DIR", help="serve the bundles of DIR (cornet design --bundle DIR) "
                   "instead of designing here")
    p.add_argument("--window", type=int_in(2, 10 ** 6), default=DEFAULT_WINDOW,
                   help=f"lockstep grant window in steps (default {DEFAULT_WINDOW})")
    p.add_argument("--timeout", type=positive_float, default=DEFAULT_TIMEOUT, help="lockstep: seconds a silent neighbour is "
                   f"waited for before its edge is absent for the step (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--stale", type=int_in(0, 10 ** 6), default=DEFAULT_STALE,
                   help=f"realtime staleness bound in steps (default {DEFAULT_STALE})")
    p.add_argument("--wait", type=positive_float, default=30.0, help="seconds to wait for every node to be alive")
    p.add_argument("--await-injector", action="store_true",
                   help="before step 0, wait (at most --wait s) for the fault injector of `cornet run` to report "
                   "it reaches every node (set by cornet run when the plan kills, pauses or injects)")
    p.add_argument("--result", metavar="FILE", help="write the result document (JSON) to FILE")
    p.add_argument("--save", metavar="FILE.npz", help="save e, x, w, u, z per agent and x0 (from telemetry)")
    p.add_argument("--json", action="store_true", help="print the result document instead of the table")
    p.add_argument("--switching-out", metavar="FILE.csv",
                   help="write the switching signal the fleet experienced (trace rows time,graph)")
    p.add_argument("--rrd", metavar="FILE", help="record telemetry to a Rerun .rrd file")
    p.add_argument("--rerun-connect", metavar="URL", help="stream telemetry to a Rerun viewer")
    p.add_argument("--rerun-serve", action="store_true", help="serve the recording over gRPC")
    p.add_argument("--faults", metavar="FILE", help="fault plan ([[fault]] tables, docs/faults.md), in addition "
                   "to the scenario's [[fault]]; the coordinator enacts drop_link and logs every fault")
    add_decimation_arguments(p)
    p.add_argument("--journal", metavar="FILE", help="journal what a coordinator started with --resume needs "
                   "(the epoch, telemetry, fault reports, losses and rejoins) to FILE, appended as it comes")
    p.add_argument("--resume", action="store_true", help="take over a running fleet whose coordinator died: read "
                   "--journal FILE, learn each node's step from PROGRESS, announce what is in force again and "
                   "continue the schedule (docs/faults.md)")
    return p


def main(argv: list[str]) -> int:
    from coordinator.cliutil import check_writable, load_with_overrides
    from coordinator.record.options import check_recording_options, rotate_bytes_of
    p = build_parser()
    args = p.parse_args(argv)
    # everything checked before any work: options, output paths, the scenario, memory, the plan
    long_run = dict(record_every=args.record_every, rotate_bytes=rotate_bytes_of(args),
                    rotate_seconds=args.rotate_seconds)
    check_recording_options(connect=args.rerun_connect, **long_run)
    check_writable(args.result, "--result")
    check_writable(args.save, "--save")
    check_writable(args.rrd, "--rrd", parent_exists=True)
    if args.resume and not args.journal:
        raise ScenarioError("--resume needs --journal FILE (the journal the coordinator before wrote)")
    if args.window < 2:
        raise ScenarioError(f"--window {args.window}: must be at least 2 steps")
    if args.stale < 0:
        raise ScenarioError(f"--stale {args.stale}: must be >= 0")
    keys = FleetKeys(args.fleet)
    sc = load_with_overrides(args.scenario, args)
    K = sc.steps
    check_memory(sc, K, stride=args.record_every,
                 hint="; shorten --duration or keep every N-th step with --record-every N", suggest_stride=True)
    plan = load_plan(sc, args.faults)
    fleet = load_fleet(sc, args.bundle_dir)
    records = read_journal(args.journal) if args.resume else []
    journal = Journal(args.journal, resume=args.resume) if args.journal else None
    conf = make_config(args)
    secure = setup_secure(args, "coordinator", conf)     # files and config checked before anything starts
    from agent.node import link_keys       # the keys of the nodes' reports (shared/out_mac.py)
    from coordinator.signals import stop_on_signals
    rec = open_recorder(fleet, safe_name(args.run_id) if args.run_id else uuid.uuid4().hex[:12], args.rrd,
                        args.rerun_connect, args.rerun_serve, **long_run)
    try:
        # SIGTERM as SIGINT: KeyboardInterrupt, so the finally below completes the .rrd
        with stop_on_signals(), zenoh.open(conf) as session:
            co = Coordinator(session, keys, fleet, K, args.run_mode, window=args.window, timeout=args.timeout,
                             stale=args.stale, recorder=rec, faults=plan, record_every=args.record_every,
                             journal=journal, signer=secure and secure.signer,
                             report_keys=link_keys(args, "progress") if secure else None)
            slot_steps = slot_steps_for(co.tel, sc.dt, args.rotate_seconds, long_run["rotate_bytes"])
            if args.save and slot_steps:      # rotated trajectories: slot files written as the run goes
                co.tel.slots = TrajectorySlots(co.tel, args.save, slot_steps)
            if args.resume:
                co._t0_wall = replay(co, records)
                if args.run_mode == "realtime" and co._t0_wall is None:
                    raise ScenarioError(f"--resume: journal {args.journal} has no realtime epoch (the run "
                                        f"had not started)")
                take_over(co, args.wait)
            else:
                for f in plan.faults:
                    co.event(f"fault plan: {f.describe()}")
                try:
                    co.wait_nodes(args.wait, injector=args.await_injector)
                except TimeoutError as exc:
                    print(f"cornet coordinator: {exc}", file=sys.stderr)
                    return 3
            wall = co.run_lockstep() if args.run_mode == "lockstep" else co.run_realtime()
            co.stop()
            res = co.results(wall)
            res["first_step_wall"] = co.first_grant_wall if args.run_mode == "lockstep" else co._t0_wall
            if args.save and co.tel.slots is not None:
                co.tel.slots.finish()
                res["trajectory_files"] = len(co.tel.slots.files)
                res["trajectory_late_rows"] = co.tel.slots.late_rows   # in the summary, not in the files
            elif args.save:
                co.save(args.save)
    finally:
        if rec is not None:
            rec.close()
        if journal is not None:
            journal.close()
    if args.result:
        Path(args.result).write_text(json_out.dumps(res, indent=1))
    if args.switching_out:
        from coordinator.launch.outputs import write_switching
        write_switching(res, sc.dt, Path(args.switching_out))
    print(json_out.dumps(res, indent=1) if args.json else summary_table(res))
    # a node whose telemetry never arrived did not run (e.g. no link to it): fail loudly
    silent = [int(i) for i, a in res["agents"].items() if a["steps"] == 0 and int(i) not in res["lost_by_fault"]]
    if res["leader"]["steps"] == 0:
        silent.insert(0, 0)
    if silent:
        print(f"cornet coordinator: no telemetry at all from node(s) {silent} (0 = leader): they did not run or "
              f"cannot reach the coordinator; check the Zenoh endpoints (every pair of processes needs a direct "
              f"link, docs/runtime.md)", file=sys.stderr)
        return 1
    if res["stopped_early"]:
        print(f"cornet coordinator: the run is incomplete: node(s) stopped early at "
              f"{ {int(n): k for n, k in res['stopped_early'].items()} } (node: last step done, of "
              f"{res['steps']}; 0 = leader)", file=sys.stderr)
        return 1
    return 1 if res["died"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
