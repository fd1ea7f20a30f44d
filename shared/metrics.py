"""Run metrics shared by the simulator and the distributed runtime (numpy only)."""
from __future__ import annotations

import numpy as np

CONVERGED = 1e-3     # |e_i| threshold of convergence_time


def error_metrics(dt: float, e: np.ndarray, u: np.ndarray) -> dict:
    """max |e_i| over the last 10 % of the steps, the first time after which |e_i| stays
    below 1e-3 (None if never), peak |u_i|, final |e_i|, and the number of steps with data.
    Steps without telemetry (NaN rows, e.g. realtime overruns) are skipped."""
    mag = np.max(np.abs(e), axis=1) if e.shape[1] else np.zeros(len(e))
    ok = ~np.isnan(mag)
    steps = len(mag)
    tail = max(1, steps // 10)
    tail_vals = mag[-tail:][ok[-tail:]]
    above = np.flatnonzero(ok & ~(mag < CONVERGED))
    if not ok.any():
        conv = None
    elif above.size == 0:
        conv = 0.0
    elif above[-1] == np.flatnonzero(ok)[-1]:
        conv = None
    else:
        conv = float((above[-1] + 1) * dt)
    last = np.flatnonzero(ok)
    return {"max_abs_e_tail": float(tail_vals.max()) if tail_vals.size else None,
            "convergence_time": conv,
            "peak_abs_u": float(np.nanmax(np.abs(u))) if u.size and ok.any() else 0.0,
            "final_abs_e": float(mag[last[-1]]) if last.size else None,
            "steps": int(ok.sum())}


def with_measured(m: dict, r: np.ndarray, u: np.ndarray) -> dict:
    """`m` (error_metrics) completed with what is measured, also without ground truth:
    ``e_available`` (False when no step has e_i: the plant reports no (x, w), docs/plants.md),
    ``max_abs_residual_tail`` (max |r_i| = |y_d,i - yhat_i| over the last 10 % of the steps with
    data) and, without e, ``peak_abs_u`` and ``steps`` from the rows of r that have data."""
    mag = np.max(np.abs(r), axis=1) if r.ndim == 2 and r.shape[1] and len(r) else np.zeros(len(r))
    ok = ~np.isnan(mag)
    tail = max(1, len(mag) // 10)
    vals = mag[-tail:][ok[-tail:]]
    out = dict(m)
    out["e_available"] = m["final_abs_e"] is not None          # some step had e_i
    out["max_abs_residual_tail"] = float(vals.max()) if vals.size else None
    if not out["e_available"]:
        out["steps"] = int(ok.sum())
        out["peak_abs_u"] = float(np.nanmax(np.abs(u))) if u.size and ok.any() else 0.0
    return out
