"""One kernel, two languages: the C step generated from a bundle (shared/codegen.py).

- The generated C kernel (through cffi, agent/c_kernel.py) equals the numpy step
  (agent/step.py, the reference) to rounding: the same operations in the same order per
  row, but BLAS sums a matrix product in its own order. Asserted: max |C - numpy| <= 1e-12
  of the trajectory's own scale over 1,000 steps of each paper example (measured 2.5e-15 ..
  3.8e-15 on Example 1: a few ulps, the closed loop contracting what each step rounds).
- The same kernel through cffi and compiled into a C program (the test-vector harness,
  agent/c/cornet_harness.c, built with the C agent's flags) are equal bit for bit.
- The generated matrices are the bundle's bit for bit (exact hex floats).
"""
import os
import re
import shutil

import numpy as np
import pytest

import cffi  # noqa: F401,E402  (in the test extra: a missing one is a failure, not a skip)
assert shutil.which("cc") is not None, "the C agent tests need a C compiler (cc)"

from scenario_util import example_path, modified, write
from shared.codegen import CodegenError, bundle_sha256, kernel_sources
from shared.design import design_fleet
from shared.scenario import load_scenario
from coordinator.embedded import c_build
from coordinator.analysis.simulate import simulate
from agent.c_kernel import step_and_plant

SKIP = {300, 301, 517}       # unexecuted steps (an overrun, a pause): the model's prediction


@pytest.fixture(scope="module", params=[1, 2, 3])
def example(request):
    sc = load_scenario(example_path(request.param)).with_overrides(duration=1000 * 0.01)
    fd = design_fleet(sc.with_overrides(dt=0.01))
    return fd, simulate(fd)


def test_c_kernel_equals_numpy_step_to_rounding(example):
    fd, res = example
    for i in fd.scenario.agent_ids:
        b = fd.agents[i]
        _, steps = c_build.vectors(fd, res, i, skip=SKIP)
        c = c_build.drive(*step_and_plant(b, "c"), b, steps)
        n = c_build.drive(*step_and_plant(b, "numpy"), b, steps)
        assert c.shape == n.shape == (res.steps, b.nz + b.m + 2 * b.p2 + b.n + b.q)
        scale = max(1.0, float(np.max(np.abs(n))))
        assert np.max(np.abs(c - n)) <= 1e-12 * scale, (i, np.max(np.abs(c - n)), scale)


def test_cffi_kernel_equals_compiled_c_bit_for_bit(example, tmp_path):
    fd, res = example
    for i in fd.scenario.agent_ids:
        b = fd.agents[i]
        vec, steps = c_build.vectors(fd, res, i, skip=SKIP)
        h = c_build.run_harness(c_build.harness(b), vec, b, tmp_path)
        c = c_build.drive(*step_and_plant(b, "c"), b, steps)
        assert np.array_equal(h, c), (i, np.max(np.abs(h - c)))


def test_cortex_m4_kernel_under_qemu_equals_the_host_kernel_bit_for_bit(example, tmp_path):
    """The kernel cross-compiled for a Cortex-M4 (hard-float ABI; doubles in libgcc's
    soft-float, correctly rounded IEEE like the host's SSE2) computes what the host computes."""
    why = c_build.arm_toolchain_missing()
    if why:
        # .ci/run sets CORNET_REQUIRE_ARM=1 when the tools are installed: then this is a failure
        assert os.environ.get("CORNET_REQUIRE_ARM") != "1", f"CORNET_REQUIRE_ARM=1 but {why}"
        pytest.skip(why)
    fd, res = example
    i = fd.scenario.agent_ids[-1]
    b = fd.agents[i]
    vec, steps = c_build.vectors(fd, res, i, skip=SKIP)
    arm = c_build.run_harness(c_build.cross_harness(b), vec, b, tmp_path, runner=("qemu-arm",))
    c = c_build.drive(*step_and_plant(b, "c"), b, steps)
    assert np.array_equal(arm, c), (i, np.max(np.abs(arm - c)))


