"""Realtime `cornet run`: a wall-clock fixed-step fleet converges and reports its
overruns and stale edges. With no overrun and no stale edge the realtime run is the
lockstep computation (every neighbour value is of exactly step m), so it must then equal
the simulation; with some it must still converge (the observers reject the few missed
exchanges)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from shared.design import design_fleet
from shared.scenario import load_scenario
from coordinator.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SCEN = "scenarios/paper-example-1.toml"


def _run(*extra, timeout=120):
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--mode", "realtime", "--json", *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_realtime_run_at_100_hz_converges_and_reports_overruns(tmp_path):
    npz = tmp_path / "rt.npz"
    doc = _run("--duration", "15", "--save", str(npz))
    K = doc["steps"]
    assert K == 1500
    assert isinstance(doc["overruns"], int) and isinstance(doc["stale"], int)
    got = np.load(npz)
    sc = load_scenario(ROOT / SCEN).with_overrides(duration=15.0)
    sim = simulate(design_fleet(sc))
    for aid, a in doc["agents"].items():
        assert a["steps"] >= 0.95 * K, a                 # at most 5 % of the periods lost to overruns
        e = got[f"e_{aid}"]
        peak = np.nanmax(np.abs(e))
        # the simulation decays |e| by more than 10x in 15 s on this example (tail 0.07 / 0.32 / 0.30
        # from peaks 2.5 / 22 / 4.8)
        assert a["max_abs_e_tail"] <= 0.1 * peak, (aid, a["max_abs_e_tail"], peak)
        # bit-equal to the simulation only when every step used the neighbour values of
        # exactly the step the design assumes (no overrun, no absent edge, no late value)
        if doc["overruns"] == 0 and doc["stale"] == 0 and doc["late"] == 0:
            ok = ~np.isnan(e[:, 0])
            assert np.max(np.abs(e[ok] - sim.e[int(aid)][ok])) <= 1e-12


def test_realtime_at_1_khz_counts_overruns_and_stale_edges_and_completes():
    doc = _run("--duration", "2", "--dt", "0.001")
    assert doc["steps"] == 2000
    for a in doc["agents"].values():
        for key in ("overruns", "stale", "invalid", "received"):
            assert isinstance(a[key], int) and a[key] >= 0
        assert a["received"] > 0 and a["steps"] + a["overruns"] >= 0.9 * doc["steps"]
