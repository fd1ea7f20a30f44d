"""Fault table of docs/faults.md: for each fault kind, in lockstep and in realtime, the
liveliness detection time, the recovery time and max |e_i| after recovery, measured on
Example 1 with a 500 ms lease.

    python bench/bench_faults.py [--duration 40] [--json] [--only leader coordinator ...]

detection: from the injector's SIGKILL / SIGSTOP to the coordinator seeing the token go
(the coordinator's own: to the injector seeing its token go, as every node does);
recovery: from the restart / SIGCONT to the node reporting a step >= its rejoin step (the
coordinator: to the resumed coordinator having taken the fleet over);
max |e_i| after recovery: over every agent, the last 10 s of the run (faults end by 10 s).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from shared.toml_out import dumps  # noqa: E402

PLANS = {
    "kill + restart (agent 1, 1 s)": [{"kind": "kill", "agent": 1, "start": 2.0, "restart_after": 1.0}],
    "pause (agent 3, 1 s)": [{"kind": "pause", "agent": 3, "start": 5.0, "end": 6.0}],
    "drop_link 2 -> 1 (2 s)": [{"kind": "drop_link", "from": 2, "to": 1, "start": 5.0, "end": 7.0}],
    "inject (agent 2, 200/s, all kinds, 8 s)": [{"kind": "inject", "agent": 2, "start": 1.0, "end": 9.0,
                                                   "rate": 200}],
    "kill + restart (leader, 1 s)": [{"kind": "kill", "node": "leader", "start": 2.0, "restart_after": 1.0}],
    "pause (leader, 1 s)": [{"kind": "pause", "node": "leader", "start": 5.0, "end": 6.0}],
    "kill + --resume (coordinator, 1 s)": [{"kind": "kill", "node": "coordinator", "start": 3.0,
                                            "restart_after": 1.0}],
}


def run(mode: str, faults: list, duration: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        plan = Path(d) / "f.toml"
        plan.write_text(dumps({"fault": faults}))
        npz = Path(d) / "r.npz"
        r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml",
                            "--run-mode", mode, "--duration", str(duration), "--faults", str(plan), "--lease", "500",
                            "--json", "--save", str(npz)], cwd=ROOT, capture_output=True, text=True,
                           timeout=duration * 3 + 120)
        doc = json.loads(r.stdout)
        got = np.load(npz)
        tail = int(10.0 / doc["dt"])
        doc["max_e_after"] = max(float(np.nanmax(np.abs(got[k][-tail:]))) for k in got.files if k.startswith("e_"))
        doc["rc"] = r.returncode
        return doc


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--only", nargs="+", metavar="WORD", help="only the faults whose name contains a WORD")
    args = ap.parse_args()
    rows = []
    for mode in ("lockstep", "realtime"):
        for name, faults in PLANS.items():
            if args.only and not any(w in name for w in args.only):
                continue
            doc = run(mode, faults, args.duration)
            f = doc["faults"][0]
            rows.append({"fault": name, "mode": mode, "detected_s": f["detected_at"], "recovered_s": f["recovered_at"],
                         "max_abs_e_after": doc["max_e_after"], "exit": doc["rc"],
                         "invalid": doc["invalid"], "agree": doc["theory"]["agree"]})
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    fmt = lambda v: "-" if v is None else f"{v:.3f}"
    print("| fault | mode | detection (s) | recovery (s) | max abs e_i, last 10 s | bad samples dropped | theory agrees |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['fault']} | {r['mode']} | {fmt(r['detected_s'])} | {fmt(r['recovered_s'])} | "
              f"{r['max_abs_e_after']:.2e} | {r['invalid']} | {r['agree']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
