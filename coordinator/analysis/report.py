"""`cornet report PATH... [--json] [--out DIR] [--metric M]...`: many results side by side.

Each PATH is one of

- a study's directory (`cornet sweep`: its summary.json): one row, the mean and worst of
  each metric over the study's jobs, and its per-parameter summary;
- a run's directory (`cornet run --out DIR`: its summary.json): one row, the worst agent's
  figures and the run's counters;
- .rrd recordings (files, or a directory holding them, e.g. a study's recordings/): all of
  them served as one Rerun dataset (`rr.server.Server`, queried with DataFusion through
  `rerun-sdk[catalog]`), one row per recording: its recording properties (a study's
  parameters, `cornet sweep` with record = true) and the metrics computed from its
  ``agents/ID/e`` series (final and tail max |e_i|, the fitted decay rate).

It prints the comparison table, or one JSON document (--json), and with --out writes
report.json, report.csv and fig-report.png (each metric per row).
"""
from __future__ import annotations

import csv
import io
import json
import math
import re
from pathlib import Path

import numpy as np

from shared.errors import ScenarioError
from shared.json_out import dumps as json_dumps, strict
from shared.reader import read_bytes

from coordinator.cliutil import check_writable, dumps, parser, write_atomic

METRICS = ("final_abs_e", "tail_abs_e", "convergence_time", "decay_rate")
E_COLUMN = re.compile(r"^/agents/(\d+)/e:Scalars:scalars$")
PROPERTY = "property:sweep:"
MAX_SUMMARY_BYTES = 64 * 1024 * 1024   # a summary.json (a study of 100,000 jobs: its per-value summary)


def _load_json(path: Path) -> dict:
    data = read_bytes(path, "summary file", MAX_SUMMARY_BYTES)
    try:
        doc = json.loads(data)
    except ValueError as exc:
        raise ScenarioError(f"{path}: not a JSON summary: {exc}") from None
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: not a JSON summary (a {type(doc).__name__}, expected an object)")
    return doc


def study_row(path: Path, doc: dict) -> dict:
    """A `cornet sweep` summary.json as one row: per metric the mean and the worst job."""
    s = doc["summary"]["all"]
    row = {"source": str(path), "kind": "study", "name": doc["study"], "jobs": doc["summary"]["jobs"]}
    for m, st in s.items():
        row[m] = st.get("mean")
        row[f"{m}_worst"] = st.get("worst")
        row[f"{m}_ci95"] = st.get("ci95")
    row["by_parameter"] = doc["summary"].get("by_parameter", {})
    row["bound"] = doc.get("bound")
    return row


def run_row(path: Path, doc: dict) -> dict:
    """A `cornet run` summary.json as one row: the worst agent and the run's counters."""
    agents = doc.get("agents", {}).values()
    worst = lambda key: max((a[key] for a in agents if a.get(key) is not None), default=None)
    never = any(a.get("convergence_time") is None for a in agents if a.get("e_available", True))
    row = {"source": str(path), "kind": "run", "name": f"{doc.get('scenario')} ({doc.get('mode')})", "jobs": 1,
           "final_abs_e": worst("final_abs_e"), "tail_abs_e": worst("max_abs_e_tail"),
           "convergence_time": None if never else worst("convergence_time"),
           "decay_rate": (doc.get("certificate") or {}).get("measured_rate")}
    for key in ("overruns", "invalid", "stale", "late", "steps_per_s"):
        row[key] = doc.get(key)
    return row


