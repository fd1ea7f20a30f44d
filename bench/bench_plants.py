"""Robustness of the regulation to what real plants do (docs/plants.md): measurement noise,
model mismatch, actuator saturation, and a physics engine integrating the plant.

    python bench/bench_plants.py                 # every row (the table of docs/plants.md)
    python bench/bench_plants.py --row saturation   # one group: robustness | saturation | disturbance | mujoco

The noise and mismatch rows (`--row robustness`) are one `cornet sweep studies/robustness.toml`.

Each row is `cornet simulate` of a shipped scenario with plant options set as a user would
write them ([plant] table, shared/plant_options.py); the figure is the tail max |e_i| (the
largest |e_i| over the last 10 % of the run, over all agents). Runs are seeded, so every
figure is reproducible exactly; only the wall time varies. Example 1 runs for DURATION s
(converged by ~31 s; the nominal tail is at rounding level).
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.analysis.simulate import simulate          # noqa: E402
from shared.design import design_fleet             # noqa: E402
from shared.scenario import parse_scenario         # noqa: E402

DURATION = 100.0
EX1 = ROOT / "scenarios" / "paper-example-1.toml"
SLIDERS = ROOT / "scenarios" / "mujoco-sliders.toml"
STUDY = ROOT / "studies" / "robustness.toml"


def tail(path: Path, plant: dict | None = None, per_agent: dict | None = None, duration: float | None = None,
         x_init: list | None = None) -> dict:
    doc = tomllib.loads(path.read_text())
    doc = copy.deepcopy(doc)
    if duration:
        doc["time"]["duration"] = duration
    if plant:
        doc["plant"] = plant
    for a in doc["agent"]:
        if x_init is not None:
            a["x_init"] = x_init
        if per_agent:
            a.setdefault("plant", {}).update(per_agent)
    res = simulate(design_fleet(parse_scenario(doc, source=str(path))))
    m = res.metrics()
    return {"tail": max(v["max_abs_e_tail"] for v in m.values()),
            "peak_u": max(v["peak_abs_u"] for v in m.values())}


def row(label: str, value: str, cmd: str) -> None:
    print(f"| {label} | {value} | `{cmd}` |", flush=True)


def robustness() -> None:
    """The noise and mismatch rows: one `cornet sweep studies/robustness.toml` (docs/studies.md),
    which replaced this script's own loop over them; the same simulations, run on Dask."""
    cmd = "cornet sweep studies/robustness.toml"
    with tempfile.TemporaryDirectory(prefix="bench-plants-") as tmp:
        r = subprocess.run([sys.executable, "-m", "coordinator.cli", "sweep", str(STUDY), "--out", tmp, "--json",
                            "--quiet", "--no-figures"], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                           capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{cmd} failed ({r.returncode}):\n{r.stderr}")
    by = json.loads(r.stdout)["summary"]["by_parameter"]
    for g in by["plant.noise_std"]:
        t = g["tail_abs_e"]["worst"]
        row("nominal (Example 1)" if g["value"] == 0 else f"noise_std {g['value']:g}",
            f"{t:.2e}" + (f" (ratio {t / g['value']:.1f})" if g["value"] else ""), cmd)
    for g in by["plant.mismatch"]:
        t = g["tail_abs_e"]
        row(f"mismatch {g['value']:.0%} (seeds 1..5)", f"median {t['median']:.2e}, worst {t['worst']:.2e}", cmd)


def saturation() -> None:
    free = tail(EX1, duration=DURATION)
    for frac in (0.9, 0.5, 0.2):
        lvl = round(frac * free["peak_u"], 3)
        t = tail(EX1, {"u_max": lvl}, duration=DURATION)["tail"]
        row(f"Example 1, u_max {lvl:g} ({frac:.0%} of the free peak {free['peak_u']:.2f})", f"{t:.2e}",
            "python bench/bench_plants.py --row saturation")
    # the sliders need |u| = a sqrt(m^2 + c^2) in steady state (a = 0.5, omega = 1):
    # 0.559, 1.118, 0.269 for agents 1, 2, 3. Started 2 m away, agent 2 asks for 1.45 in
    # the transient: 1.2 binds only then, 1.0 and 0.5 also in steady state
    far = [2.0, 0.0]
    peak = tail(SLIDERS, x_init=far)["peak_u"]
    for lvl in (1.2, 1.0, 0.5):
        t = tail(SLIDERS, {"u_max": lvl}, x_init=far)["tail"]
        row(f"MuJoCo sliders (RK4) from 2 m away, u_max {lvl:g} (free peak {peak:.2f})", f"{t:.2e}",
            "python bench/bench_plants.py --row saturation")


def disturbance() -> None:
    t = tail(EX1, per_agent={"input_disturbance": [0.1]}, duration=DURATION)["tail"]
    row("input_disturbance 0.1 on every agent", f"{t:.2e}", "python bench/bench_plants.py --row disturbance")


def mujoco() -> None:
    for integ in ("RK4", "Euler"):
        t = tail(SLIDERS, per_agent={"integrator": integ})["tail"]
        row(f"MuJoCo sliders, {integ} (1 ms engine step)", f"{t:.2e}", "python bench/bench_plants.py --row mujoco")


ROWS = {"robustness": robustness, "saturation": saturation, "disturbance": disturbance, "mujoco": mujoco}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--row", choices=sorted(ROWS), action="append", help="only these groups (repeatable)")
    args = p.parse_args()
    print("| case | tail max abs e_i (last 10 %) | command |\n|---|---|---|")
    for name in args.row or ROWS:
        ROWS[name]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
