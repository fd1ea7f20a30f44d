"""A simulator and limits that follow resources, not counts (issue 22).

- the sparse step map (coordinator/analysis/sparse_step.py) is `step_matrix` entry for entry (the same
  blocks, `shared.certificate.step_blocks`; at most two add into one entry): compared exactly;
- the fused path (one sparse product per step) equals the per-agent path, the runtime's
  reference, to rounding on a generated fleet of 40 agents (chain and star switched): every
  recorded quantity within 1e-10 (values O(1..10), 600 steps, another summation order);
- agents of one model share one exact design (shared/design.py `_bundles`): bundle for bundle
  the same maps as each agent designed alone;
- a 1,000-agent fleet loads (no count limit); a fleet whose fixed memory would not fit is
  refused before any work with the estimate and what fits (`shared.limits.check_fleet`),
  and `cornet simulate` says so in one line, exit 2.
"""
import os
import subprocess
import sys

import numpy as np
import pytest

from scenario_util import ROOT, example_path, generated_fleet, write
from shared.certificate import step_matrix
from shared.design import design_fleet
from shared.errors import ScenarioError
from shared.limits import check_fleet, fleet_bytes
from shared.sampled import exact_design
from shared.scenario import load_scenario, parse_scenario
from coordinator.analysis.simulate import simulate, simulate_network
from coordinator.analysis.sparse_step import sparse_step_matrix


def _fleet(n, delay=0, duration=6.0):
    doc = generated_fleet(n)
    doc["time"].update(delay=delay, duration=duration)
    return design_fleet(parse_scenario(doc))


@pytest.mark.parametrize("delay", [0, 1])
def test_sparse_step_map_is_the_dense_one_entry_for_entry(delay):
    for fd in (design_fleet(load_scenario(example_path(1)).with_overrides(delay=delay)), _fleet(12, delay)):
        sc = fd.scenario
        bs = [fd.agents[i] for i in sc.agent_ids]
        for g in sc.graphs.values():
            for leader in (None, fd.leader):
                D = step_matrix(bs, g.adjacency, delay, leader=leader)
                S = sparse_step_matrix(bs, g.adjacency, delay, leader=leader).toarray()
                assert np.array_equal(D, S)


@pytest.mark.parametrize("delay", [0, 1])
def test_fused_path_equals_the_per_agent_path_on_a_generated_fleet(delay):
    fd = _fleet(40, delay)
    a, b = simulate(fd, steps=600), simulate_network(fd, steps=600)
    assert b.path == "fused" and a.graph == b.graph and a.steps == b.steps == 600
    assert len(set(a.graph)) == 2                      # both graphs ran (a switch every 2 s)
    for q in ("e", "u", "x", "w", "z", "y_d", "yhat", "y_s"):
        for i in a.ids:
            np.testing.assert_allclose(getattr(b, q)[i], getattr(a, q)[i], rtol=0, atol=1e-10, err_msg=f"{q} {i}")
    np.testing.assert_allclose(b.x0, a.x0, rtol=0, atol=1e-12)


def test_agents_of_one_model_share_the_design_each_would_have_alone():
    fd = _fleet(7)
    sc = fd.scenario
    for a in sc.agents:
        alone, _ = exact_design(sc, a, fd.continuous[a.id].F, fd.choices["network_weight"]["value"],
                                fd.choices["observer_decay"]["value"])
        b = fd.agents[a.id]
        assert b.agent_id == a.id and np.array_equal(b.x_init, a.x_init) and np.array_equal(b.w_init, a.w_init)
        for f in ("Phi", "Gamma", "Gs", "Gd", "Ku", "Hd", "Ad", "Bd"):
            assert np.array_equal(getattr(b, f), getattr(alone, f)), (a.id, f)


def test_a_thousand_agents_load_and_a_fleet_too_large_for_memory_is_refused_with_numbers(tmp_path, monkeypatch):
    sc = load_scenario(write(tmp_path, generated_fleet(1000)))
    assert len(sc.agents) == 1000
    monkeypatch.setenv("CORNET_MAX_MEMORY_MB", "64")
    need = fleet_bytes(1000, 2)
    with pytest.raises(ScenarioError) as exc:
        check_fleet(1000, 2)
    msg = str(exc.value)
    assert "1,000 agents" in msg and "64 MiB" in msg and "at most ~" in msg and f"{need / 2**20:.3g} MiB" in msg
    fit = int(msg.split("at most ~")[1].split()[0].replace(",", ""))
    assert 1 <= fit < 1000 and fleet_bytes(fit, 2) <= 64 * 2 ** 20 < fleet_bytes(int(fit / 0.9) + 1, 2)
    assert check_fleet(fit, 2) == fleet_bytes(fit, 2)


def test_cornet_simulate_refuses_a_fleet_that_would_not_fit_in_one_line(tmp_path):
    path = write(tmp_path, generated_fleet(1000))
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "simulate", str(path)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT), "CORNET_MAX_MEMORY_MB": "64"})
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "1,000 agents" in lines[0] and "at most ~" in lines[0] and "Traceback" not in r.stderr