def recording_rows(paths: list[Path]) -> list[dict]:
    """One row per .rrd: its sweep properties and the metrics of its e series, read by
    serving the files as one Rerun dataset and querying it (rerun-sdk[catalog])."""
    try:
        import rerun as rr
        server = rr.server.Server(datasets={"cornet_report": [str(p.resolve()) for p in paths]})
    except Exception as exc:
        raise ScenarioError(f"cannot serve the recordings as a Rerun dataset ({type(exc).__name__}: {exc}); "
                            f"install rerun-sdk[catalog]") from None
    with server:
        ds = server.client().get_dataset("cornet_report")
        segs = ds.segment_table().to_arrow_table().to_pylist()
        names = ds.schema().to_arrow().names
        ids = sorted({int(m.group(1)) for n in names if (m := E_COLUMN.match(n))})
        cols = [f"/agents/{i}/e:Scalars:scalars" for i in ids]
        data = ds.filter_contents([f"/agents/{i}/e" for i in ids]).reader(index="step").to_arrow_table() if ids else None
    rows = []
    for seg in segs:
        sid = seg["rerun_segment_id"]
        url = seg["rerun_storage_urls"][0] if seg["rerun_storage_urls"] else sid
        row = {"source": url.removeprefix("file://"), "kind": "recording",
               "name": (seg.get("property:RecordingInfo:name") or [sid])[0], "jobs": 1}
        for k, v in seg.items():
            if k.startswith(PROPERTY) and k != PROPERTY + "job_key":
                row[k[len(PROPERTY):]] = v[0] if isinstance(v, list) and v else v
        row.update(_e_metrics(data, sid, cols) if data is not None else {m: None for m in METRICS})
        rows.append(row)
    return rows


def _e_metrics(table, segment: str, cols: list[str]) -> dict:
    """final and tail (last 10 %) max_i |e_i|, the fitted decay rate, from one segment's rows."""
    import pyarrow.compute as pc
    from coordinator.analysis.certify import measured_decay_rate
    t = table.filter(pc.equal(table["rerun_segment_id"], segment)).sort_by("step")
    steps = np.array(t["step"].to_pylist())
    if not len(steps):
        return {m: None for m in METRICS}
    per = []
    for c in cols:
        vals = t[c].to_pylist() if c in t.column_names else [None] * len(steps)
        per.append(np.array([max(abs(x) for x in v) if v else np.nan for v in vals], dtype=float))
    E = np.vstack(per)
    mag = np.nanmax(E, axis=0)
    tail = max(1, len(mag) // 10)
    times = t["sim_time"].to_pylist()
    dt = ((times[-1] - times[0]).total_seconds() / max(1, steps[-1] - steps[0])) if len(steps) > 1 else 1.0
    rate = measured_decay_rate(dt, {i: E[i][:, None] for i in range(len(per))})
    return {"final_abs_e": float(mag[-1]), "tail_abs_e": float(np.nanmax(mag[-tail:])), "convergence_time": None,
            "decay_rate": rate}


def gather(paths: list[str]) -> list[dict]:
    """Rows for every PATH, in order (the recordings among them served together)."""
    rows: list[tuple[int, dict]] = []
    rrds: list[tuple[int, Path]] = []
    for n, raw in enumerate(paths):
        p = Path(raw)
        if p.is_file() and p.name == "summary.json":
            p = p.parent
        if p.is_file() and p.suffix == ".rrd":
            rrds.append((n, p))
        elif p.is_dir() and (p / "summary.json").is_file():
            doc = _load_json(p / "summary.json")
            if "study" in doc and "summary" in doc:
                rows.append((n, study_row(p, doc)))
            elif "agents" in doc:
                rows.append((n, run_row(p, doc)))
            else:
                raise ScenarioError(f"{p}/summary.json is neither a study's (cornet sweep) nor a run's (cornet run)")
        elif p.is_dir() and any(f.is_file() for f in p.glob("*.rrd")):
            rrds += [(n, f) for f in sorted(p.glob("*.rrd")) if f.is_file()]   # not a FIFO: the server would wait
        elif not p.exists():
            raise ScenarioError(f"{p}: no such file or directory")
        else:
            raise ScenarioError(f"{p}: not a study or run directory (no summary.json), nor .rrd recordings")
    if rrds:
        rec = recording_rows([f for _, f in rrds])
        order = {str(f.resolve()): n for n, f in rrds}
        rows += [(order.get(r["source"], len(paths)), r) for r in rec]
    return [r for _, r in sorted(rows, key=lambda x: x[0])]


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.3e}" if (abs(v) < 1e-2 or abs(v) >= 1e4) and v != 0 else f"{v:.4g}"
    return str(v)


