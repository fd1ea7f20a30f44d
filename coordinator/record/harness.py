"""``python -m coordinator.record.harness``: record a synthetic fleet or a scenario run in
one process (what the SIGINT/SIGTERM test stops midway, and bench/bench_recorder.py)."""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from coordinator.record.options import add_arguments
from coordinator.record.recorder import FleetRecorder, recorder_from_args
from coordinator.signals import stop_on_signals
from shared.errors import ScenarioError


def synthetic_fleet(n_agents: int = 3, dt: float = 0.01, seed: int = 0):
    """A shape-correct fleet of random matrices (no design): for the harness and the bench.
    Agent i has n = 2 + i % 2 states, q = 1, m = 1, p2 = 1, nz = n + q + n0; n0 = 2."""
    from types import SimpleNamespace

    from shared.bundle import AgentBundle, LeaderBundle

    rng = np.random.default_rng(seed)
    n0, p2 = 2, 1
    C0 = np.array([[1.0, 0.0]])
    agents = {}
    for i in range(1, n_agents + 1):
        n, q, m = 2 + i % 2, 1, 1
        nz, nx = n + q + n0, n + q + n0
        agents[i] = AgentBundle(
            agent_id=i, dt=dt, delay=0, discretization="exact", own_ref="residual",
            Ad=np.eye(n), Bd=rng.normal(size=(n, m)), Sd=np.eye(q), Cs=rng.normal(size=(1, n)),
            Cw=rng.normal(size=(1, q)), Cd=rng.normal(size=(p2, n)), Ds=rng.normal(size=(p2, n)),
            Dw=rng.normal(size=(p2, q)), D0=-C0, x_init=np.zeros(n), w_init=np.zeros(q),
            degrees=np.array([1.0]), Phi=np.eye(nz)[None], Gamma=np.zeros((1, nz, m)),
            Gs=np.zeros((1, nz, 1)), Gd=np.zeros((1, nz, p2)), Ku=rng.normal(size=(m, nz)),
            Hd=rng.normal(size=(p2, nz)), W=rng.normal(size=(nx, n + q + n0)), E=rng.normal(size=(nx, nz)))
    leader = LeaderBundle(dt=dt, A0d=np.eye(n0), C0=C0, x_init=np.array([1.0, 0.0]))
    sc = SimpleNamespace(name="synthetic", dt=dt, agent_ids=list(agents))
    return SimpleNamespace(scenario=sc, agents=agents, leader=leader, schedule=None)


def _feed_synthetic(rec: FleetRecorder, fleet, steps: int, rate: float, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    for k in range(steps):
        rec.add_leader_sample(k, np.array([np.cos(k * fleet.scenario.dt), -np.sin(k * fleet.scenario.dt)]))
        for i, b in fleet.agents.items():
            rec.add_agent_sample(i, k, rng.normal(size=b.n), rng.normal(size=b.q), rng.normal(size=b.m),
                                 rng.normal(size=b.nz), rng.normal(size=b.p1), rng.normal(size=b.p2),
                                 rng.normal(size=b.p2))
        if k == steps // 2:
            rec.event(k, "half way", "INFO")
        if rate:
            time.sleep(1.0 / rate)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m coordinator.record.harness",
                                description="Record a synthetic fleet or a scenario run to Rerun (test harness).")
    p.add_argument("--scenario", metavar="FILE", help="design this scenario and run it in lockstep "
                   "(default: random telemetry of a synthetic 3-agent fleet)")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--rate", type=float, default=0.0, help="steps per second (default: as fast as possible)")
    add_arguments(p)
    args = p.parse_args(argv)
    if args.scenario:
        from shared.design import design_fleet
        from shared.scenario import load_scenario
        fleet = design_fleet(load_scenario(args.scenario))
    else:
        fleet = synthetic_fleet()
    with stop_on_signals():
        rec = recorder_from_args(fleet, args)
        if rec is None:
            raise ScenarioError("give at least one of --rrd FILE, --rerun-connect URL, --rerun-serve")
        try:
            print(f"recording {rec.run_id}", flush=True)
            if args.scenario:
                from coordinator.record.record_sim import feed_simulation
                from coordinator.analysis.simulate import simulate
                feed_simulation(fleet, simulate(fleet, steps=args.steps), rec, args.rate)
            else:
                _feed_synthetic(rec, fleet, args.steps, args.rate)
        except KeyboardInterrupt as exc:
            print(f"interrupted ({exc}); completing the recording", file=sys.stderr, flush=True)
            return 130
        finally:
            rec.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
