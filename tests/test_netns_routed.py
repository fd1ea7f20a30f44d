"""Routed fleets across network namespaces (tests/netns_util.py): a `cornet router` per
"host", every process a client of its own host's router, routers dialing each other (one
dialer per pair), multicast scouting off. No process knows another process's endpoint.

- 200 agents in 4 namespaces, one `cornet host` of 50 agents and a router in each (the
  coordinator and the leader beside the first): the lockstep run equals `simulate`
  exactly, e, x, u and z (tests/exact.py: the same float64 arithmetic in the same order;
  any difference is a lost or misordered value, not rounding).
- a partition between routers (host C's cable pulled for 3 s in a realtime run of
  Example 1 on the shipped deploy/zenoh-routed configs) behaves as tests/faults/test_partition.py says of the mesh: nothing crashes,
  the loss is detected, the cut-off agents rejoin and reconverge, agent 1 stays converged.
"""
import json
import subprocess
import time
import uuid

import numpy as np
import pytest

import netns_util as nu
from exact import assert_run_equals_simulation
from scenario_util import ROOT, example_path, generated_fleet, write
from coordinator.analysis.simulate import simulate
from shared.bundle import to_bytes
from shared.design import design_fleet
from shared.scenario import load_scenario

PORT = 7447

pytestmark = [pytest.mark.netns, pytest.mark.slow]     # conftest: a skip, or in CI a failure


def _start_routed(net, hosts, fleet, procs_of, base_flags=(), configs=None):
    """A router on each host (the later dials the earlier), then every process of
    procs_of {host: [(log name, cornet argv after the command)]} as a client of it.
    configs {host: (router config, client config)}: the shipped files instead of flags."""
    cornet = nu.cornet_argv()
    ends = {h: f"tcp/{net.addr[h]}:{PORT}" for h in hosts}
    procs = {}
    for i, h in enumerate(hosts):
        dial = [x for g in hosts[:i] for x in ("-e", ends[g])]
        z = ["-c", configs[h][0]] if configs else ["-l", ends[h], *dial, "--no-multicast-scouting"]
        procs[f"router-{h}"] = net.run_in(h, [*cornet, "router", *z, *base_flags], log=f"router-{h}")
    for h in hosts:
        z = ["-c", configs[h][1]] if configs else ["-m", "client", "-e", ends[h], "--no-multicast-scouting"]
        for name, argv in procs_of.get(h, []):
            procs[name] = net.run_in(h, [*cornet, *argv, *z, "--fleet", fleet, *base_flags], log=name, cwd=ROOT)
    return procs


