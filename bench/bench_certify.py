"""Certificates at scale: `cornet certify` of generated fleets (Example 1's three plant
types in turn, a chain and a star graph switched every 2 s) at N = 10, 50, 100, 200 agents,
wall time and peak memory of each run in its own process, beside the dense baseline (one
product of the whole network's step matrices, what cornet did before the block
structure: design, continuous design by expm per interval, both fixed-step monodromies),
measured side by side in this run. Wall time follows the shared machine's load; CPU time
(user + sys of each child) is the figure to compare.

    PYTHONPATH=$PWD python3 bench/bench_certify.py [--sizes 10,50,100,200] [--baseline-max 100]

Goal (issue 15): N = 200 in <= 10 s and <= 500 MB, no nan in the report.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.toml_out import dumps  # noqa: E402


def fleet(n: int, path: Path) -> Path:
    doc = tomllib.loads((ROOT / "scenarios/paper-example-1.toml").read_text())
    types = doc["agent"]
    doc["agent"] = [dict(types[(i - 1) % len(types)], id=i) for i in range(1, n + 1)]
    doc["name"] = f"generated-{n}"
    doc["graph"] = [{"name": "chain", "edges": [[0, 1]] + [[i, i + 1] for i in range(1, n)]},
                    {"name": "star", "edges": [[0, i] for i in range(1, n + 1)]}]
    doc["switching"] = {"sequence": [["chain", 2.0], ["star", 2.0]]}
    doc.pop("fault", None)
    path.write_text(dumps(doc))
    return path


CHILD = r"""
import json, resource, sys, time, io, contextlib
t0 = time.perf_counter()
mode, path = sys.argv[1], sys.argv[2]
if mode == "cornet":
    from coordinator.cli import main
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["certify", path, "--json"])
    out = buf.getvalue()
    ok = rc == 0 and "NaN" not in out and "nan" not in out
    doc = json.loads(out)
    rate = doc["fixed_step"]["exact"]["decay_rate"]
else:
    # the dense pipeline cornet certify ran before the block structure: whole-network
    # matrices, the continuous design by expm per interval and both fixed-step monodromies
    import numpy as np, scipy.linalg as sla
    from shared.scenario import load_scenario
    from shared.design import design_fleet
    from shared.certificate import step_matrix, continuous_generator, _scaled_power, _normalise, _rho
    fd = design_fleet(load_scenario(path)); sc = fd.scenario
    def mono_rate(factors):
        mono, ls = None, 0.0
        for Mk, lk in factors:
            mono = Mk if mono is None else Mk @ mono
            mono, l2 = _normalise(mono); ls += lk + l2
        return (float(np.log(_rho(mono))) + ls) / sc.switching.period
    for disc in ("exact", "emulate"):
        b = [fd.bundles(disc)[i] for i in sc.agent_ids]
        r = mono_rate(_scaled_power(step_matrix(b, sc.graphs[g].adjacency, sc.delay), int(round(d / sc.dt)))
                      for g, d in sc.switching.sequence)
        rate = r if disc == "exact" else rate
    cos = [fd.continuous[i] for i in sc.agent_ids]
    plants = [(a.A, a.B, a.Cs, a.Cd) for a in sc.agents]
    def cont_factor(g, T):
        G = continuous_generator(cos, plants, sc.graphs[g].adjacency)
        pieces = max(1, int(np.ceil(T * max(1.0, np.max(np.abs(np.linalg.eigvals(G).real))) / 50.0)))
        step, lk = _normalise(sla.expm(G * (T / pieces)))
        Mk, lp = _scaled_power(step, pieces)
        return Mk, lp + pieces * lk
    mono_rate(cont_factor(g, d) for g, d in sc.switching.sequence)
    ok = True
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": ru.ru_utime + ru.ru_stime, "rss_mb": ru.ru_maxrss / 1024,
                  "ok": ok, "rate": rate}))
"""


def run(mode: str, path: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", CHILD, mode, str(path)], capture_output=True, text=True, env=env,
                         timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,50,100,200")
    ap.add_argument("--baseline-max", type=int, default=100, help="largest N for the dense baseline (slow)")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    print(f"{'N':>4} {'certify s':>10} {'cpu s':>6} {'MB':>5} {'no nan':>7} {'rate':>9} | {'dense s':>8} {'cpu s':>6} "
          f"{'MB':>5} {'rate':>9} {'cpu ratio':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            p = fleet(n, Path(tmp) / f"f{n}.toml")
            new = run("cornet", p)
            line = (f"{n:>4} {new['wall']:10.2f} {new['cpu']:6.2f} {new['rss_mb']:5.0f} {str(new['ok']):>7} "
                    f"{new['rate']:+9.4f} |")
            if n <= args.baseline_max:
                old = run("dense", p)
                line += (f" {old['wall']:8.2f} {old['cpu']:6.2f} {old['rss_mb']:5.0f} {old['rate']:+9.4f} "
                         f"{old['cpu'] / new['cpu']:8.1f}x")
            else:
                line += "   (dense baseline skipped: --baseline-max)"
            print(line, flush=True)
    print("wall on a shared machine follows its load; cpu (user + sys of the child) less so")
    print("certify: the whole `cornet certify --json` (design of every agent, continuous and both fixed-step "
          "monodromies, empty-graph growth); dense: the same design and the three monodromies with whole-network "
          "matrices, as cornet certify computed them before the block structure (rate: exact design)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
