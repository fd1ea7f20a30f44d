"""A study's results: one tidy table (a row per job: its parameters as columns, then its
metrics), the summary per parameter value (mean, spread, worst, a 95 % confidence interval
of the mean), and the figures (metric against parameter with its spread; the distribution
of fitted decay rates beside the certificate's bound).

Pure functions of the result documents (coordinator/sweep/jobs.py) except the writers.

The confidence interval is Student's t interval of the mean, mean +- t(0.975, n-1) s / sqrt(n),
with s the sample standard deviation (ddof = 1): it assumes the jobs of one value are
independent draws (seeds), which is what a study's seeds are for; with n = 1 there is none.
"Worst" is the largest value (an error, a rate, a time) except for `converges`, where it is
the smallest (any job that does not converge). NaN (a metric a job does not have: no
decay to fit, never converged) is counted apart (`n_nan`) and left out of the statistics.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from shared.json_out import dumps as json_dumps

from .study import LOWER_IS_WORSE

FIXED_COLUMNS = ("job", "key", "group", "status")


def _scalar(v):
    """A parameter value as a table cell: numbers, strings and booleans as they are, the
    rest (lists, tables) as their JSON text."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return json_dumps(v, sort_keys=True)


def rows(results: list[dict], parameters: list[str], metrics: list[str]) -> list[dict]:
    """One dictionary per job: job index, key, group, status, parameters, metrics, wall_s."""
    out = []
    for i, r in enumerate(results):
        row = {"job": i, "key": r["key"], "group": r["group"], "status": r["status"]}
        for p in parameters:
            row[p] = _scalar(r["params"].get(p))
        m = r.get("metrics") or {}
        for k in metrics:
            v = m.get(k)
            row[k] = float("nan") if v is None and k not in ("diverged", "converges") else v
        row["wall_s"] = r.get("wall_s")
        row["message"] = r.get("message", "")
        out.append(row)
    return out


def _column(values: list):
    """A pyarrow array of one column: numbers as float64 (int64 when all are integers),
    booleans as bool, anything mixed as strings."""
    import pyarrow as pa
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else (v if isinstance(v, str) else json_dumps(v)) for v in values],
                    type=pa.string())


def write_table(table_rows: list[dict], out_dir: Path) -> list[Path]:
    """DIR/results.parquet and DIR/results.csv (written to a temporary name, then renamed)."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq
    names = list(table_rows[0]) if table_rows else list(FIXED_COLUMNS)
    tbl = pa.table({n: _column([r.get(n) for r in table_rows]) for n in names})
    paths = []
    for name, write in (("results.parquet", lambda t, p: pq.write_table(t, p)),
                        ("results.csv", lambda t, p: pcsv.write_csv(t, p))):
        paths.append(_replace(out_dir / name, lambda tmp: write(tbl, str(tmp))))
    return paths


def _replace(final: Path, write) -> Path:
    """`write(tmp)` to a temporary name beside `final`, then renamed over it: a reader (or
    a study interrupted meanwhile) sees the old file or the new one, never half of one."""
    tmp = final.with_name(f".{final.name}.tmp")
    try:
        write(tmp)
        tmp.replace(final)
    finally:
        tmp.unlink(missing_ok=True)
    return final


def stats(values: list, metric: str) -> dict:
    """n, n_nan, mean, std, min, median, max, worst and the 95 % t interval of the mean of one
    metric's values (booleans: the fraction true as the mean)."""
    from scipy.special import stdtrit          # the t quantile (scipy.stats costs seconds to import)
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        arr = np.array(vals, dtype=float)
    else:
        arr = np.array([float(v) for v in vals], dtype=float)
    finite = arr[np.isfinite(arr)]
    n = int(finite.size)
    out = {"n": n, "n_nan": int(arr.size - n), "mean": None, "std": None, "min": None, "median": None,
           "max": None, "worst": None, "ci95": None}
    if n == 0:
        return out
    mean = float(finite.mean())
    std = float(finite.std(ddof=1)) if n > 1 else 0.0
    out.update(mean=mean, std=std, min=float(finite.min()), median=float(np.median(finite)), max=float(finite.max()))
    out["worst"] = out["min"] if metric in LOWER_IS_WORSE else out["max"]
    if n > 1:
        half = float(stdtrit(n - 1, 0.975)) * std / math.sqrt(n)
        out["ci95"] = [mean - half, mean + half]
    return out


