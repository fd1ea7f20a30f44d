"""Plant options and the plant boundary, without processes: parsing and its errors, the one
definition of noise / saturation / disturbance / mismatch, the adapter loader, the wire
messages of the plant process, and the MuJoCo adapter against the linear model."""
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent.adapters import AdapterOptions, SimPlant, open_plant
from agent.plant import PlantEffects, SimulatedPlant
from scenario_util import ROOT, SCEN, example_doc, modified, write
from shared import wire
from shared.design import design_fleet
from shared.errors import ScenarioError
from shared.plant_options import PlantOptions, parse_plant, perturbed
from shared.scenario import parse_scenario
from coordinator.analysis.simulate import simulate


def _short(doc, seconds=5.0):
    doc["time"]["duration"] = seconds
    return doc


def _sim(doc, steps=None):
    return simulate(design_fleet(parse_scenario(doc)), steps=steps)


# --------------------------------------------------------------------------- parsing
def test_fleet_plant_table_is_overridden_per_agent_key_by_key():
    def f(d):
        d["plant"] = {"noise_std": 1e-3, "seed": 7, "u_max": 5.0}
        d["agent"][1]["plant"] = {"noise_std": 0.0, "u_max": [2.0]}
    sc = parse_scenario(modified(1, f))
    a1, a2 = sc.agents[0].plant, sc.agents[1].plant
    assert (a1.noise_std, a1.seed, a1.u_max) == (1e-3, 7, 5.0)
    assert (a2.noise_std, a2.seed, a2.u_max) == (0.0, 7, (2.0,))


@pytest.mark.parametrize("table,needle", [
    ({"noise_std": -0.1}, "noise_std = -0.1 must not be negative"),
    ({"noise_std": "big"}, "noise_std = 'big' must be a finite number"),
    ({"seed": 1.5}, "seed = 1.5 must be a non-negative integer"),
    ({"u_max": [1.0, 2.0]}, "u_max has 2 entries, but the agent has 1 input(s)"),
    ({"u_max": 0}, "u_max = 0 must be positive"),
    ({"mismatch": 1.0}, "mismatch = 1 must be below 1"),
    ({"input_disturbance": [1, 2]}, "input_disturbance has 2 entries"),
    ({"noise": 0.1}, "unknown key(s) ['noise']"),
    ({"adapter": "nonsense"}, "adapter = 'nonsense'"),
    ({"integrator": "leapfrog"}, "integrator = 'leapfrog'"),
    ({"adapter": "mujoco:missing.xml"}, "MJCF model file not found"),
])
def test_bad_plant_values_name_the_agent_and_the_key(table, needle):
    def f(d): d["agent"][2]["plant"] = table
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(modified(1, f), source=str(SCEN / "x.toml"))
    assert needle in str(ei.value) and "agent 3" in str(ei.value), str(ei.value)


def test_bad_plant_value_exits_2_with_one_message(tmp_path):
    def f(d): d["plant"] = {"noise_std": -1}
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "simulate", str(write(tmp_path, modified(1, f)))],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert "[plant]: noise_std = -1 must not be negative" in p.stderr


# --------------------------------------------------------------------------- effects
def test_same_seed_same_noise_other_seed_other_noise():
    def noisy(seed):
        def f(d):
            _short(d, 2.0)
            d["plant"] = {"noise_std": 1e-2, "seed": seed}
        return _sim(modified(1, f))
    a, b, c = noisy(3), noisy(3), noisy(4)
    for i in a.ids:
        assert np.array_equal(a.y_s[i], b.y_s[i]) and np.array_equal(a.e[i], b.e[i])
        # different seeds: the noise differs by about its std everywhere (1e-2), far above rounding
        assert np.max(np.abs(a.y_s[i] - c.y_s[i])) > 1e-3


def test_zero_options_leave_the_nominal_run_bit_for_bit():
    nominal = _sim(_short(example_doc(1)))
    def f(d):
        _short(d)
        d["plant"] = {"noise_std": 0.0, "seed": 99, "mismatch": 0.0}
    same = _sim(modified(1, f))
    for i in nominal.ids:
        assert np.array_equal(nominal.e[i], same.e[i])


