"""`cornet sweep STUDY.toml [--out DIR] [--workers N | --scheduler ADDRESS | --serial]
[--dry-run] [--json] [--no-figures]`

Reads and checks the study and every job it expands to (a bad study: one message, exit 2,
nothing run), prints its size (jobs, those already finished, the estimated time and disk),
then runs the missing jobs on Dask and writes, in DIR (default runs/sweeps/STUDY-NAME):

    jobs/KEY.toml        each job's expanded scenario (`cornet simulate jobs/KEY.toml` by hand)
    results/KEY.json     each job's result, written when it is done (re-runs skip these)
    results.parquet/.csv the table: one row per job, parameters, metrics
    summary.json         the summary per parameter value (and the base scenario's certificate)
    fig-*.png            the figures
    recordings/KEY.rrd   with [study] record = true: one recording per job (parameters attached)

SIGINT stops the study; every job finished so far is kept, and the same command finishes the
rest (exit status 130).
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from shared.cli_args import check_writable, int_in
from shared.errors import ScenarioError
from shared.names import safe_name

from ..cliutil import dumps, parser, write_atomic
from . import results as R
from .jobs import load_result, write_job_files
from .run import ClusterStarter, Progress, run_dask, run_serial, write_missing
from .study import Job, Study, bound_job, expand, job_settings, load_study

RESULT_BYTES = 4096          # a result document (metrics and the per-agent figures of cornet simulate)
RRD_BYTES_PER_AGENT_STEP = 120


def spec_of(job: Job, study: Study) -> dict:
    settings = job_settings(study)
    if job.group == "bound":
        settings = {**settings, "job": "certify", "record": False, "samples": study.samples}
    return {"key": job.key, "job": job.job, "params": job.params, "group": job.group, "settings": settings,
            "estimate_s": job.estimate_s}


def _fmt_s(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def size_text(study: Study, jobs: list[Job], finished: set, workers: int, serial: bool, disk: int,
              scheduler: str | None = None) -> str:
    """The study's size, printed before anything runs: jobs, finished ones, time, disk."""
    from shared.limits import _fmt_bytes
    todo = [j for j in jobs if j.group != "bound"]
    done = sum(j.key in finished for j in todo)
    est = sum(j.estimate_s for j in jobs if j.key not in finished)
    lanes = 1 if serial else max(1, workers)
    per = sum(j.estimate_s for j in todo) / max(1, len(todo))
    groups = {}
    for j in todo:
        groups[j.group] = groups.get(j.group, 0) + 1
    parts = " + ".join(f"{n} ({g})" for g, n in groups.items())
    when = (f"~{_fmt_s(est)} of work for the cluster at {scheduler}" if scheduler else
            f"~{_fmt_s(est / lanes)} on {'this process' if serial else f'{lanes} worker(s)'}")
    return (f"study {study.name}: {len(todo)} {study.job} jobs ({parts}){' + the base certificate' if study.bound else ''}; "
            f"{done} already finished; estimated ~{per:.2g} s per job, {when}; disk ~{_fmt_bytes(disk)}")


