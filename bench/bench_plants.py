"""Robustness of the regulation to what real plants do (docs/plants.md): measurement noise,
model mismatch, actuator saturation, and a physics engine integrating the plant.

    python bench/bench_plants.py                 # every row (the table of docs/plants.md)
    python bench/bench_plants.py --row noise     # one group: noise | mismatch | saturation | disturbance | mujoco

Each row is `cornet simulate` of a shipped scenario with plant options set as a user would
write them ([plant] table, shared/plant_options.py); the figure is the tail max |e_i| (the
largest |e_i| over the last 10 % of the run, over all agents). Runs are seeded, so every
figure is reproducible exactly; only the wall time varies. Example 1 runs for DURATION s
(converged by ~31 s; the nominal tail is at rounding level).
"""
from __future__ import annotations

import argparse
import copy
import statistics
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coordinator.simulate import simulate          # noqa: E402
from shared.design import design_fleet             # noqa: E402
from shared.scenario import parse_scenario         # noqa: E402

DURATION = 100.0
SEEDS = (1, 2, 3, 4, 5)
EX1 = ROOT / "scenarios" / "paper-example-1.toml"
SLIDERS = ROOT / "scenarios" / "mujoco-sliders.toml"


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


def noise() -> None:
    base = tail(EX1, duration=DURATION)["tail"]
    row("nominal (Example 1)", f"{base:.2e}", "python bench/bench_plants.py --row noise")
    for std in (1e-4, 1e-3, 1e-2):
        t = tail(EX1, {"noise_std": std, "seed": 1}, duration=DURATION)["tail"]
        row(f"noise_std {std:g}", f"{t:.2e} (ratio {t / std:.1f})", "python bench/bench_plants.py --row noise")


def mismatch() -> None:
    for lvl in (0.01, 0.05, 0.10):
        ts = [tail(EX1, {"mismatch": lvl, "seed": s}, duration=DURATION)["tail"] for s in SEEDS]
        row(f"mismatch {lvl:.0%} (seeds {SEEDS[0]}..{SEEDS[-1]})",
            f"median {statistics.median(ts):.2e}, worst {max(ts):.2e}", "python bench/bench_plants.py --row mismatch")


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


ROWS = {"noise": noise, "mismatch": mismatch, "saturation": saturation, "disturbance": disturbance, "mujoco": mujoco}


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
