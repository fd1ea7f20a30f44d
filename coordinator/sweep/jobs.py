"""One job of a study, computed exactly as the command a user would type:

- ``simulate``: `cornet simulate JOB.toml` (coordinator/analysis/simulate_cmd.py `run_simulation`, the
  one definition of what the command computes), then the study's metrics of its result;
- ``certify``: `cornet certify JOB.toml --json` itself (its document, captured), then the
  metrics read from that document;
- ``run``: `cornet run JOB.toml --run-mode lockstep --json --save FILE.npz` as a process of its own
  (a whole fleet on loopback: a fresh fleet name and free ports, so that workers' runs do not
  meet), then the metrics of its summary and of its trajectories (the decay rate).

JOB.toml is the job's expanded scenario, written by `write_job_files` before anything runs;
`cornet simulate DIR/jobs/KEY.toml --json` reproduces a job by hand. Each result is written
atomically to DIR/results/KEY.json as soon as the job is done (`run_chunk`), so that an
interrupted study keeps every finished job, and a chunk retried after a lost worker skips
the jobs already written.

A job the commands refuse (a design certified not to converge, without ``force``) is a
result with ``status = "refused"`` and the message, not a failure of the study.
"""
from __future__ import annotations

import contextlib
import io
import json
import time
from pathlib import Path

from shared.errors import ScenarioError
from shared.json_out import dumps as json_dumps
from shared.reader import read_bytes

RESULTS, JOBFILES, RECORDINGS = "results", "jobs", "recordings"
MAX_RESULT_BYTES = 64 * 1024 * 1024     # a result file read back (a certify document of a long trace is ~MBs)


def _nan(v) -> float:
    return float("nan") if v is None else float(v)


def _worst(values) -> float:
    vals = [v for v in values if v is not None]
    return float(max(vals)) if vals else float("nan")


def simulate_metrics(fd, res, doc: dict) -> dict:
    """The study metrics of one `cornet simulate` result (docs/studies.md, metrics): the worst
    agent of each per-agent figure, the fitted decay rate and the certificate's rate."""
    from coordinator.analysis.certify import measured_decay_rate
    agents = doc["agents"].values()
    never = any(m["convergence_time"] is None for m in agents if m["e_available"])
    cert = doc["certificate"]
    rate = measured_decay_rate(fd.scenario.dt, res.e) if res.steps else None
    return {"final_abs_e": _worst(m["final_abs_e"] for m in agents),
            "tail_abs_e": _worst(m["max_abs_e_tail"] for m in agents),
            "convergence_time": float("nan") if never else _worst(m["convergence_time"] for m in agents),
            "peak_abs_u": _worst(m["peak_abs_u"] for m in agents),
            "decay_rate": _nan(rate),
            "cert_decay_rate": _nan(cert["decay_rate"]) if cert and cert.get("periodic") else float("nan"),
            "diverged": doc["diverged"] is not None,
            "ripple": _nan(doc["inter_sample_ripple"])}


def certify_metrics(doc: dict) -> dict:
    """The study metrics of one `cornet certify --json` document (periodic, trace or class)."""
    nan = float("nan")
    out = {"converges": None, "rho": nan, "decay_rate": nan, "sampled_rate_mean": nan,
           "sampled_rate_lo": nan, "sampled_rate_hi": nan}
    runtime = doc["runtime_discretization"]
    if "worst_case" in doc:                     # a class of signals
        w = doc["worst_case"]
        out["converges"] = w["verdict"] == "converges"
        out["decay_rate"] = _nan(w["rate_bound"])
        smp = doc.get("sampled")
        if smp:
            out["sampled_rate_mean"] = float(smp["rate_mean"])
            out["sampled_rate_lo"], out["sampled_rate_hi"] = (float(x) for x in smp["rate_ci"])
    else:
        c = doc["fixed_step"][runtime]
        out.update(converges=bool(c["converges"]), rho=float(c["rho"]), decay_rate=float(c["decay_rate"]))
    return out