def test_200_agents_in_4_namespaces_with_a_router_each_equal_the_simulation(tmp_path):
    scen = write(tmp_path, generated_fleet(200, period=1.0))
    dur = "1.5"      # 150 steps: the chain, then the star at step 100
    # one design for the bundles and the reference (as `cornet run` writes them)
    fd = design_fleet(load_scenario(scen).with_overrides(duration=float(dur)))
    bundles = tmp_path / "bundles"
    bundles.mkdir()
    for aid, b in fd.agents.items():
        (bundles / f"agent-{aid}.bundle").write_bytes(to_bytes(b))
    (bundles / "leader.bundle").write_bytes(to_bytes(fd.leader))
    res, npz = tmp_path / "result.json", tmp_path / "run.npz"
    hosts = ["a", "b", "c", "d"]
    fleet = f"r200{uuid.uuid4().hex[:6]}"
    procs_of = {"a": [("coordinator", ["coordinator", str(scen), "--duration", dur, "--bundle-dir", str(bundles),
                                       "--result", str(res), "--save", str(npz), "--wait", "90"]),
                      ("leader", ["leader", "--bundle", str(bundles / "leader.bundle"), "--wait", "90"])]}
    for j, h in enumerate(hosts):
        procs_of.setdefault(h, []).append((f"host-{h}", ["host", "--agents", f"{50 * j + 1}-{50 * j + 50}",
                                                         "--bundle-dir", str(bundles), "--wait", "90"]))
    with nu.Testbed(hosts, subnet=78, logdir=tmp_path / "logs") as net:
        procs = _start_routed(net, hosts, fleet, procs_of)
        runners = {n: p for n, p in procs.items() if not n.startswith("router")}
        deadline = time.monotonic() + 150
        for name, p in runners.items():
            try:
                p.wait(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pytest.fail(f"{name} did not finish\n{net.logs()}")
        assert all(p.returncode == 0 for p in runners.values()), net.logs()
        assert not any("Traceback" in net.log(n) for n in procs), net.logs()
    doc = json.loads(res.read_text())
    assert doc["invalid"] == 0 and doc["stale"] == 0 and doc["died"] == [], doc
    sc = fd.scenario
    sim = simulate(fd)
    assert_run_equals_simulation(np.load(npz), sim, sc.agent_ids)


def test_partition_between_two_routers_is_detected_and_the_cut_off_agents_rejoin_and_reconverge(tmp_path):
    # the placement of tests/faults/test_partition.py: A coordinator + leader, B agent 1,
    # C agents 2 and 3 (one host process); the cut is between router C and the others
    duration, cut_at, cut_for = 30.0, 5.0, 3.0          # cut 5 s into the run, for 3 s
    res = tmp_path / "result.json"
    hosts = ["A", "B", "C"]
    procs_of = {"A": [("coordinator", ["coordinator", str(example_path(1)), "--duration", str(duration),
                                       "--result", str(res), "--run-mode", "realtime", "--wait", "60"]),
                      ("leader", ["leader", "--run-mode", "realtime", "--wait", "90"])],
                "B": [("host-1", ["host", "--agents", "1", "--run-mode", "realtime", "--wait", "90"])],
                "C": [("host-2-3", ["host", "--agents", "2,3", "--run-mode", "realtime", "--wait", "90"])]}
    lease = ["--cfg", "transport/link/tx/lease:1000", "--cfg", "transport/link/tx/keep_alive:4"]
    with nu.Testbed(hosts, subnet=79, logdir=tmp_path / "logs") as net:
        # the shipped routed configs (deploy/zenoh-routed, addresses substituted)
        addr = {h: net.addr[h] for h in hosts}
        src = ROOT / "deploy" / "zenoh-routed"
        configs = {h: (nu.render_deploy_config(src / f"router-{h}.json5", tmp_path / f"router-{h}.json5", addr),
                       src / "client.json5") for h in hosts}
        t_launch = time.monotonic()
        procs = _start_routed(net, hosts, f"rp{uuid.uuid4().hex[:6]}", procs_of, lease, configs)
        while "start (realtime" not in net.log("host-2-3"):      # the run has begun
            assert time.monotonic() - t_launch < 90, net.logs()
            time.sleep(0.05)
        t_start = time.monotonic()
        time.sleep(max(0.0, t_start + cut_at - time.monotonic()))
        net.link_down("C")
        time.sleep(cut_for)
        net.link_up("C")
        runners = {n: p for n, p in procs.items() if not n.startswith("router")}
        for name, p in runners.items():
            try:
                p.wait(timeout=max(1.0, t_start + duration + 30 - time.monotonic()))
            except subprocess.TimeoutExpired:
                pytest.fail(f"{name} did not finish\n{net.logs()}")
        logs = {n: net.log(n) for n in procs}
        summary = net.logs()
    assert all(runners[n].returncode == 0 for n in ("leader", "host-1", "host-2-3")), summary
    assert runners["coordinator"].returncode in (0, 1) and res.exists(), summary
    assert not any("Traceback" in t for t in logs.values()), summary
    co = logs["coordinator"]
    assert any(f"agent {i} lost" in co for i in (2, 3)), co
    for i in (2, 3):     # each lost one comes back
        assert co.count(f"agent {i} lost") <= co.count(f"agent {i} alive again"), co
    doc = json.loads(res.read_text())
    # test_partition.py's bounds: agent 1 (not cut off) <= 0.01; the cut-off ones reconverge
    # (22 s after the heal, as test_partition.py) below 0.05
    assert doc["agents"]["1"]["max_abs_e_tail"] <= 0.01, doc["agents"]["1"]
    for i in ("2", "3"):
        assert doc["agents"][i]["max_abs_e_tail"] <= 0.05, (i, doc["agents"][i])
