"""A recording its writer could not finish: found and completed, nothing lost.

A coordinator killed by SIGKILL (or by the machine) never writes its .rrd file's footer:
`rerun rrd verify` then fails with "Missing RRD footer", though every batch sent before the
kill is in the file. `complete_recordings` runs after such a death (`cornet run`): each
recording that does not verify is rewritten by `rerun rrd optimize` (the CLI next to the
interpreter, installed with rerun-sdk) into a complete file at the same path, verified, and
the original is kept beside it as ``<stem>.incomplete.rrd``; what it did is returned as
lines for the operator. No rerun import here: the CLI does the work.
"""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
from pathlib import Path

TIMEOUT = 120.0          # s per CLI call: a recording of a long run is rewritten in seconds


def rerun_cli() -> str | None:
    """The `rerun` executable installed with rerun-sdk (next to the interpreter), else PATH's."""
    here = Path(sys.executable).with_name("rerun")
    return str(here) if here.exists() else shutil.which("rerun")


def verify(cli: str, path: str) -> tuple[bool, str]:
    """(`rerun rrd verify` passed, its last line of output)."""
    r = subprocess.run([cli, "rrd", "verify", path], capture_output=True, text=True, timeout=TIMEOUT)
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    return r.returncode == 0, (lines[0] if lines else "")


def incomplete_path(path: str) -> str:
    p = Path(path)
    return str(p.with_name(f"{p.stem}.incomplete{p.suffix or '.rrd'}"))


def complete_recording(cli: str, path: str) -> str | None:
    """Complete one recording that fails verification; None when it verifies as it is.
    Returns the line that says what was done (or why it could not be)."""
    ok, why = verify(cli, path)
    if ok:
        return None
    kept = incomplete_path(path)
    tmp = f"{path}.completing"
    try:
        r = subprocess.run([cli, "rrd", "optimize", "-o", tmp, path], capture_output=True, text=True, timeout=TIMEOUT)
        done, _ = verify(cli, tmp) if r.returncode == 0 and os.path.exists(tmp) else (False, "")
    except subprocess.TimeoutExpired:
        done = False
    if not done:
        if os.path.exists(tmp):
            os.unlink(tmp)
        return (f"{path} is incomplete ({why}) and could not be completed; it is left as it is: "
                f"`rerun {path}` still reads what it holds")
    os.replace(path, kept)          # the original, byte for byte, beside the completed copy
    os.replace(tmp, path)
    return (f"{path} was incomplete ({why}): its writer died before the footer; rewritten complete "
            f"by `rerun rrd optimize` (verified), the original kept as {kept}")


def complete_recordings(pattern: str) -> list[str]:
    """Every recording matching `pattern` (a path, or FILE-*.rrd of a rotated recording):
    complete the ones that fail verification. Returns one line per recording acted on."""
    cli = rerun_cli()
    paths = sorted(p for p in glob.glob(pattern) if not p.endswith(".incomplete.rrd"))
    if not paths:
        return []
    if cli is None:
        return [f"{p}: not checked (no `rerun` executable found to verify it)" for p in paths]
    return [line for line in (complete_recording(cli, p) for p in paths) if line]
