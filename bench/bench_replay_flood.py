"""A realtime secure fleet under a replay flood, against the same fleet without one
(docs/security.md "a compromised router"): the trust tests' rogue router member
(tests/rogue_member.py, attack "flood") captures genuine signed ASSIGN and CLOCK envelopes
and replays them at --rate puts/s for --flood-seconds through a realtime `cornet run
--secure` of Example 1; the fault-free run has the same rogue member, attacking nothing.

    PYTHONPATH=. python bench/bench_replay_flood.py [--rate 8000] [--flood-seconds 12] [--duration 16]

Prints, per run: the load average before and after, the flood's rate and puts, what the
fleet refused (by reason), exit status, and per agent the overruns and max |e| over the
tail. Each run stops its own processes (the harness of tests/test_trust.py).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_trust import run_with_rogue  # noqa: E402


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def one(attacks, duration: float, rate: float, flood_seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        before = load()
        run, rogue, out, logs = run_with_rogue(Path(d), attacks, duration=duration, timeout=duration + 120,
                                               extra=("--run-mode", "realtime"), flood_rate=rate,
                                               flood_seconds=flood_seconds)
        after = load()
        try:
            doc = json.loads(run.stdout)
        except ValueError:
            return {"exit": run.returncode, "error": run.stderr[-800:], "load": (before, after)}
    return {"exit": run.returncode, "load": (before, after), "rogue": rogue,
            "refused": doc["rejected_control"], "steps": doc["steps"], "died": doc["died"],
            "agents": {i: {"overruns": a["overruns"], "e_tail": a["max_abs_e_tail"]} for i, a in doc["agents"].items()}}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=8000.0, help="replays per second (default 8000)")
    p.add_argument("--flood-seconds", type=float, default=12.0, help="how long the flood lasts (default 12)")
    p.add_argument("--duration", type=float, default=16.0, help="the run's duration in s (default 16)")
    args = p.parse_args()
    for name, attacks in (("fault-free", []), ("replay flood", ["flood"])):
        r = one(attacks, args.duration, args.rate, args.flood_seconds)
        print(f"{name}: load {r['load'][0]} -> {r['load'][1]}, exit {r['exit']}")
        if "error" in r:
            print("  " + r["error"].replace("\n", "\n  "))
            continue
        ro = r["rogue"]
        if "flood_puts" in ro:
            print(f"  flood: {ro['flood_puts']} puts at {ro['flood_rate']:.0f}/s for {ro['flood_seconds']:.1f} s")
        print(f"  refused: {r['refused']['by_reason']} (by node {r['refused']['by_node']}); nodes lost: {r['died']}")
        for i, a in r["agents"].items():
            print(f"  agent {i}: overruns {a['overruns']} of {r['steps']} steps, max |e| tail {a['e_tail']:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