def run_job(spec: dict, out_dir: str) -> dict:
    """Compute one job (`spec`: key, job, params, group, settings; its scenario file is
    out_dir/jobs/KEY.toml) and return its result document (not written here)."""
    key, kind = spec["key"], spec["job"]
    path = Path(out_dir) / JOBFILES / f"{key}.toml"
    t0 = time.perf_counter()
    head = {"key": key, "job": kind, "group": spec["group"], "params": spec["params"], "scenario_file": str(path)}
    try:
        if kind == "simulate":
            body = _simulate(path, spec, Path(out_dir))
        elif kind == "run":
            body = _run(path, spec)
        else:
            body = _certify(path, spec, Path(out_dir))
    except ScenarioError as exc:                # the command's refusal (exit 2): a result of the study
        body = {"status": "refused", "message": str(exc), "metrics": {}}
    return {**head, **body, "wall_s": time.perf_counter() - t0, "finished_at": time.time()}


def _simulate(path: Path, spec: dict, out: Path) -> dict:
    import numpy as np

    from coordinator.analysis.simulate_cmd import run_simulation
    from shared.limits import check_memory
    from shared.scenario import load_scenario
    from coordinator.runtime.faults import load_plan
    sc = load_scenario(path)
    check_memory(sc, sc.steps, hint="; shorten the study's time.duration")
    plan = load_plan(sc, None)                  # the scenario's own [[fault]] tables, as cornet simulate reads them
    fd, res, doc = run_simulation(sc, force=spec["settings"]["force"], plan=plan)
    with np.errstate(over="ignore", invalid="ignore"):
        metrics = simulate_metrics(fd, res, doc)
    rrd = None
    if spec["settings"]["record"]:
        rrd = str(out / RECORDINGS / f"{spec['key']}.rrd")
        _record(fd, res, spec, rrd)
    doc.pop("wall_time_s", None)
    return {"status": "ok", "metrics": metrics, "simulate": doc, "recording": rrd}


def _record(fd, res, spec: dict, rrd: str) -> None:
    """One .rrd per job, the study's parameters attached as recording properties."""
    from coordinator.record.record_sim import feed_simulation
    from coordinator.record.recorder import FleetRecorder
    Path(rrd).parent.mkdir(parents=True, exist_ok=True)
    rec = FleetRecorder(fd, f"sweep-{spec['key']}", rrd=rrd)
    props = {k: (v if isinstance(v, (int, float, str, bool)) else json_dumps(v)) for k, v in spec["params"].items()}
    rec.properties("sweep", {**props, "job_key": spec["key"], "group": spec["group"]})
    feed_simulation(fd, res, rec)               # closes the recording


def run_metrics(doc: dict, dt: float, errors: dict) -> dict:
    """The study metrics of one `cornet run --json` summary and its saved e_i."""
    from coordinator.analysis.certify import measured_decay_rate
    agents = doc["agents"].values()
    never = any(m["convergence_time"] is None for m in agents if m["e_available"])
    rate = measured_decay_rate(dt, errors) if errors else None
    return {"final_abs_e": _worst(m["final_abs_e"] for m in agents),
            "tail_abs_e": _worst(m["max_abs_e_tail"] for m in agents),
            "convergence_time": float("nan") if never else _worst(m["convergence_time"] for m in agents),
            "peak_abs_u": _worst(m["peak_abs_u"] for m in agents),
            "decay_rate": _nan(rate),
            "stale": int(doc["stale"]), "invalid": int(doc["invalid"]),
            "steps_per_s": _nan(doc.get("steps_per_s")),
            "failed": bool(doc.get("failed") or doc.get("died") or doc.get("unreachable"))}


