"""A bundle received over the network never chooses code or files (issue 21): a plant
adapter other than the built-in ones (MODULE:FACTORY is imported and called, mujoco:FILE
opened) comes from the node's own command line or a local bundle file
(agent/adapters.py network_adapter_refusal)."""
import subprocess
import sys
import uuid

import pytest

from agent.adapters import network_adapter_refusal
from coordinator.launch.supervisor import free_ports
from scenario_util import ROOT


@pytest.mark.parametrize("adapter,cmd,refused", [
    ("sim", None, False), (None, None, False), ("zenoh", None, False),
    ("this:s", None, True), ("mujoco:/etc/passwd", None, True), ("plants:factory", None, True),
    ("this:s", "sim", False),                   # the command line decides: the bundle's is not used
    ("mujoco:model.xml", "mujoco:model.xml", False),
])
def test_network_adapter_rule(adapter, cmd, refused):
    why = network_adapter_refusal(adapter, cmd, "agent 3: the bundle served at K")
    assert (why is not None) is refused, why
    if refused:
        assert why.startswith("agent 3: the bundle served at K names plant adapter") and "--plant" in why


def test_an_agent_refuses_a_served_bundle_that_names_an_adapter_and_the_launcher_names_it_itself(tmp_path):
    """`cornet coordinator` of the MuJoCo scenario serves bundles that name mujoco:FILE; an
    agent that fetches its bundle without --plant exits 2 with the message, imports and opens
    nothing. `cornet run --bundles zenoh` of the same scenario runs: the launcher passes the
    scenario's adapter on each agent's own command line."""
    fleet = f"adp{uuid.uuid4().hex[:8]}"
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    co = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "coordinator", "scenarios/mujoco-sliders.toml",
                           "--fleet", fleet, "-l", ep, "--no-multicast-scouting", "--duration", "1"],
                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        r = subprocess.run([sys.executable, "-m", "coordinator.cli", "agent", "--id", "1", "--fleet", fleet, "-e", ep,
                            "--no-multicast-scouting", "--wait", "30"], cwd=ROOT, capture_output=True, text=True,
                           timeout=60)
    finally:
        co.kill()
        co.wait()
    assert r.returncode == 2, r.stderr
    assert "names plant adapter 'mujoco:" in r.stderr and "never chooses" in r.stderr and "Traceback" not in r.stderr
    run = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "scenarios/mujoco-sliders.toml", "--bundles",
                          "zenoh", "--duration", "1", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
