"""The Rerun recorder: what goes in comes back out of the .rrd, complete, also after a signal.

Recordings are read back with rerun 0.41's chunk API (`rerun.chunk.RrdReader`, chunks as
pyarrow record batches); `rerun rrd verify` is the CLI installed next to the interpreter.
"""
from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rerun.chunk import RrdReader  # a required dependency (pyproject.toml): imported plainly

from agent.plant import tracking_error
from agent.rerun_log import AgentSideLogger
from coordinator.record.recorder import FleetRecorder
from zenoh_util import free_port  # noqa: F401 (also used by test_recorder_live)
from shared.bundle import AgentBundle, LeaderBundle

ROOT = Path(__file__).resolve().parents[1]
RERUN = Path(sys.executable).with_name("rerun")


def rerun_binary() -> Path:
    """The viewer/server binary itself (the `rerun` script is a Python wrapper that does not
    pass signals on to it)."""
    import rerun_cli
    return Path(rerun_cli.__file__).with_name("rerun")


def wait_for_port(port: int, timeout: float = 15.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listening on port {port} after {timeout} s")


def wait_for_rows(path: Path, entity: str, rows: int, timeout: float = 15.0) -> dict:
    """Read a file another process is still writing until `entity` has `rows` steps."""
    t_end = time.monotonic() + timeout
    got: dict = {}
    while time.monotonic() < t_end:
        if path.exists():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")     # no footer yet: "legacy format" warning
                try:
                    got = read_rrd(path)
                except Exception:                   # caught mid-write
                    got = {}
            if len(got.get(entity, ())) >= rows:
                return got
        time.sleep(0.2)
    return got


# --------------------------------------------------------------------------- helpers
def small_fleet(seed: int = 0):
    """Three agents with different n, q (one without an individual exosystem) and m = 2 for
    agent 3, random matrices: only the shapes matter to the recorder."""
    rng = np.random.default_rng(seed)
    n0, p2, r = 2, 1, 1
    C0 = np.array([[1.0, 0.0]])
    agents = {}
    for i, (n, q, m) in {1: (3, 1, 1), 2: (2, 0, 1), 3: (2, 1, 2)}.items():
        nz = nx = n + q + n0
        R = lambda *s: rng.normal(size=s)  # noqa: E731
        agents[i] = AgentBundle(
            agent_id=i, dt=0.01, delay=0, discretization="exact", own_ref="residual",
            Ad=R(n, n), Bd=R(n, m), Sd=R(q, q), Cs=R(1, n), Cw=R(1, q), Cd=R(p2, n), Ds=R(r, n),
            Dw=R(r, q), D0=-C0, x_init=np.zeros(n), w_init=np.zeros(q), degrees=np.array([1.0]),
            Phi=R(1, nz, nz), Gamma=R(1, nz, m), Gs=R(1, nz, 1), Gd=R(1, nz, p2), Ku=R(m, nz),
            Hd=R(p2, nz), W=R(nx, n + q + n0), E=R(nx, nz))
    leader = LeaderBundle(dt=0.01, A0d=np.eye(n0), C0=C0, x_init=np.array([1.0, 0.0]))
    sc = SimpleNamespace(name="small", dt=0.01, agent_ids=[1, 2, 3])
    return SimpleNamespace(scenario=sc, agents=agents, leader=leader, schedule=None)


def telemetry(fleet, steps: int, seed: int = 1):
    """Every sample of a lockstep run of `steps` steps, as (kind, args) in step order."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        out.append(("leader", (k, rng.normal(size=2))))
        for i, b in fleet.agents.items():
            out.append(("agent", (i, k, rng.normal(size=b.n), rng.normal(size=b.q), rng.normal(size=b.m),
                                  rng.normal(size=b.nz), rng.normal(size=b.p1), rng.normal(size=b.p2),
                                  rng.normal(size=b.p2))))
    return out


def read_rrd(path) -> dict[str, dict[int, list[list[float]]]]:
    """entity path -> step -> list of Scalars rows logged at that step (temporal data only)."""
    out: dict[str, dict[int, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        if chunk.is_static or "step" not in chunk.timeline_names:
            continue
        rb = chunk.to_record_batch()
        if "Scalars:scalars" not in rb.schema.names:
            continue
        for k, v in zip(rb.column("step").to_pylist(), rb.column("Scalars:scalars").to_pylist()):
            out[chunk.entity_path.lstrip("/")][k].append(v)
    return out


def verify(path) -> None:
    res = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, f"rerun rrd verify failed:\n{res.stdout}\n{res.stderr}"


# --------------------------------------------------------------------------- tests
def test_every_step_of_every_agent_comes_back_with_the_values_fed(tmp_path):
    fleet = small_fleet()
    steps = 400
    samples = telemetry(fleet, steps)
    order = np.random.default_rng(7).permutation(len(samples))   # any arrival order
    path = tmp_path / "run.rrd"
    rec = FleetRecorder(fleet, "test-run-1", rrd=str(path), batch_steps=64)
    for j in order:
        kind, args = samples[j]
        (rec.add_leader_sample if kind == "leader" else rec.add_agent_sample)(*args)
    rec.close()
    rec.close()   # idempotent
    verify(path)

    got = read_rrd(path)
    x0 = {args[0]: args[1] for kind, args in samples if kind == "leader"}
    ids = fleet.scenario.agent_ids
    for name in ("y", "yhat", "u", "e", "estimate_error", "estimate_error/components"):
        total = sum(len(got[f"agents/{i}/{name}"]) for i in ids)
        assert total == steps * len(ids), f"{name}: {total} steps recorded, expected {steps} x {len(ids)}"
    assert sorted(got["leader/y"]) == list(range(steps))
    for k, (row,) in got["leader/y"].items():
        assert row == list(fleet.leader.C0 @ x0[k])
    for kind, args in samples:
        if kind != "agent":
            continue
        i, k, x, w, u, z, _ys, yd, yhat = args
        b = fleet.agents[i]
        ent = {n: got[f"agents/{i}/{n}"][k] for n in ("y", "yhat", "u", "e", "estimate_error")}
        assert all(len(v) == 1 for v in ent.values()), f"agent {i} step {k} recorded more than once"
        # float64 goes through arrow untouched: exact equality
        assert ent["y"][0] == list(yd) and ent["yhat"][0] == list(yhat) and ent["u"][0] == list(u)
        # e and the estimate error are computed in batches (matrix products over many rows),
        # the reference per sample: the summation order differs, so allow a few ulps of the
        # O(10) magnitudes involved
        np.testing.assert_allclose(ent["e"][0], tracking_error(b, x, w, x0[k]), rtol=0, atol=1e-12)
        err = b.W @ np.concatenate([x, w, x0[k]]) - b.E @ z
        np.testing.assert_allclose(ent["estimate_error"][0], [np.linalg.norm(err)], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[f"agents/{i}/estimate_error/components"][k][0], err, rtol=0, atol=1e-12)


def test_recording_has_run_id_blueprint_timelines_topology_and_events(tmp_path):
    fleet = small_fleet()
    path = tmp_path / "run.rrd"
    with FleetRecorder(fleet, "test-run-2", rrd=str(path), batch_steps=10) as rec:
        rec.topology(0, "g1", [(0, 1, 1.0), (1, 2, 1.0), (2, 3, 0.5)])
        for kind, args in telemetry(fleet, 25):
            (rec.add_leader_sample if kind == "leader" else rec.add_agent_sample)(*args)
        rec.topology(20, "g1 - link 1->2 down", [(0, 1, 1.0), (2, 3, 0.5)])
        rec.event(21, "fault: link 1->2 down", "WARN")
    verify(path)
    rd = RrdReader(path)
    (store,) = rd.recordings()
    assert (store.application_id, store.recording_id) == ("cornet", "test-run-2")
    assert [b.application_id for b in rd.blueprints()] == ["cornet"]

    graphs, texts, timelines = {}, [], set()
    for chunk in rd.stream():
        rb = chunk.to_record_batch()
        timelines.update(chunk.timeline_names)
        if chunk.entity_path == "/agents/1/y" and not chunk.is_static:
            # sim_time = k dt exactly, in integer nanoseconds
            ks = np.array(rb.column("step").to_pylist())
            ns = rb.column("sim_time").cast("int64").to_numpy()
            assert np.array_equal(ns, ks * 10_000_000)
        if chunk.entity_path == "/topology":
            for k, e, t in zip(rb.column("step").to_pylist(), rb.column("GraphEdges:edges").to_pylist(),
                               rb.column("GraphEdges:graph_type").to_pylist()):
                graphs[k] = ({(d["first"], d["second"]) for d in e}, t)
        if chunk.entity_path == "/events":
            texts += list(zip(rb.column("step").to_pylist(), rb.column("TextLog:text").to_pylist(),
                              rb.column("TextLog:level").to_pylist()))
    assert timelines == {"step", "sim_time"}            # no log_time / log_tick
    directed = 2   # rerun.components.GraphType.Directed
    assert graphs == {0: ({("0", "1"), ("1", "2"), ("2", "3")}, [directed]),
                      20: ({("0", "1"), ("2", "3")}, [directed])}
    assert (21, ["k=21: fault: link 1->2 down"], ["WARN"]) in texts
    assert any(k == 20 and "link 1->2 down" in t[0] for k, t, _ in texts)


def test_pending_samples_are_bounded_and_joined_with_the_leader_model_where_its_telemetry_is_missing(tmp_path):
    """Without leader samples (the leader down) the agent samples wait for at most
    max_pending_steps per agent; then, and at close, the leader's ground truth comes from its
    model and x0(0) (shared.exosystem), so e is recorded for every step of every agent."""
    fleet = small_fleet()
    path = tmp_path / "run.rrd"
    rec = FleetRecorder(fleet, "test-run-3", rrd=str(path), batch_steps=50, max_pending_steps=100)
    samples = [args for kind, args in telemetry(fleet, 300) if kind == "agent"]
    for args in samples:
        rec.add_agent_sample(*args)
        assert all(len(a.late_k) <= 100 for a in rec._agents.values())
    rec.close()
    assert rec.dropped == 0 and rec.leader_computed == 300
    verify(path)
    got = read_rrd(path)
    assert len(got["agents/1/y"]) == 300 and len(got["agents/1/e"]) == 300
    assert sorted(got["leader/y"]) == list(range(300))
    x0 = fleet.leader.x_init         # A0d = I in small_fleet: x0[k] = x0(0) for every k
    for i, k, x, w, _u, _z, _ys, _yd, _yh in samples[::37]:
        # batched products vs. one sample: a few ulps of O(10) values
        np.testing.assert_allclose(got[f"agents/{i}/e"][k][0], tracking_error(fleet.agents[i], x, w, x0),
                                   rtol=0, atol=1e-12)


def test_file_and_live_viewer_at_once_get_the_same_data(tmp_path):
    """--rrd and --connect together: a headless rerun server (`rerun --save`) stands in for
    the live viewer; it and the file each hold every step of every agent."""
    fleet = small_fleet()
    port = free_port()
    viewer_file = tmp_path / "viewer.rrd"
    viewer = subprocess.Popen([str(rerun_binary()), "--port", str(port), "--save", str(viewer_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        path = tmp_path / "run.rrd"
        with FleetRecorder(fleet, "test-both", rrd=str(path), connect=f"rerun+http://127.0.0.1:{port}/proxy",
                           batch_steps=64) as rec:
            for kind, args in telemetry(fleet, 200):
                (rec.add_leader_sample if kind == "leader" else rec.add_agent_sample)(*args)
        verify(path)
        live = wait_for_rows(viewer_file, "agents/3/e", 200)
    finally:
        viewer.terminate()
        viewer.wait(timeout=10)
    local = read_rrd(path)
    for i in (1, 2, 3):
        assert sorted(local[f"agents/{i}/e"]) == sorted(live[f"agents/{i}/e"]) == list(range(200))
        assert local[f"agents/{i}/u"] == live[f"agents/{i}/u"]


def test_served_recording_reaches_a_viewer_that_connects_later(tmp_path):
    fleet = small_fleet()
    port = free_port()
    rec = FleetRecorder(fleet, "test-serve", serve=True, serve_port=port, batch_steps=64)
    try:
        assert rec.serve_url.endswith(f":{port}/proxy")
        for kind, args in telemetry(fleet, 150):
            (rec.add_leader_sample if kind == "leader" else rec.add_agent_sample)(*args)
        rec.flush()
        # the viewer (headless, saving what it receives) connects after the data were logged
        out = tmp_path / "late-viewer.rrd"
        viewer = subprocess.Popen([str(rerun_binary()), "--port", str(free_port()), "--connect",
                                   f"rerun+http://127.0.0.1:{port}/proxy", "--save", str(out)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            got = wait_for_rows(out, "agents/3/e", 150)
        finally:
            viewer.terminate()
            viewer.wait(timeout=10)
    finally:
        rec.close()
    assert all(sorted(got[f"agents/{i}/e"]) == list(range(150)) for i in (1, 2, 3))


def test_agent_side_logger_writes_into_the_same_recording(tmp_path):
    path = tmp_path / "agent-2.rrd"
    log = AgentSideLogger(2, "test-run-4", str(path), dt=0.01, batch_steps=16)
    for k in range(40):
        log.scalar(k, "r", [0.1 * k])
        log.scalar(k, "degree", 2.0)
    log.text(39, "bye", "INFO")
    log.close()
    verify(path)
    (store,) = RrdReader(path).recordings()
    assert (store.application_id, store.recording_id) == ("cornet", "test-run-4")
    got = read_rrd(path)
    assert sorted(got["agents/2/agent/r"]) == list(range(40))
    assert got["agents/2/agent/r"][7] == [[0.7000000000000001]]


def test_recorder_module_imports_rerun_only_when_recording():
    code = "import sys, coordinator.record.recorder, coordinator.record.harness; assert 'rerun' not in sys.modules, 'rerun imported'"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_rrd_is_complete_after_signal_midway(tmp_path, sig):
    path = tmp_path / "stopped.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "coordinator.record.harness", "--steps", "1000000", "--rate", "2000",
         "--batch-steps", "100", "--rrd", str(path)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().startswith("recording ")
        # a few batches written (the file past ~400 steps' worth), the run far from its end:
        # waited for by state, not by a fixed sleep (a loaded machine records slower)
        deadline = time.monotonic() + 30.0
        while (not path.exists() or path.stat().st_size < 400_000) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert path.exists() and path.stat().st_size >= 400_000, "the recorder wrote too little in 30 s"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill() if proc.poll() is None else None
    assert proc.returncode == 130, err
    verify(path)
    got = read_rrd(path)
    # every step up to the interruption is there, for the leader and each agent; the step
    # being fed when the signal came may lack the agents after the interrupted one
    last = max(got["leader/y"])
    assert last > 200, f"only {last} steps recorded before the signal"
    assert sorted(got["leader/y"]) == list(range(last + 1))
    for i in (1, 2, 3):
        ks = sorted(got[f"agents/{i}/y"])
        assert ks == list(range(len(ks))) and len(ks) >= last, (i, len(ks), last)


def test_paper_example_1_recording_equals_the_simulation(tmp_path):
    """A recording of Example 1 fed step by step holds what the reference simulator
    computes: y_d and u bit for bit, e (computed by the recorder) to rounding."""
    from shared import design
    from coordinator.record.record_sim import feed_simulation
    from coordinator.analysis.simulate import simulate
    from shared.scenario import load_scenario

    fleet = design.design_fleet(load_scenario(ROOT / "scenarios" / "paper-example-1.toml"))
    path = tmp_path / "ex1.rrd"
    steps = 700                                           # 7 s: crosses the g1 -> g2 switch at 6 s
    ref = simulate(fleet, steps=steps)
    with FleetRecorder(fleet, "test-ex1", rrd=str(path), batch_steps=200) as rec:
        feed_simulation(fleet, ref, rec)
    verify(path)
    got = read_rrd(path)
    for i in fleet.scenario.agent_ids:
        assert sorted(got[f"agents/{i}/e"]) == list(range(steps))
        y = np.array([got[f"agents/{i}/y"][k][0] for k in range(steps)])
        u = np.array([got[f"agents/{i}/u"][k][0] for k in range(steps)])
        e = np.array([got[f"agents/{i}/e"][k][0] for k in range(steps)])
        assert np.array_equal(y, ref.y_d[i]) and np.array_equal(u, ref.u[i])
        # batch products vs per-step products: a few ulps of |e| <= ~25
        np.testing.assert_allclose(e, ref.e[i], rtol=0, atol=1e-12)
    assert sorted(got["leader/y"]) == list(range(steps))