def main(argv: list[str]) -> int:
    p = parser("cornet sweep", "Run a study (a grid or random draws of a scenario's parameters) on Dask.")
    p.add_argument("study", help="the study file (docs/studies.md)")
    p.add_argument("--out", metavar="DIR", help="where the jobs and results go (default runs/sweeps/NAME); "
                                                  "re-running with the same DIR finishes what is missing")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int_in(1, 1024), metavar="N",
                   help="workers of the LocalCluster (default: one per core)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    g.add_argument("--serial", action="store_true", help="no Dask: the jobs one after another in this process")
    p.add_argument("--dry-run", action="store_true", help="check the study and print its size; run nothing")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON document")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)

    study = load_study(args.study)
    jobs = expand(study)                         # every job checked before any runs
    all_jobs = jobs + ([bound_job(study)] if study.bound else [])
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / safe_name(study.name)
    check_writable(out, "--out", directory=True)

    finished = {j.key for j in all_jobs if load_result(out, j.key) is not None} if out.is_dir() else set()
    import os
    workers = args.workers or os.cpu_count() or 1
    steps_agents = sum(len(j.doc.get("agent", [])) * _steps(j) for j in jobs) if study.record else 0
    disk = sum(len(str(j.doc)) + RESULT_BYTES for j in all_jobs) + steps_agents * RRD_BYTES_PER_AGENT_STEP
    info = sys.stderr if args.json else sys.stdout
    print(size_text(study, all_jobs, finished, workers, args.serial, disk, args.scheduler),
          file=info, flush=True)
    if args.dry_run:
        return 0

    missing = [j for j in all_jobs if j.key not in finished]
    starter = None
    if missing and not args.serial:
        starter = ClusterStarter(args.workers, args.scheduler)   # starts while the job files are written
        if args.scheduler:
            try:
                starter.client()             # a scheduler that cannot be reached: one message, nothing written
            except BaseException:
                starter.close()
                raise
    t0 = time.perf_counter()
    threading.Thread(target=_warm_imports, name="cornet-sweep-imports", daemon=True).start()
    progress = Progress(len(all_jobs), len(finished), quiet=args.quiet or args.json)
    try:
        write_job_files(all_jobs, out)
        specs = [spec_of(j, study) for j in missing]
        if not specs:
            ran = []
        elif args.serial:
            ran = run_serial(specs, out, progress, len(finished))
        else:
            ran = run_dask(specs, out, starter, progress, len(finished))
            write_missing(ran, out)
    except KeyboardInterrupt:
        interrupted = True
    else:
        interrupted = False
    finally:
        progress.close()
        if starter is not None:
            starter.close()                  # the workers stop; a job they finish meanwhile is kept
    if interrupted:
        done = sum(load_result(out, j.key) is not None for j in all_jobs)
        print(f"cornet sweep: interrupted: {done} of {len(all_jobs)} jobs finished and kept in {out}; "
              f"the same command runs the other {len(all_jobs) - done}", file=sys.stderr, flush=True)
        raise KeyboardInterrupt
    wall = time.perf_counter() - t0
    return _report(study, jobs, out, args, ran_count=len(ran), skipped=len(finished), wall=wall)


def _warm_imports() -> None:
    """While the jobs run: the modules the table, summary and figures need (seconds of
    imports on a loaded machine, otherwise paid after the last job)."""
    import importlib
    for name in ("matplotlib", "pyarrow.csv", "pyarrow.parquet", "scipy.special"):
        importlib.import_module(name)


def _steps(job: Job) -> int:
    from shared.limits import run_steps
    t = job.doc.get("time", {})
    try:
        return run_steps(float(t["duration"]), float(t["dt"]))
    except (KeyError, TypeError, ValueError, ZeroDivisionError, ScenarioError):
        return 0


def _report(study: Study, jobs: list[Job], out: Path, args, ran_count: int, skipped: int, wall: float) -> int:
    results = [load_result(out, j.key) for j in jobs]
    lost = [j.key for j, r in zip(jobs, results) if r is None]
    if lost:
        raise ScenarioError(f"{len(lost)} job(s) have no result in {out}/results (e.g. {lost[0]}): re-run the study")
    params = study.parameters
    metrics = list(study.metrics)
    table = R.rows(results, params, metrics)
    files = R.write_table(table, out)
    summary = R.summarize(table, params, metrics)
    bound = R.bound_of(load_result(out, bound_job(study).key)) if study.bound else None
    doc = {"study": study.name, "study_file": str(study.path), "scenario": str(study.scenario_path),
           "job": study.job, "parameters": params, "metrics": metrics, "out": str(out),
           "ran": ran_count, "skipped_finished": skipped, "wall_s": wall, "summary": summary, "bound": bound,
           "table": [str(f) for f in files]}
    if not args.no_figures:
        doc["figures"] = [str(f) for f in R.figures(table, summary, metrics, out, bound)]
    write_atomic(out / "summary.json", dumps(doc))    # strict JSON: a NaN mean is null
    if args.json:
        print(dumps(doc))
        return 0
    print(f"ran {ran_count} job(s), {skipped} already finished, in {wall:.1f} s; results in {out}")
    print(R.summary_text(summary, metrics, bound))
    for f in files + [Path(f) for f in doc.get("figures", [])]:
        print(f"  {f}")
    return 0