def test_measurement_noise_has_the_stated_std():
    fd = design_fleet(parse_scenario(modified(1, lambda d: d.update(plant={"noise_std": 0.5, "seed": 1}))))
    pl = SimulatedPlant(fd.agents[3])
    ys, yd, ys0, yd0 = np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1)
    x = pl.x.copy()
    import dataclasses
    nominal = SimulatedPlant(dataclasses.replace(fd.agents[3], noise_std=0.0))
    nominal.measure(ys0, yd0)
    dev = []
    for _ in range(4000):
        pl.x[:] = x
        pl.measure(ys, yd)
        dev.append(ys[0] - ys0[0])
    # 4000 samples of N(0, 0.25): the sample std is within 5 % of 0.5 with overwhelming probability
    assert abs(np.std(dev) - 0.5) < 0.025 and abs(np.mean(dev)) < 0.03


@given(st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=2),
       st.lists(st.floats(0.01, 10), min_size=2, max_size=2),
       st.lists(st.floats(-1, 1), min_size=2, max_size=2))
@settings(max_examples=60, deadline=None)
def test_applied_input_is_the_saturated_u_plus_the_disturbance(u, umax, d):
    b = _bundle_m2(u_max=np.array(umax), u_dist=np.array(d))
    eff = PlantEffects(b)
    ua = eff.applied(np.array(u))
    assert np.allclose(ua, np.clip(u, -np.array(umax), umax) + np.array(d), rtol=0, atol=1e-12)
    assert np.all(np.abs(ua - d) <= np.array(umax) + 1e-12)


def _bundle_m2(**kw):
    from shared.bundle import AgentBundle
    z = np.zeros
    return AgentBundle(agent_id=1, dt=0.1, delay=0, discretization="exact", own_ref="residual",
                       Ad=np.eye(2), Bd=np.eye(2), Sd=z((0, 0)), Cs=np.eye(2), Cw=z((2, 0)), Cd=np.eye(2),
                       Ds=np.eye(2), Dw=z((2, 0)), D0=np.eye(2), x_init=z(2), w_init=z(0), degrees=np.array([0.0]),
                       Phi=np.eye(2)[None], Gamma=np.eye(2)[None], Gs=np.eye(2)[None], Gd=np.eye(2)[None],
                       Ku=np.eye(2), Hd=np.eye(2), W=np.eye(2), E=np.eye(2), **kw)


def test_saturation_bounds_the_applied_input_and_is_counted():
    def f(d):
        _short(d, 3.0)
        d["plant"] = {"u_max": 0.2}
    fd = design_fleet(parse_scenario(modified(1, f)))
    res = simulate(fd)
    free = _sim(_short(example_doc(1), 3.0))
    # the controller's u is unsaturated (it does not know the bound); the plant's is clipped:
    # where the free run exceeds 0.2 the bound binds, so the trajectories differ
    assert max(np.max(np.abs(free.u[i])) for i in free.ids) > 0.2
    assert max(np.max(np.abs(res.x[i] - free.x[i])) for i in res.ids) > 1e-3


