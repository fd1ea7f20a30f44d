"""What `cornet run` leaves behind: summary.json, switching.csv (the signal the agents
experienced), the figures, and the run's certificate for a non-periodic signal."""
from __future__ import annotations

from pathlib import Path

from shared import json_out


def recording_pattern(args) -> str:
    """The run's .rrd file, or FILE-*.rrd when it is rotated (FILE-0000.rrd, ...)."""
    rrd = args.rrd
    if args.rotate_mb is not None or args.rotate_seconds is not None:
        rrd = str(Path(rrd).with_name(f"{Path(rrd).stem}-*{Path(rrd).suffix or '.rrd'}"))
    return rrd


def write_outputs(fd, res: dict, out: Path, args, quiet: bool) -> None:
    """summary.json and the figures next to the recording and the trajectories."""
    from coordinator.cliutil import write_atomic
    write_atomic(out / "summary.json", json_out.dumps(res, indent=1))
    write_switching(res, fd.scenario.dt, out / "switching.csv")
    from coordinator.analysis.trajectories import saved_files
    figs = []
    saved = saved_files(args.save)
    if saved:
        from coordinator.record.run_outputs import write_figures
        figs = write_figures(fd, args.save, out / "outputs.png")
    rrd = recording_pattern(args)
    if not quiet:
        print(f"outputs in {out}/: summary.json, {Path(rrd).name} (open with `rerun {rrd}`), "
              f"{Path(saved[0]).name if len(saved) == 1 else Path(args.save).stem + '-*.npz' if saved else Path(args.save).name}"
              + "".join(f", {f.name}" for f in figs) + ", switching.csv")


def run_certificate(fd, res: dict, npz: str) -> dict:
    """The run against the certificate of its (non-periodic) signal: coordinator/analysis/certify.py."""
    import numpy as np

    from coordinator.analysis.certify import run_against_certificate
    data = np.load(npz)
    errors = {i: data[f"e_{i}"] for i in fd.scenario.agent_ids}
    return run_against_certificate(fd, errors, res["switching"]["switches"])


def write_switching(res: dict, dt: float, path: Path) -> None:
    """The signal the run experienced, in the trace format (`cornet simulate --switching-trace`)."""
    from coordinator.cliutil import write_atomic
    from shared.trace import format_trace
    sw = res.get("switching")
    if sw:
        write_atomic(path, format_trace([(int(k), g) for k, g in sw["switches"]], dt))