def _run(path: Path, spec: dict) -> dict:
    """A lockstep `cornet run` of the job's scenario, bounded in time (5x its estimate plus
    two minutes for the fleet's start-up on a loaded machine)."""
    import subprocess
    import sys
    import tempfile

    import numpy as np

    from shared.scenario import load_scenario
    sc = load_scenario(path)
    with tempfile.TemporaryDirectory(prefix="cornet-sweep-run-") as tmp:
        npz = Path(tmp) / "trajectories.npz"
        from coordinator.launch.run_cmd import run_parser
        from shared.cli_args import argv_of
        argv = [sys.executable, "-m", "coordinator.cli", "run", *argv_of(
            run_parser(), scenario=str(path), run_mode="lockstep", json=True, save=str(npz),
            force=bool(spec["settings"]["force"]))]
        timeout = 120.0 + 5.0 * spec.get("estimate_s", 60.0)
        try:
            r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"cornet run {path} gave no result in {timeout:.0f} s") from None
        if r.returncode == 2:                   # refused, with its one message
            raise ScenarioError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "refused")
        if r.returncode not in (0, 1) or not r.stdout.strip():
            tail = "\n".join(r.stderr.strip().splitlines()[-5:])
            raise RuntimeError(f"cornet run {path} failed (status {r.returncode}): {tail}")
        doc = json.loads(r.stdout)
        errors = {}
        if npz.exists():
            with np.load(npz) as got:
                errors = {i: got[f"e_{i}"] for i in sc.agent_ids if f"e_{i}" in got.files}
    with np.errstate(over="ignore", invalid="ignore"):
        metrics = run_metrics(doc, sc.dt, errors)
    for key in ("wall_s", "wall_total_s", "steps_per_s", "launch_to_first_step_s"):
        doc.pop(key, None)                      # the machine's, not the job's
    return {"status": "ok", "metrics": metrics, "run": doc}


def _certify(path: Path, spec: dict, out: Path) -> dict:
    from coordinator.analysis.certify_cmd import main as certify_main
    argv = [str(path), "--json", "--samples", str(spec["settings"]["samples"]),
            "--counterexample", str(out / JOBFILES / f"{spec['key']}.counterexample.csv")]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):       # one thread per worker (run.py): stdout is this job's
        certify_main(argv)
    doc = json.loads(buf.getvalue())
    return {"status": "ok", "metrics": certify_metrics(doc), "certify": doc}


def result_path(out_dir: str | Path, key: str) -> Path:
    return Path(out_dir) / RESULTS / f"{key}.json"


def load_result(out_dir: str | Path, key: str) -> dict | None:
    """A finished job's result, or None when it is not there or not a result (an empty or
    torn file that write_atomic did not write: the job runs again and replaces it). Read
    through shared/reader.py: something at the path that is not a regular file (a FIFO
    would block the read, a directory could not be replaced) is one ScenarioError."""
    p = result_path(out_dir, key)
    if not p.exists():                          # (a dangling link too: write_atomic replaces it)
        return None
    try:
        data = read_bytes(p, "result file", MAX_RESULT_BYTES, allow_empty=True)
    except ScenarioError as exc:
        raise ScenarioError(f"{exc} (remove it: the job runs again)") from None
    try:
        doc = json.loads(data)
    except ValueError:
        return None
    return doc if isinstance(doc, dict) and doc.get("key") == key and "status" in doc else None


def write_result(out_dir: str | Path, result: dict) -> None:
    """DIR/results/KEY.json, strict JSON (shared/json_out.py: NaN and infinities as null),
    written atomically."""
    from coordinator.cliutil import write_atomic
    write_atomic(result_path(out_dir, result["key"]), json_dumps(result))


def run_chunk(specs: list[dict], out_dir: str) -> list[dict]:
    """A Dask task: several jobs one after another (fewer, longer tasks: the scheduler's cost
    per task is paid once per chunk). A job whose result is already written (a retry after a
    lost worker) is not computed again."""
    out = []
    for spec in specs:
        r = load_result(out_dir, spec["key"])
        if r is None:
            r = run_job(spec, out_dir)
            write_result(out_dir, r)
        out.append(r)
    return out


def write_job_files(jobs, out_dir: Path) -> None:
    """DIR/jobs/KEY.toml: each job's expanded scenario (skipped when already there: the key
    is the hash of its content)."""
    from coordinator.cliutil import write_atomic
    from shared.toml_out import dumps as toml_dumps
    d = out_dir / JOBFILES
    d.mkdir(parents=True, exist_ok=True)
    for j in jobs:
        p = d / f"{j.key}.toml"
        if not p.exists():
            write_atomic(p, toml_dumps(j.doc))
