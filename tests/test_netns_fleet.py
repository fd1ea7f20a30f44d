"""A fleet across network namespaces: the leader, the coordinator and every agent of
Example 1 on their own "hosts" (tests/netns_util.py: one namespace per host, veth pairs
to a bridge in a switch namespace, link-local addresses on those veths only), started as
`cornet leader|agent|coordinator` with explicit endpoints and multicast scouting off.

Zenoh 1.x peers do not relay, so every process must reach every peer it needs; three
ways are shown to work here:

- explicit full mesh of `-l`/`-e` flags, gossip off (five namespaces);
- the shipped deploy/zenoh/*.json5 (three hosts as in deploy/HOWTO.md, addresses
  substituted), loaded with `-c FILE` and through $ZENOH_CONFIG;
- gossip scouting alone: every process dials only the coordinator.

Lockstep runs are compared with `coordinator.analysis.simulate.simulate` for exact equality: the
processes run the simulator's code on bit-exact float64 (docs/runtime.md), so any
difference means a lost or misordered message, not rounding. The bundles come from
`cornet design --bundle DIR` (files) and, for some nodes, from the coordinator's
queryable across the namespaces.
"""
import json
import subprocess
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

import netns_util as nu
from coordinator.analysis.simulate import simulate
from shared.design import design_fleet
from shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "paper-example-1.toml"