def table_text(rows: list[dict], metrics: list[str]) -> str:
    extra = sorted({k for r in rows if r["kind"] == "recording" for k in r} - set(metrics)
                   - {"source", "kind", "name", "jobs"})
    head = f"{'name':<34} {'kind':<9} {'jobs':>5}" + "".join(f" {m:>16}" for m in metrics) + \
        "".join(f" {k:>14}" for k in extra)
    lines = [head]
    for r in rows:
        cells = ""
        for m in metrics:
            v = _fmt(r.get(m))
            if r["kind"] == "study" and r.get(f"{m}_worst") is not None:
                v = f"{v} ({_fmt(r[f'{m}_worst'])})"
            cells += f" {v:>16}"
        cells += "".join(f" {_fmt(r.get(k)):>14}" for k in extra)
        lines.append(f"{str(r['name'])[:34]:<34} {r['kind']:<9} {r['jobs']:>5}{cells}")
    if any(r["kind"] == "study" for r in rows):
        lines.append("studies: the mean over their jobs (the worst job in parentheses)")
    return "\n".join(lines)


def write_outputs(rows: list[dict], metrics: list[str], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    flat = [{k: (json_dumps(v) if isinstance(v, (dict, list)) else v) for k, v in r.items()
             if k not in ("by_parameter",)} for r in rows]
    cols: list[str] = []
    for r in flat:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    w.writerows(flat)
    write_atomic(out / "report.csv", buf.getvalue())
    write_atomic(out / "report.json", dumps({"rows": rows}))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.4), squeeze=False)
    labels = [str(r["name"])[:24] for r in rows]
    for ax, m in zip(axes[0], metrics):
        vals = [r.get(m) if isinstance(r.get(m), (int, float)) else np.nan for r in rows]
        worst = [r.get(f"{m}_worst") if isinstance(r.get(f"{m}_worst"), (int, float)) else np.nan for r in rows]
        x = np.arange(len(rows))
        ax.bar(x, vals, color="tab:blue", alpha=0.7, label="value / mean")
        ax.scatter(x, worst, color="red", marker="v", zorder=3, label="worst job")
        pos = [v for v in vals + worst if isinstance(v, float) and v > 0 and math.isfinite(v)]
        if m != "decay_rate" and pos and max(pos) / min(pos) > 100:
            ax.set_yscale("log")
        ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
        ax.set_title(m, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    png = out / "fig-report.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return [out / "report.csv", out / "report.json", png]


def main(argv: list[str]) -> int:
    p = parser("cornet report", "Compare studies, runs and recordings side by side.")
    p.add_argument("paths", nargs="+", metavar="RUN_DIR_OR_RRD",
                   help="a study's directory (cornet sweep), a run's directory (cornet run --out), .rrd files or "
                        "a directory of them")
    p.add_argument("--metric", action="append", choices=METRICS, help="only these metrics (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--out", metavar="DIR", help="write report.json, report.csv and fig-report.png here")
    args = p.parse_args(argv)
    check_writable(args.out, "--out", directory=True)
    metrics = list(args.metric or METRICS)
    rows = strict(gather(args.paths))         # NaN as null (shared/json_out.py), in the CSV too
    files = write_outputs(rows, metrics, Path(args.out)) if args.out else []
    if args.json:
        print(dumps({"metrics": metrics, "rows": rows, "files": [str(f) for f in files]}))
        return 0
    print(table_text(rows, metrics))
    for f in files:
        print(f"  {f}")
    return 0
