"""Realtime `cornet run`: a wall-clock fixed-step fleet converges and reports its
overruns, stale and late edges, and every step it executes with all neighbour values of
exactly that step is the lockstep computation.

That last property is checked step by step on every run, not only on runs without a single
overrun (which a loaded machine rarely gives). Each telemetry row carries the agent's own
`exact` flag (shared/wire.py agent_row_widths): its z was reached by the advance of the step
before with the value of exactly that step from every neighbour of the assignment. Each flagged
step k + 1 whose inputs are all in the telemetry (the agent's x, w, z at k and its
in-neighbours' at k, the leader's x0) is replayed with `AgentStep` from the recorded state and
the neighbours' residuals of step k, and must give the recorded z[k+1] bit for bit: every one,
no allowance. The unflagged steps are the anomalies the agent counted (stale: an absent edge;
late: an older value used; overrun: a skipped period, recorded with the model's prediction,
docs/faults.md): an agent flags no more steps than it counted anomalies.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.plant import LeaderStep, SimulatedPlant
from agent.step import AgentStep
from shared.design import design_fleet
from shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = "scenarios/paper-example-1.toml"


def _run(tmp_path, *extra, timeout=120):
    npz = tmp_path / "rt.npz"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCEN, "--run-mode", "realtime", "--json",
                        "--save", str(npz), *extra], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), np.load(npz)


def replay_steps(fd, got) -> dict[int, tuple[int, int, list[int]]]:
    """Per agent: (steps replayed, of them flagged exact, the flagged steps k + 1 whose
    recorded z[k+1] differs from the lockstep advance of the recorded state at k with the
    neighbours' values of step k)."""
    ids = fd.scenario.agent_ids
    K = got["x0"].shape[0]
    have = {i: ~np.isnan(got[f"z_{i}"]).any(axis=1) & ~np.isnan(got[f"x_{i}"]).any(axis=1) for i in ids}
    have[0] = ~np.isnan(got["x0"]).any(axis=1)
    flagged = {i: got[f"exact_{i}"] for i in ids}
    steps = {i: AgentStep(fd.agents[i]) for i in ids}
    plants = {i: SimulatedPlant(fd.agents[i]) for i in ids}
    leader = LeaderStep(fd.leader)
    ys = {i: np.zeros(fd.agents[i].p1) for i in ids}
    yd = {i: np.zeros(fd.agents[i].p2) for i in ids}
    out = {i: [0, 0, []] for i in ids}
    for k in range(K - 1):
        r = {}
        for i in ids:                  # what each agent measured and published at step k
            if have[i][k]:
                pl, st = plants[i], steps[i]
                pl.x[:] = got[f"x_{i}"][k]
                pl.w[:] = got[f"w_{i}"][k]
                pl.measure(ys[i], yd[i])
                st.z[:] = got[f"z_{i}"][k]
                st.observe(k, ys[i], yd[i])
                r[i] = st.r.copy()
        if have[0][k]:
            leader.x0[:] = got["x0"][k]
            r[0] = leader.output().copy()
        g = fd.schedule.graph_at(k)
        for i in ids:
            nb = fd.schedule.neighbours_in_graph(g, i)
            if not (have[i][k] and have[i][k + 1]) or any(j not in r for j, _ in nb):
                continue
            st = steps[i]
            st.advance(len(nb), np.array([a for _, a in nb], float),
                       np.array([r[j] for j, _ in nb]).reshape(len(nb), -1))
            out[i][0] += 1
            if flagged[i][k + 1]:
                out[i][1] += 1
                if not np.array_equal(st.z, got[f"z_{i}"][k + 1]):
                    out[i][2].append(k + 1)
    return {i: tuple(v) for i, v in out.items()}


def _assert_lockstep_wherever_on_time(doc, got, **over):
    """Every step an agent flagged exact is the lockstep computation, bit for bit."""
    fd = design_fleet(load_scenario(ROOT / SCEN).with_overrides(**over))
    K = doc["steps"]
    res = replay_steps(fd, got)
    for aid, a in doc["agents"].items():
        checked, exact, wrong = res[int(aid)]
        assert wrong == [], (aid, f"{len(wrong)} of {exact} steps flagged exact differ from the lockstep "
                                  f"computation, first {wrong[:5]}", a)
        # an overrun period is recorded too (the plant lived through it, u held), with the
        # observer's model prediction instead of an advance: one more anomaly each
        assert checked - exact <= a["stale"] + a["late"] + a["overruns"] + a["plant_lost"], (aid, checked, exact, a)
        print(f"agent {aid}: {checked} of {K} steps replayable, {exact} flagged exact and equal to the lockstep "
              f"computation; anomalies counted: stale {a['stale']}, late {a['late']}, overruns {a['overruns']}")
        yield aid, checked, exact, K


@pytest.mark.slow
def test_realtime_run_at_100_hz_converges_and_its_on_time_steps_are_the_lockstep_computation(tmp_path):
    doc, got = _run(tmp_path, "--duration", "15")
    K = doc["steps"]
    assert K == 1500
    for aid, checked, exact, _ in _assert_lockstep_wherever_on_time(doc, got, duration=15.0):
        # measured: 1,456-1,462 of 1,500 steps replayable, all but 16-27 exact (load ~11);
        # 1,152 replayable, 1,037 exact with this suite running beside the others. A quarter
        # exact keeps the check substantial on a busier machine still
        assert exact >= 0.25 * K, (aid, checked, exact)
    for aid, a in doc["agents"].items():
        # 98 % of the periods executed at load ~11 (24 overruns in 1,500); 75 % leaves room
        # for a far busier machine, while a loop that fell behind for good would lose most
        assert a["steps"] >= 0.75 * K, a
        e = got[f"e_{aid}"]
        peak = np.nanmax(np.abs(e))
        # the simulation decays |e| by more than 10x in 15 s on this example (tail 0.07 / 0.32 / 0.30
        # from peaks 2.5 / 22 / 4.8)
        assert a["max_abs_e_tail"] <= 0.1 * peak, (aid, a["max_abs_e_tail"], peak)


def test_realtime_at_1_khz_counts_its_anomalies_and_every_other_step_is_the_lockstep_computation(tmp_path):
    doc, got = _run(tmp_path, "--duration", "2", "--dt", "0.001")
    K = doc["steps"]
    assert K == 2000
    for a in doc["agents"].values():
        for key in ("overruns", "stale", "invalid", "received"):
            assert isinstance(a[key], int) and a[key] >= 0
        # every period executed or counted as an overrun, but for those before an agent's
        # loop starts and after the stop: 86 % measured at load ~130, 0.75 leaves a margin
        assert a["received"] > 0 and a["steps"] + a["overruns"] >= 0.75 * doc["steps"], a
    for aid, checked, exact, _ in _assert_lockstep_wherever_on_time(doc, got, duration=2.0, dt=0.001):
        # measured at load ~11: 532-893 of 2,000 steps exactly the lockstep computation, 71
        # under a CI rehearsal at load ~30. Every flagged step is asserted exact above; this
        # floor only keeps that check from being vacuous on a machine too busy to run any
        # period on time: 1 % of the steps
        assert exact >= 0.01 * K, (aid, checked, exact)