def summarize(table_rows: list[dict], parameters: list[str], metrics: list[str]) -> dict:
    """{"all": {metric: stats}, "by_parameter": {param: [{"value", "jobs", metric: stats}, ...]}}
    over the jobs that ran (status ok); a parameter's values in the order they first appear."""
    ok = [r for r in table_rows if r["status"] == "ok"]
    doc = {"jobs": len(table_rows), "ok": len(ok), "refused": sum(r["status"] == "refused" for r in table_rows),
           "all": {m: stats([r[m] for r in ok], m) for m in metrics}, "by_parameter": {}}
    for p in parameters:
        values: list = []
        for r in ok:
            if r[p] is not None and r[p] not in values:
                values.append(r[p])
        if len(values) < 2 and all(r[p] is not None for r in ok):
            continue                          # not varied: nothing to compare
        doc["by_parameter"][p] = [
            {"value": v, "jobs": sum(r[p] == v for r in ok),
             **{m: stats([r[m] for r in ok if r[p] == v], m) for m in metrics}} for v in values]
    return doc


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


TEXT_METRICS = 3             # metrics in the printed summary (all of them are in summary.json)
TEXT_VALUES = 12             # a parameter with more values than this, one job each, is not listed per value


def summary_text(summary: dict, metrics: list[str], bound: dict | None = None) -> str:
    """The summary as text: per parameter value, the first TEXT_METRICS metrics' mean with its
    95 % interval, the median and the worst job."""
    lines = [f"{summary['ok']} of {summary['jobs']} jobs ran" + (f", {summary['refused']} refused" if summary["refused"]
                                                                 else "")]
    shown = metrics[:TEXT_METRICS]
    for p, groups in summary["by_parameter"].items():
        if len(groups) > TEXT_VALUES and all(g["jobs"] == 1 for g in groups):
            lines.append(f"by {p}: {len(groups)} values, one job each (a seed: nothing to aggregate per value; "
                         f"each job is a row of the table, every value in summary.json)")
            continue
        lines.append(f"by {p}:")
        lines.append(f"  {'value':>10} {'jobs':>5}" + "".join(f" {m + ' mean [95% CI]':>30} {'median':>9} {'worst':>9}"
                                                          for m in shown))
        for g in groups:
            cells = ""
            for m in shown:
                s = g[m]
                ci = f" [{_fmt(s['ci95'][0])}, {_fmt(s['ci95'][1])}]" if s["ci95"] else ""
                cells += f" {_fmt(s['mean']) + ci:>30} {_fmt(s['median']):>9} {_fmt(s['worst']):>9}"
            lines.append(f"  {_fmt(g['value']):>10} {g['jobs']:>5}{cells}")
    lines.append("all jobs: " + "; ".join(
        f"{m} mean {_fmt(s['mean'])}, worst {_fmt(s['worst'])}" + (f" ({s['n_nan']} without)" if s["n_nan"] else "")
        for m, s in summary["all"].items()))
    if bound:
        lines.append(f"certificate of the base scenario (cornet certify): {bound_text(bound)}")
    return "\n".join(lines)


def bound_of(certify_result: dict | None) -> dict | None:
    """From the base scenario's `cornet certify` result: the certified decay rate (periodic:
    exact; a class: the bound over all members) and the sampled interval of a class."""
    if not certify_result or certify_result.get("status") != "ok":
        return None
    m = certify_result["metrics"]
    worst = certify_result["certify"].get("worst_case")
    out = {"decay_rate": m["decay_rate"], "converges": m["converges"], "class": worst is not None,
           "verdict": worst["verdict"] if worst else ("converges" if m["converges"] else "diverges")}
    if worst and worst.get("rate_lower") is not None:
        out["rate_lower"] = worst["rate_lower"]      # the slowest member found (a periodic one, exactly)
    if m.get("sampled_rate_lo") is not None and not _isnan(m.get("sampled_rate_lo")):
        out["sampled_rate_mean"] = m["sampled_rate_mean"]
        out["sampled_ci"] = [m["sampled_rate_lo"], m["sampled_rate_hi"]]
    return out