def test_generated_matrices_are_the_bundles_exactly(example):
    fd, _ = example
    b = fd.agents[fd.scenario.agent_ids[0]]
    src = kernel_sources(b)
    assert f'#define CORNET_BUNDLE_SHA256 "{bundle_sha256(b)}"' in src["cornet_kernel.h"]
    assert "malloc" not in "".join(src.values())
    for name, a in (("PHI", b.Phi), ("GD", b.Gd), ("KU", b.Ku), ("HD", b.Hd)):
        body = re.search(rf"static const double {name}\[\d+\] = \{{(.*?)\}};", src["cornet_kernel.c"], re.S).group(1)
        vals = np.array([float.fromhex(t) for t in body.replace("\n", " ").split(",")])
        assert np.array_equal(vals, a.ravel()), name
    for name, a in (("AD", b.Ad), ("X_INIT", b.x_init)):
        body = re.search(rf"static const double {name}\[\d+\] = \{{(.*?)\}};", src["cornet_plant.c"], re.S).group(1)
        assert np.array_equal(np.array([float.fromhex(t) for t in body.split(",")]), a.ravel()), name


def test_simulate_with_c_agents_is_the_simulation_to_rounding():
    sc = load_scenario(example_path(1)).with_overrides(duration=5.0)
    fd = design_fleet(sc)
    a, c = simulate(fd), simulate(fd, c_agents={2})
    assert not np.array_equal(a.x[2], c.x[2])     # agent 2 ran the C kernel (last bits differ)
    for i in sc.agent_ids:
        scale = max(1.0, float(np.max(np.abs(a.x[i]))))
        assert np.max(np.abs(a.x[i] - c.x[i])) <= 1e-12 * scale


def test_noise_is_refused_with_the_agent_named(tmp_path):
    def noisy(doc):
        for a in doc["agent"]:
            a.setdefault("plant", {})["noise_std"] = 1e-3
    sc = load_scenario(write(tmp_path, modified(1, noisy)))
    b = design_fleet(sc).agents[sc.agent_ids[0]]
    with pytest.raises(CodegenError, match=f"agent {b.agent_id}: measurement noise"):
        kernel_sources(b)


def test_python_agent_runs_the_c_kernel_with_kernel_c():
    """`cornet agent --kernel c`: the agent process's step and in-agent plant are the C
    kernel's (agent/c_kernel.py), so its steps are what a C agent computes: here the agent's
    own first steps without neighbours against the kernel driven directly."""
    import zenoh
    from agent.c_kernel import CSimPlant, CStep
    from agent.process import AgentNode
    from shared.keys import FleetKeys
    sc = load_scenario(example_path(1))
    b = design_fleet(sc).agents[2]
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as s:
        node = AgentNode(s, FleetKeys("kernel-c-test"), b, "lockstep", kernel="c")
        assert isinstance(node.step, CStep) and isinstance(node.plant, CSimPlant)
        node.set_window(64)
        node.begin_lockstep(0.1)
        ref_step, ref_plant = step_and_plant(b, "c")
        ys, yd = np.zeros(b.p1), np.zeros(b.p2)
        for k in range(50):
            node.publish_lockstep(k)
            node.complete_lockstep(k)
            ref_plant.measure(k, ys, yd)
            ref_step.observe(k, ys, yd)
            ref_step.advance(0, np.zeros(1), np.zeros((1, b.p2)))
            ref_plant.actuate(k, ref_step.u)
        assert np.array_equal(node.step.z, ref_step.z) and np.array_equal(node.plant.plant.x, ref_plant.plant.x)
        node.tel.flush()


def test_codegen_writes_a_project_cmake_builds_and_refuses_an_unknown_agent(tmp_path):
    """`cornet codegen`: the sources and CMakeLists.txt of agent I; CMake builds the kernel
    and the harness from them without zenoh-pico; an agent not in the scenario is one message
    and exit status 2."""
    if shutil.which("cmake") is None:
        pytest.skip("no cmake")
    import subprocess
    import sys
    from scenario_util import ROOT
    out = tmp_path / "agent2"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "codegen", str(example_path(1)), "--agent", "2",
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    b = design_fleet(load_scenario(example_path(1))).agents[2]
    assert f"bundle SHA-256 {bundle_sha256(b)}" in r.stdout
    for name in ("cornet_kernel.c", "cornet_kernel.h", "cornet_plant.c", "cornet_wire.c", "cornet_agent.c",
                 "CMakeLists.txt"):
        assert (out / name).exists(), name
    for cmd in (["cmake", "-S", str(out), "-B", str(out / "build")],
                ["cmake", "--build", str(out / "build"), "--target", "cornet_harness"]):
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert (out / "build" / "cornet_harness").exists()
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "codegen", str(example_path(1)), "--agent", "9",
                        "--out", str(tmp_path / "x")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--agent 9: the scenario's agents are [1, 2, 3]" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
