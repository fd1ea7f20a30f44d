"""Switching traces: a recorded switching signal as a CSV file of `time,graph` rows.

Each row is the start of an interval: from `time` (seconds, on the dt grid) on, `graph` is
active until the next row's time; after the last row the last graph stays active. The
first row is at time 0, times strictly increase. This is the format `kind = "trace"`
reads, every `cornet run` writes (runs/<run id>/switching.csv), `cornet simulate
--switching-trace` replays and `cornet certify` writes for a counterexample.

Pure parsing and formatting (no numpy): `parse_trace` checks everything against the
scenario's graph names and the step; the caller reads the file.
"""
from __future__ import annotations

import math
from pathlib import Path

from .errors import ScenarioError

HEADER = "time,graph"


def parse_trace(text: str, graphs, where: str) -> tuple[tuple[float, str], ...]:
    """(time, graph) rows of a trace; `graphs` are the known graph names. Raises
    ScenarioError naming the line and what is wrong."""
    rows: list[tuple[float, str]] = []
    lines = text.splitlines()
    first = True
    for no, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if first and line.replace(" ", "").lower() == HEADER:
            first = False
            continue
        first = False
        parts = [p.strip() for p in line.split(",")]
        if len(parts) != 2:
            raise ScenarioError(f"{where} line {no}: {line!r} must be 'time,graph'")
        try:
            t = float(parts[0])
        except ValueError:
            raise ScenarioError(f"{where} line {no}: time {parts[0]!r} is not a number") from None
        if not math.isfinite(t) or t < 0:
            raise ScenarioError(f"{where} line {no}: time {parts[0]!r} must be a finite number >= 0")
        g = parts[1]
        if g not in graphs:
            raise ScenarioError(f"{where} line {no}: unknown graph {g!r}; graphs are {sorted(graphs)}")
        if rows and t <= rows[-1][0]:
            raise ScenarioError(f"{where} line {no}: time {t:g} is not after the previous row's {rows[-1][0]:g} "
                                f"(times must strictly increase)")
        rows.append((t, g))
    if not rows:
        raise ScenarioError(f"{where}: no rows; a trace needs at least '0,GRAPH'")
    if rows[0][0] != 0.0:
        raise ScenarioError(f"{where}: the first row is at time {rows[0][0]:g}; a trace starts at time 0")
    return tuple(rows)


def check_on_grid(rows, dt: float, where: str) -> list[int]:
    """Start step of every row; each time must be a multiple of dt (to 1e-9 of a step)."""
    out = []
    for t, g in rows:
        k = t / dt
        if abs(k - round(k)) > 1e-9 * max(1.0, k):
            raise ScenarioError(f"{where}: time {t:g} (graph {g!r}) is not on the dt = {dt:g} s grid "
                                f"({k:.6g} steps)")
        out.append(int(round(k)))
    return out


def format_trace(switches, dt: float) -> str:
    """CSV text of [(start step, graph)], consecutive repeats of one graph merged."""
    lines = [HEADER]
    last = None
    for k, g in switches:
        if g == last:
            continue
        lines.append(f"{_time(k, dt)},{g}")
        last = g
    return "\n".join(lines) + "\n"


def _time(k: int, dt: float) -> str:
    t = round(k * dt, 9)            # 0.30000000000000004 -> 0.3; times are on the grid to 1e-9
    return repr(float(t)) if t != int(t) else f"{int(t)}.0"


def read_trace(path: str | Path, graphs) -> tuple[tuple[float, str], ...]:
    """A recorded switching signal from a CSV file (outside data: shared/reader.py checks
    its size and encoding; `parse_trace` its rows)."""
    from .limits import MAX_TRACE_BYTES, MAX_TRACE_ROWS
    from .reader import decode_utf8, read_bytes
    p = Path(path)
    data = read_bytes(p, "switching trace", max_bytes=MAX_TRACE_BYTES)
    rows = data.count(b"\n")
    if rows > MAX_TRACE_ROWS + 1:            # counted before parsing: the header and one row a line
        raise ScenarioError(f"switching trace {p} has {rows:,} lines; the limit is {MAX_TRACE_ROWS:,} switches "
                            "(docs/scenario.md, Limits)")
    text = decode_utf8(data, f"switching trace {p}")
    return parse_trace(text, graphs, str(p))