def _isnan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def bound_text(b: dict) -> str:
    s = f"{'class bound' if b['class'] else 'exact rate'} {_fmt(b['decay_rate'])} 1/s"
    if b.get("rate_lower") is not None:
        s += f", slowest member found {_fmt(b['rate_lower'])} 1/s"
    if b.get("sampled_ci"):
        s += f", sampled members {_fmt(b['sampled_rate_mean'])} [{_fmt(b['sampled_ci'][0])}, {_fmt(b['sampled_ci'][1])}] 1/s"
    return s + f" ({b.get('verdict') or ('converges' if b['converges'] else 'not certified')})"


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def figures(table_rows: list[dict], summary: dict, metrics: list[str], out_dir: Path, bound: dict | None = None) -> list[Path]:
    """fig-PARAM.png for each varied numeric parameter (each metric against it: every job,
    the mean with its 95 % interval, min..max), and fig-decay-rate.png (the distribution of
    the fitted decay rates, the certificate's bound and sampled interval beside it)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in table_rows if r["status"] == "ok"]
    shown = [m for m in metrics if m not in ("diverged", "converges")]
    paths = []
    for p, groups in summary["by_parameter"].items():
        xs = [g["value"] for g in groups]
        if not _numeric(xs) or len(xs) < 2 or not shown:
            continue
        fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.4), squeeze=False)
        for ax, m in zip(axes[0], shown):
            pts = [(r[p], r[m]) for r in ok if r[p] is not None and isinstance(r[m], (int, float)) and math.isfinite(r[m])]
            if pts:
                ax.scatter(*zip(*pts), s=8, alpha=0.35, color="tab:blue", label="jobs")
            mx = [(g["value"], g[m]) for g in groups if g[m]["mean"] is not None]
            if mx:
                x = np.array([v for v, _ in mx], dtype=float)
                mean = np.array([s["mean"] for _, s in mx])
                lo = np.array([s["ci95"][0] if s["ci95"] else s["mean"] for _, s in mx])
                hi = np.array([s["ci95"][1] if s["ci95"] else s["mean"] for _, s in mx])
                ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="o-", color="black", capsize=3,
                            label="mean, 95% CI")
                ax.fill_between(x, [s["min"] for _, s in mx], [s["max"] for _, s in mx], alpha=0.15,
                                color="tab:orange", label="min..max")
            if all(v > 0 for v in xs) and max(xs) / min(xs) >= 100:
                ax.set_xscale("log")
            ys = [y for _, y in pts]
            if ys and min(ys) > 0 and max(ys) / min(ys) >= 100:
                ax.set_yscale("log")
            ax.set_xlabel(p)
            ax.set_title(m, fontsize=9)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        paths.append(_replace(out_dir / f"fig-{_file_part(p)}.png", lambda tmp: fig.savefig(tmp, dpi=110, format="png")))
        plt.close(fig)
    rates = [r["decay_rate"] for r in ok if "decay_rate" in r and isinstance(r["decay_rate"], float)
             and math.isfinite(r["decay_rate"])]
    if rates and "decay_rate" in metrics and any("tail_abs_e" in r or "final_abs_e" in r for r in ok):
        fig, ax = plt.subplots(figsize=(6, 3.6))
        ax.hist(rates, bins=min(40, max(5, len(rates) // 5)), color="tab:blue", alpha=0.7,
                label=f"fitted decay rate of {len(rates)} runs")
        if bound:
            if bound.get("decay_rate") is not None and math.isfinite(bound["decay_rate"]):
                ax.axvline(bound["decay_rate"], color="red", lw=2,
                           label=f"certificate: {'class bound' if bound['class'] else 'exact'} {bound['decay_rate']:+.3f}")
            if bound.get("rate_lower") is not None and math.isfinite(bound["rate_lower"]):
                ax.axvline(bound["rate_lower"], color="purple", lw=1.5, ls="--",
                           label=f"certify: slowest member found {bound['rate_lower']:+.3f}")
            if bound.get("sampled_ci"):
                ax.axvspan(*bound["sampled_ci"], color="green", alpha=0.25,
                           label=f"certify's sampled interval [{bound['sampled_ci'][0]:+.3f}, {bound['sampled_ci'][1]:+.3f}]")
        ax.set_xlabel("decay rate of max_i |e_i(t)| (1/s)")
        ax.set_ylabel("jobs")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(_replace(out_dir / "fig-decay-rate.png", lambda tmp: fig.savefig(tmp, dpi=110, format="png")))
        plt.close(fig)
    return paths


def _file_part(p: str) -> str:
    from shared.names import safe_name
    return safe_name(p.replace(".", "-"))