def test_mismatch_is_elementwise_relative_seeded_and_keeps_zeros():
    A = np.array([[0.0, 3.0, 0.0], [0.0, 0.0, 2.0], [0.0, -1.0, 0.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    o = PlantOptions(mismatch=0.1, seed=5)
    A1, B1 = perturbed(A, B, o, agent_id=2)
    A2, B2 = perturbed(A, B, o, agent_id=2)
    A3, _ = perturbed(A, B, o, agent_id=3)
    assert np.array_equal(A1, A2) and np.array_equal(B1, B2)          # seeded
    assert not np.array_equal(A1, A3)                                  # per agent
    assert np.all((A1 == 0) == (A == 0)) and np.all(np.abs(A1 - A) <= 0.1 * np.abs(A) + 0.0)
    assert np.max(np.abs(A1 - A)) > 0.0


def test_mismatch_changes_only_the_plant_not_the_design():
    def f(d):
        _short(d, 1.0)
        d["plant"] = {"mismatch": 0.05, "seed": 1}
    fdm = design_fleet(parse_scenario(modified(1, f)))
    fd = design_fleet(parse_scenario(_short(example_doc(1), 1.0)))
    for i in fd.agents:
        assert np.array_equal(fd.agents[i].Phi, fdm.agents[i].Phi)       # the controller: the model's
        assert not np.array_equal(fdm.agents[i].plant_Ad, fd.agents[i].Ad)


# --------------------------------------------------------------------------- adapters
class CountingPlant(SimPlant):
    """A user's adapter for the tests: the exact plant, counting the protocol calls."""

    def __init__(self, bundle, options):
        super().__init__(bundle, options)
        self.calls = {"measure": 0, "actuate": 0}

    def measure(self, k, y_s, y_d):
        self.calls["measure"] += 1
        return super().measure(k, y_s, y_d)

    def actuate(self, k, u):
        self.calls["actuate"] += 1
        super().actuate(k, u)


def make_counting(bundle, options):
    return CountingPlant(bundle, options)


def not_an_adapter(bundle, options):
    return object()


def test_module_factory_loads_a_user_adapter():
    fd = design_fleet(parse_scenario(_short(example_doc(1), 0.1)))
    pl = open_plant("test_plants:make_counting", fd.agents[1], AdapterOptions())
    assert isinstance(pl, CountingPlant) and pl.calls == {"measure": 0, "actuate": 0}


@pytest.mark.parametrize("spec,needle", [
    ("no_such_module_xyz:make", "cannot import module 'no_such_module_xyz'"),
    ("test_plants:missing_factory", "has no 'missing_factory'"),
    ("test_plants:not_an_adapter", "without ['measure', 'actuate', 'truth', 'close']"),
    ("test_plants:", "expected sim, zenoh, mujoco:FILE.xml or MODULE:FACTORY"),
])
def test_bad_adapter_specs_are_one_clear_error(spec, needle):
    fd = design_fleet(parse_scenario(_short(example_doc(1), 0.1)))
    with pytest.raises(ScenarioError) as ei:
        open_plant(spec, fd.agents[1], AdapterOptions())
    assert needle in str(ei.value)


def test_simulator_runs_a_scenario_adapter_identically_to_sim():
    def f(d):
        _short(d, 1.0)
        d["agent"][0]["plant"] = {"adapter": "test_plants:make_counting"}
    res, ref = _sim(modified(1, f)), _sim(_short(example_doc(1), 1.0))
    for i in res.ids:
        assert np.array_equal(res.e[i], ref.e[i])


# --------------------------------------------------------------------------- wire
P1, P2, N = 2, 1, 3


@given(st.binary(max_size=120))
@settings(max_examples=200, deadline=None)
def test_plant_messages_fuzzed_decode_only_raises_invalid(data):
    ys, yd, tr, u = np.zeros(P1), np.zeros(P2), np.zeros(N), np.zeros(1)
    for fn in (lambda: wire.decode_plant_meas(data, 4, P1, P2, N, ys, yd, tr),
               lambda: wire.decode_plant_cmd(data, 4, 1, u)):
        try:
            fn()
        except wire.Invalid as exc:
            assert exc.reason in wire.REASONS


def test_plant_messages_round_trip_and_reject_what_does_not_fit():
    ys, yd, tr = np.array([1.0, 2.0]), np.array([3.0]), np.array([4.0, 5.0, 6.0])
    o_ys, o_yd, o_tr, u = np.zeros(P1), np.zeros(P2), np.zeros(N), np.zeros(1)
    assert wire.decode_plant_meas(wire.encode_plant_meas(4, 7, ys, yd, tr), 4, P1, P2, N, o_ys, o_yd, o_tr) == (7, True)
    assert np.array_equal(o_ys, ys) and np.array_equal(o_tr, tr)
    assert wire.decode_plant_meas(wire.encode_plant_meas(4, 8, ys, yd, None), 4, P1, P2, N, o_ys, o_yd, o_tr) == (8, False)
    assert wire.decode_plant_cmd(wire.encode_plant_cmd(4, 9, np.array([0.5])), 4, 1, u) == 9 and u[0] == 0.5
    assert wire.decode_plant_cmd(wire.encode_plant_cmd(4, -1, None), 4, 1, u) == -1
    bad = [(lambda: wire.decode_plant_meas(wire.encode_plant_meas(5, 7, ys, yd, tr), 4, P1, P2, N, o_ys, o_yd, o_tr), "sender"),
           (lambda: wire.decode_plant_meas(wire.encode_plant_meas(4, 7, ys[:1], yd, tr), 4, P1, P2, N, o_ys, o_yd, o_tr), "dims"),
           (lambda: wire.decode_plant_meas(wire.encode_plant_meas(4, 7, ys, np.array([np.nan]), tr), 4, P1, P2, N,
                                           o_ys, o_yd, o_tr), "nonfinite"),
           (lambda: wire.decode_plant_cmd(wire.encode_plant_cmd(4, 3, np.array([1.0, 2.0])), 4, 1, u), "dims"),
           (lambda: wire.decode_plant_cmd(wire.encode_plant_cmd(4, -1, np.array([1.0])), 4, 1, u), "dims")]
    for fn, reason in bad:
        with pytest.raises(wire.Invalid) as ei:
            fn()
        assert ei.value.reason == reason
    # a rejected measurement writes nothing
    assert np.array_equal(o_ys, ys)


# --------------------------------------------------------------------------- MuJoCo
def test_mujoco_sliders_regulate_with_rk4_and_not_exactly_with_euler():
    import mujoco  # noqa: F401  (the test extra installs it: a missing MuJoCo fails, not skips)
    from shared.scenario import load_scenario
    sc = load_scenario(SCEN / "mujoco-sliders.toml")
    res = simulate(design_fleet(sc))
    final = max(float(np.max(np.abs(res.e[i][-1]))) for i in res.ids)
    # RK4 at 1 ms is the model's exact ZOH to ~1e-12 per step: the issue asks final |e| <= 1e-6
    assert final <= 1e-6, final
    import dataclasses
    euler = dataclasses.replace(sc, agents=tuple(dataclasses.replace(a, plant=dataclasses.replace(a.plant, integrator="Euler"))
                                               for a in sc.agents))
    res_e = simulate(design_fleet(euler), steps=3500)
    tail_e = max(float(np.max(np.abs(res_e.e[i][-500:]))) for i in res_e.ids)
    # Euler's O(h) error per engine step is a model mismatch: measured ~1.6e-4, far above RK4
    assert 1e-5 < tail_e < 1e-2, tail_e


def test_mujoco_model_that_does_not_fit_the_agent_is_refused(tmp_path):
    import mujoco  # noqa: F401  (the test extra installs it: a missing MuJoCo fails, not skips)
    xml = (SCEN / "mujoco" / "slider-1.xml").read_text().replace('<jointvel name="velocity" joint="slide"/>', "")
    (tmp_path / "one-sensor.xml").write_text(xml)
    from shared.scenario import load_scenario
    sc = load_scenario(SCEN / "mujoco-sliders.toml")
    fd = design_fleet(sc)
    with pytest.raises(ScenarioError) as ei:
        open_plant(f"mujoco:{tmp_path / 'one-sensor.xml'}", fd.agents[1], AdapterOptions())
    assert "the sensors give 1 value(s); the adapter needs n = 2" in str(ei.value)


def test_mujoco_bodies_are_posed_in_the_recording_from_the_plant_state(tmp_path):
    import mujoco  # noqa: F401  (the test extra installs it: a missing MuJoCo fails, not skips)
    from rerun.chunk import RrdReader
    from coordinator.record.recorder import FleetRecorder
    from coordinator.record.record_sim import record_simulation
    from shared.scenario import load_scenario
    sc = load_scenario(SCEN / "mujoco-sliders.toml").with_overrides(duration=1.0)
    fd = design_fleet(sc)
    res = simulate(fd)
    path = tmp_path / "sliders.rrd"
    record_simulation(fd, res, FleetRecorder(fd, "sliders-test", rrd=str(path), batch_steps=40))
    poses, boxes = {}, set()
    for ch in RrdReader(path).stream():
        rb = ch.to_record_batch()
        if ch.entity_path.endswith("/slider") and "Transform3D:translation" in rb.schema.names:
            for k, t in zip(rb.column("step").to_pylist(), rb.column("Transform3D:translation").to_pylist()):
                poses[(ch.entity_path, k)] = np.ravel(np.asarray(t, dtype=float))
        if "Boxes3D:half_sizes" in rb.schema.names:
            boxes.add(ch.entity_path)
    assert boxes == {f"/bodies/agent_{i}/slider/geom_0" for i in (1, 2, 3)}
    # the body's x coordinate is its slide joint's qpos (= x_1 of the agent's state); the lane
    # offset in y is the MJCF's body pos. Translations are float32 in Rerun: 1e-6 relative.
    for i, lane in ((1, 0.0), (2, 0.6), (3, 1.2)):
        for k in (0, 50, 99):
            t = poses[(f"/bodies/agent_{i}/slider", k)]
            assert abs(t[0] - res.x[i][k][0]) < 1e-6 and abs(t[1] - lane) < 1e-6


def test_agent_and_plant_processes_import_no_scipy_rerun_matplotlib_or_mujoco():
    code = ("import sys, agent.process, agent.plant_process, agent.plant_client, agent.adapters, agent.mujoco_plant; "
            "bad = [m for m in ('scipy', 'rerun', 'matplotlib', 'mujoco') if m in sys.modules]; "
            "print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


# --------------------------------------------------------------------------- protocol rules
def test_lockstep_plant_rule_applies_repeats_and_catches_up():
    from agent.plant_process import AHEAD, APPLY, OLD, REPEAT, REQUEST, lockstep_action
    assert [lockstep_action(kc, 5) for kc in (-1, 5, 4, 3, 0, 6, 9)] == [REQUEST, APPLY, REPEAT, OLD, OLD, AHEAD, AHEAD]
    assert lockstep_action(-1, 0) == REQUEST and lockstep_action(0, 0) == APPLY


def test_realtime_freshness_rule_takes_the_newest_within_the_bound():
    from agent.plant_client import newest_within
    steps = np.full(4, -1, dtype=np.int64)
    for k in (7, 8):                       # slots 3, 0 hold steps 7 and 8; 9 and 10 missing
        steps[k % 4] = k
    assert newest_within(steps, 8, 2) == 8
    assert newest_within(steps, 9, 2) == 8 and newest_within(steps, 10, 2) == 8
    assert newest_within(steps, 11, 2) == -1          # 9, 10, 11 missing: lost
    assert newest_within(steps, 10, 0) == -1 and newest_within(steps, 0, 2) == -1
    steps[12 % 4] = 12                                # slot 0 overwritten: step 8 gone
    assert newest_within(steps, 13, 2) == 12 and newest_within(steps, 10, 2) == -1


def test_substeps_of_the_plant_process_compose_to_the_exact_step():
    """20 sub-steps of dt / 20 with u held equal one exact ZOH step: the realtime plant
    process integrates exactly (ZOH is a semigroup; 1e-12 allows the rounding of 20 products)."""
    fd = design_fleet(parse_scenario(modified(1, lambda d: d.update(plant={"mismatch": 0.05, "seed": 2}))))
    for b in fd.agents.values():
        one, fine = SimulatedPlant(b), SimulatedPlant(b, fine=True)
        u = np.array([0.7])
        for _ in range(3):
            one.actuate(u)
            for _ in range(b.substeps):
                fine.actuate(u)
        assert np.max(np.abs(one.x - fine.x)) < 1e-12 * max(1.0, np.max(np.abs(one.x)))
        assert np.max(np.abs(one.w - fine.w)) < 1e-12 * max(1.0, np.max(np.abs(one.w)))


def test_cornet_simulate_of_a_noisy_plant_takes_the_per_agent_path_and_equals_it(tmp_path):
    """The fused path propagates the linear model only: with [plant] noise `cornet simulate`
    must run every agent's own step (the same seeded noise as a lockstep run) and say so."""
    import json

    def f(d):
        d["plant"] = {"noise_std": 1e-3, "seed": 7}
        d["time"]["duration"] = 2.0
    path = write(tmp_path, modified(1, f))
    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "simulate", str(path), "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["path"] == "agent"
    ref = simulate(design_fleet(parse_scenario(modified(1, f))))
    for i, a in doc["agents"].items():      # the JSON metrics of the per-agent run, exactly
        assert a["max_abs_e_tail"] == ref.metrics()[i]["max_abs_e_tail"], i