# skipped without root / ip netns, a failure then under CORNET_REQUIRE_NETNS=1 (tests/conftest.py)
pytestmark = [pytest.mark.netns, pytest.mark.slow]


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    d = tmp_path_factory.mktemp("bundles")
    r = subprocess.run([*nu.cornet_argv(), "design", str(SCEN), "--bundle", str(d)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return d


def _sim(duration):
    return simulate(design_fleet(load_scenario(SCEN).with_overrides(duration=duration)))


def _finish(net, procs, result, timeout):
    rcs = net.wait_all(timeout)
    assert all(rc == 0 for rc in rcs.values()), f"exit statuses {rcs}\n{net.logs()}"
    for name in procs:
        assert "Traceback" not in net.log(name), net.log(name)
    return json.loads(Path(result).read_text())


def _assert_equals_simulation(npz, sim, ids):
    got = np.load(npz)
    for i in ids:
        for name, ref in (("e", sim.e[i]), ("x", sim.x[i]), ("u", sim.u[i]), ("z", sim.z[i])):
            assert not np.isnan(got[f"{name}_{i}"]).any(), f"agent {i}: {name} has steps without telemetry"
            d = np.max(np.abs(got[f"{name}_{i}"] - ref))
            assert np.array_equal(got[f"{name}_{i}"], ref), f"agent {i}: {name} differs from simulate by {d:.3g}"


def test_lockstep_fleet_in_five_namespaces_with_full_mesh_flags_equals_simulation(bundles, tmp_path):
    place = {"coordinator": "co", "leader": "ld", "agent-1": "a1", "agent-2": "a2", "agent-3": "a3"}
    res, npz = tmp_path / "result.json", tmp_path / "run.npz"
    with nu.Testbed(list(place.values()), logdir=tmp_path / "logs") as net:
        eps = nu.fleet_endpoints(net, place)
        # every other process's endpoint, and nothing else: gossip off proves the mesh suffices
        z = {n: nu.mesh_flags(eps, n) + ["--cfg", "scouting/gossip/enabled:false"] for n in place}
        t0 = time.monotonic()
        procs = nu.start_fleet(
            net, SCEN, place, z, fleet=f"ns{uuid.uuid4().hex[:8]}",
            coordinator_args=["--duration", "13", "--bundle-dir", str(bundles), "--result", str(res),
                              "--save", str(npz), "--wait", "20"],
            # leader and agent 1 read bundle files; agents 2 and 3 ask the coordinator's queryable
            node_args={"leader": ["--bundle", str(bundles / "leader.bundle")],
                       "agent-1": ["--bundle", str(bundles / "agent-1.bundle")]})
        doc = _finish(net, procs, res, timeout=45)
        wall = time.monotonic() - t0
    assert doc["steps"] == 1300 and doc["invalid"] == 0 and doc["stale"] == 0 and doc["died"] == [], doc
    assert all(a["steps"] == 1300 and a["timeouts"] == 0 for a in doc["agents"].values()), doc
    _assert_equals_simulation(npz, _sim(13.0), [1, 2, 3])
    print(f"five namespaces, lockstep 1300 steps: {doc['steps_per_s']:.0f} steps/s, {wall:.1f} s wall incl. start-up")


def test_shipped_deploy_configs_run_a_three_host_fleet_that_converges(bundles, tmp_path):
    """deploy/zenoh/*.json5 as shipped (only the documentation addresses replaced), the
    HOWTO's placement: host A leader + coordinator, host B agent 1, host C agents 2, 3.
    Coordinator and leader load theirs with -c, the agents through $ZENOH_CONFIG."""
    place = {"coordinator": "A", "leader": "A", "agent-1": "B", "agent-2": "C", "agent-3": "C"}
    res, npz = tmp_path / "result.json", tmp_path / "run.npz"
    with nu.Testbed(["A", "B", "C"], logdir=tmp_path / "logs") as net:
        conf = {n: nu.render_deploy_config(ROOT / "deploy" / "zenoh" / f"{n}.json5", tmp_path / f"{n}.json5",
                                           net.addr) for n in place}
        z = {"coordinator": ["-c", str(conf["coordinator"])], "leader": ["-c", str(conf["leader"])]}
        env = {n: {"ZENOH_CONFIG": str(conf[n])} for n in place if n.startswith("agent")}
        procs = nu.start_fleet(
            net, SCEN, place, z, fleet=f"ns{uuid.uuid4().hex[:8]}", env=env,
            coordinator_args=["--duration", "40", "--bundle-dir", str(bundles), "--result", str(res),
                              "--save", str(npz), "--wait", "20"],
            node_args={"leader": ["--bundle", str(bundles / "leader.bundle")]})
        doc = _finish(net, procs, res, timeout=50)
    assert doc["steps"] == 4000 and doc["died"] == [] and doc["stale"] == 0, doc
    sim = _sim(40.0)
    for aid, a in doc["agents"].items():
        # converged after the transient: simulate gives max |e_i| over the last 4 s of
        # 1.1e-5 / 1.1e-3 / 4.1e-4 from a peak of 2.5 / 22 / 4.8 (in-degree-normalised
        # innovation, docs/design.md "Edge weights"); 2.5e-3 leaves a margin of 2
        assert a["max_abs_e_tail"] <= 2.5e-3, (aid, a)
        assert a["timeouts"] == 0, (aid, a)
    _assert_equals_simulation(npz, sim, [1, 2, 3])


def test_gossip_scouting_completes_the_mesh_from_the_coordinators_endpoint(bundles, tmp_path):
    """Every process dials only the coordinator; gossip (peers gossiping to peers) tells
    each about the others and they connect directly. Without those direct links no agent
    would hear its neighbours (no relaying) and lockstep would time out on every step."""
    place = {"coordinator": "co", "leader": "ld", "agent-1": "a1", "agent-2": "a2", "agent-3": "a3"}
    res, npz = tmp_path / "result.json", tmp_path / "run.npz"
    gossip = ["--cfg", "scouting/gossip/enabled:true",
              "--cfg", 'scouting/gossip/target:{router: ["router", "peer"], peer: ["router", "peer"]}',
              "--cfg", 'scouting/gossip/autoconnect:{router: [], peer: ["router", "peer"]}']
    with nu.Testbed(list(place.values()), logdir=tmp_path / "logs") as net:
        eps = nu.fleet_endpoints(net, place)
        z = {n: nu.mesh_flags(eps, n, connect=[] if n == "coordinator" else [eps["coordinator"]]) + gossip
             for n in place}
        procs = nu.start_fleet(
            net, SCEN, place, z, fleet=f"ns{uuid.uuid4().hex[:8]}",
            coordinator_args=["--duration", "13", "--bundle-dir", str(bundles), "--result", str(res),
                              "--save", str(npz), "--wait", "20", "--timeout", "1"])
        doc = _finish(net, procs, res, timeout=45)
    assert doc["died"] == [] and doc["stale"] == 0, doc
    assert all(a["timeouts"] == 0 and a["steps"] == 1300 for a in doc["agents"].values()), doc
    _assert_equals_simulation(npz, _sim(13.0), [1, 2, 3])


def test_generated_deployment_runs_across_three_namespaces_and_equals_the_simulation(tmp_path):
    """`cornet plan --deploy` (coordinator/launch/deploy.py), lockstep: each host's
    commands.sh run as written in its own namespace (only the documentation addresses and
    the /etc, /var/lib and /opt paths replaced by the test's), every process from its
    generated config, agents and leader with their bundles from the coordinator's queryable
    across the namespaces: the run equals the simulation bit for bit."""
    import shlex

    from coordinator.cli import main as cli
    dep, etc, var = tmp_path / "dep", tmp_path / "etc", tmp_path / "var"
    var.mkdir()
    hosts_file = ROOT / "deploy" / "secure" / "hosts.toml"
    assert cli(["plan", str(SCEN), "--duration", "20", "--deploy", str(hosts_file), "--out", str(dep)]) == 0
    (etc / "zenoh").mkdir(parents=True)
    (etc / "scenario.toml").write_text(SCEN.read_text())
    with nu.Testbed(["A", "B", "C"], logdir=tmp_path / "logs") as net:
        for host in ("A", "B", "C"):
            for conf in (dep / host / "zenoh").glob("*.json5"):
                nu.render_deploy_config(conf, etc / "zenoh" / conf.name, net.addr)
        procs = []
        for host in ("A", "B", "C"):
            for line in (dep / host / "commands.sh").read_text().splitlines():
                if not line.startswith("/"):
                    continue
                argv = shlex.split(line.rstrip(" &").replace("/etc/cornet", str(etc)).replace("/var/lib/cornet", str(var)))
                argv = nu.cornet_argv() + argv[1:]
                name = argv[len(nu.cornet_argv())] + (f"-{argv[argv.index('--id') + 1]}" if "--id" in argv else "")
                procs.append(name)
                net.run_in(host, argv, log=name, cwd=ROOT)
        rcs = net.wait_all(90)
        assert all(rc == 0 for rc in rcs.values()), f"exit statuses {rcs}\n{net.logs()}"
    doc = json.loads((var / "result.json").read_text())
    assert doc["steps"] == 2000 and doc["died"] == [], doc
    _assert_equals_simulation(var / "trajectories.npz", _sim(20.0), [1, 2, 3])
