"""Helpers shared by the user-facing commands: scenario loading with command-line
overrides, checked numbers, and atomic file output (nothing half-written)."""
from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

from shared.cli_args import (OneLineParser, check_writable, int_in, nonneg_float,  # noqa: F401 (re-exported)
                             positive_float)
from shared.errors import ScenarioError
from shared.scenario import Scenario, load_scenario


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser whose errors are one ScenarioError line (shared/cli_args.py)."""
    return OneLineParser(prog=prog, description=description)


def add_time_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dt", type=positive_float, help="fixed step in seconds (overrides [time] dt)")
    p.add_argument("--duration", type=positive_float, help="run length in seconds (overrides [time] duration)")
    p.add_argument("--delay", type=int, choices=(0, 1), help="steps of message delay (overrides [time] delay)")
    p.add_argument("--discretization", choices=("exact", "emulate"), help="overrides [time] discretization")


def add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="run a design certified not to converge anyway (for study)")


def load_with_overrides(path: str, args) -> Scenario:
    sc = load_scenario(path)
    kw = {}
    for key in ("dt", "duration", "delay", "discretization", "eps"):
        v = getattr(args, key, None)
        if v is not None:
            if isinstance(v, float) and not math.isfinite(v):
                raise ScenarioError(f"--{key} = {v} must be a finite number")
            kw[key] = v
    return sc.with_overrides(**kw) if kw else sc


def with_switching_trace(sc: Scenario, path: str | None) -> Scenario:
    """The scenario with its switching signal replaced by the recorded one in `path`
    (rows time,graph), checked against its graphs and dt; unchanged when path is None."""
    if not path:
        return sc
    from shared.scenario import Switching
    from shared.trace import read_trace
    return sc.with_overrides(switching=Switching(kind="trace", trace=read_trace(path, sc.graphs), file=str(path)))


def write_atomic(path: str | Path, data: bytes | str, mode: int | None = None) -> None:
    """Write to a temporary file in the same directory, then rename over the target (with
    `mode`, the file has it from the start: a private key is never readable by others)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, (0o666 & ~umask) if mode is None else mode)   # as open() would (mkstemp: 0600)
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def dumps(doc) -> str:
    """A `--json` document: strict JSON (shared/json_out.py)."""
    from shared.json_out import dumps as strict_dumps
    return strict_dumps(doc, indent=2)


def fmt_matrix(M, indent: str = "      ") -> str:
    import numpy as np
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.size == 0:
        return indent + "[]"
    M = np.where(np.abs(M) < 5e-13, 0.0, M)       # print -1e-17 as 0
    rows = ["  ".join(f"{v:9.4f}" for v in r) for r in M]
    return "\n".join(indent + "[" + r + " ]" for r in rows)
