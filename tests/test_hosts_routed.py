"""Agent hosts (`cornet host`, `cornet run --agents-per-process N`) and routed fleets
(`cornet router`, `cornet run --topology routed --hosts K`).

The lockstep runs are compared with `simulate` exactly (tests/exact.py) as in test_runtime_lockstep.py:
hosted agents run the same AgentStep on the same bit-exact values (in memory between
co-hosted agents, through one or two routers otherwise), so any larger difference is a
lost, duplicated or misordered value, not rounding. Every run bounds its own time; `cornet
run` stops its children (routers included) on every exit path.
"""
import json
import os
import signal
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest

from proc_util import children
from scenario_util import ROOT, example_path, generated_fleet, write
from agent.host import format_agent_list, parse_agent_list
from coordinator.analysis.simulate import simulate
from coordinator.launch.topology import Topology, agent_groups, split
from shared.design import design_fleet
from shared.errors import ScenarioError
from shared.scenario import load_scenario
from shared.toml_out import dumps
from exact import assert_run_equals_simulation


def cornet(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _assert_equals_simulation(scenario, npz, **over):
    sc = load_scenario(scenario).with_overrides(**over)
    sim = simulate(design_fleet(sc))
    assert_run_equals_simulation(np.load(npz), sim, sc.agent_ids)


# ------------------------------------------------------------------ pure parts
def test_agent_list_parses_ids_and_ranges_in_order_and_round_trips():
    assert parse_agent_list("1,2,5-9") == [1, 2, 5, 6, 7, 8, 9]
    assert parse_agent_list(" 4 , 3 ") == [4, 3]
    assert format_agent_list([1, 2, 3, 7, 9, 10]) == "1-3,7,9-10"
    assert parse_agent_list(format_agent_list(range(1, 201))) == list(range(1, 201))


@pytest.mark.parametrize("bad, says", [("1,2,2", "agent 2 is listed twice"), ("1-3,3", "agent 3 is listed twice"),
                                       ("1,,2", "''"), ("5-3", "'5-3'"), ("0", "'0'"), ("a", "'a'")])
def test_agent_list_rejects_duplicates_and_malformed_items_naming_them(bad, says):
    with pytest.raises(ScenarioError, match=says):
        parse_agent_list(bad)


def test_routed_topology_splits_agent_processes_into_contiguous_groups_one_router_each():
    assert agent_groups(range(1, 8), 3) == [[1, 2, 3], [4, 5, 6], [7]]
    assert split(10, 4) == [0, 0, 0, 1, 1, 1, 2, 2, 3, 3]
    t = Topology.routed(n_procs=7, n_agent_procs=4, router_ports=[1000, 1001, 1002, 1003])
    assert t.group == [0, 0, 0, 1, 2, 3, 0]           # coordinator, leader, 4 hosts, injector
    # router g dials the routers before it (one dialer per pair); processes dial only theirs
    assert t.routers[2].count("-e") == 2 and "tcp/127.0.0.1:1002" in t.routers[2]
    assert t.flags[4] == ["-m", "client", "-e", "tcp/127.0.0.1:1002", "--no-multicast-scouting"]
    with pytest.raises(ScenarioError, match="--hosts 5 is larger than the number of agent processes"):
        Topology.routed(7, 4, [1, 2, 3, 4, 5])


# ------------------------------------------------------------------ lockstep equals simulate
def test_hosted_example_1_in_lockstep_equals_simulation(tmp_path):
    npz = tmp_path / "run.npz"
    r = cornet("run", example_path(1), "--duration", "13", "--agents-per-process", "2", "--json", "--save", npz)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["steps"] == 1300 and doc["invalid"] == 0 and doc["stale"] == 0, doc
    _assert_equals_simulation(example_path(1), npz, duration=13.0)


def test_realtime_hosts_start_without_waiting_out_the_edge_confirmation(tmp_path):
    """A host reports the confirmed out-edges of every agent it holds while it waits for the
    start (agent/node.py _wait_until peers): the coordinator's readiness barrier confirms the
    first switches and step 0 comes ~1.5 s after the launch (measured 1.50-1.65 s on an idle
    machine: ~1 s of process start-up, imports and design, then the coordinator's 0.5 s lead).
    Before, only the first hosted agent reported: the barrier waited out its 10 s and counted
    step 0 as a late switch (measured 11.1 s). The bound, 3.5 s, is the 2 s goal plus 1.5 s
    for process start-up on a loaded 2-core CI machine, far below the 10 s a regression
    would show. A 4-agent fleet, two agents per host."""
    scen = write(tmp_path, generated_fleet(4, period=1.0))
    r = cornet("run", scen, "--run-mode", "realtime", "--agents-per-process", "2", "--duration", "3", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["late_switches"] == 0, doc["late_switches"]
    assert doc["launch_to_first_step_s"] < 3.5, doc["launch_to_first_step_s"]


def test_generated_fleet_of_hosts_behind_three_routers_in_lockstep_equals_simulation(tmp_path):
    # 30 agents in 4 hosts (8, 8, 8, 6) behind 3 routers; the chain crosses every host and
    # router boundary, the star has the leader (router 0) feed everyone; 2 switches
    scen = write(tmp_path, generated_fleet(30, period=1.0))
    npz = tmp_path / "run.npz"
    r = cornet("run", scen, "--duration", "2.5", "--agents-per-process", "8", "--topology", "routed",
               "--hosts", "3", "--bundles", "zenoh", "--json", "--save", npz)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["invalid"] == 0 and doc["stale"] == 0 and doc["died"] == [], doc
    _assert_equals_simulation(scen, npz, duration=2.5)


# ------------------------------------------------------------------ faults
def test_killed_host_loses_each_of_its_agents_and_each_rejoins_after_restart(tmp_path):
    plan = tmp_path / "faults.toml"
    plan.write_text(dumps({"fault": [{"kind": "kill", "agent": 2, "start": 5.0, "restart_after": 1.0}]}))
    r = cornet("run", example_path(1), "--duration", "45", "--timeout", "2", "--lease", "500",
               "--agents-per-process", "2", "--faults", plan, "--json", "--logs", tmp_path / "logs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["died"] == [] and doc["failed"] == {}
    events = (tmp_path / "logs" / "coordinator.err").read_text()
    for aid in (1, 2):     # host 1-2 held both: each lost, each back
        assert f"agent {aid} lost (liveliness token gone) after step 500" in events
        assert f"agent {aid} alive again: rejoins at step" in events
        assert doc["agents"][str(aid)]["rejoins"] == 1
    assert doc["agents"]["3"]["rejoins"] == 0
    # reconverged 39 s after the restart (test_runtime_faults: a restarted agent of Example 1
    # is below 1e-2 some 40 s later; the fault-free tail is ~1e-5 to 1e-4)
    assert all(a["max_abs_e_tail"] < 1e-2 for a in doc["agents"].values()), doc["agents"]


def _spawn(args, log):
    return subprocess.Popen([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=open(log, "wb"), stdin=subprocess.DEVNULL)


def _wait_progress(endpoint, fleet, node, step, timeout, run=None):
    """Block until `node` reports a completed step >= `step` (a client of the router). With
    `run` (the process of the fleet), fail at once if it ended first; the failure says the
    newest step seen."""
    import zenoh
    from shared import wire
    from shared.keys import FleetKeys
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", "20000")     # the router may still be starting
    seen = [-1]

    def on_progress(smp):
        try:
            seen[0] = max(seen[0], wire.decode_progress(smp.payload.to_bytes()).step)
        except wire.Invalid:
            return
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber(FleetKeys(fleet).progress(node), on_progress)
        deadline = time.monotonic() + timeout
        while seen[0] < step:
            assert run is None or run.poll() is None, \
                f"the run ended (exit {run.returncode}) before node {node} was seen at step {step} (newest seen {seen[0]})"
            assert time.monotonic() < deadline, \
                f"node {node} did not reach step {step} in {timeout} s (newest seen {seen[0]})"
            time.sleep(0.01)
        sub.undeclare()


def test_router_killed_and_restarted_its_group_reconnects_and_the_lockstep_run_resumes(tmp_path):
    from coordinator.launch.supervisor import free_ports
    r0, r1 = (f"tcp/127.0.0.1:{p}" for p in free_ports(2))
    fleet = f"rt{uuid.uuid4().hex[:8]}"
    scen = example_path(1)
    com = ["--fleet", fleet, "--no-multicast-scouting", "-m", "client"]
    procs = []
    try:
        procs.append(_spawn(["router", "-l", r0, "--no-multicast-scouting"], tmp_path / "r0.err"))
        router1 = ["router", "-l", r1, "-e", r0, "--no-multicast-scouting"]
        procs.append(_spawn(router1, tmp_path / "r1.err"))
        res = tmp_path / "result.json"
        # 40000 steps (>= 8 s at the ~5000 steps/s of Example 1 on an idle machine): the run
        # is still going when the router is back ~3 s after the kill at step ~1000
        co = _spawn(["coordinator", scen, "--duration", "400", "--timeout", "1", "--result", res,
                     "-e", r0, *com], tmp_path / "co.err")
        procs += [co, _spawn(["leader", "-e", r0, *com], tmp_path / "leader.err"),
                  _spawn(["host", "--agents", "1", "-e", r0, *com], tmp_path / "h1.err")]
        hb = _spawn(["host", "--agents", "2,3", "-e", r1, *com], tmp_path / "h23.err")
        procs.append(hb)
        try:
            _wait_progress(r0, fleet, node=3, step=1000, timeout=60, run=co)
        except AssertionError as exc:      # what every process said (a CI rehearsal timed out here once)
            logs = {f: (tmp_path / f).read_text()[-1500:] for f in ("co.err", "leader.err", "h1.err", "h23.err",
                                                                    "r0.err", "r1.err")}
            raise AssertionError(f"{exc}; logs: {logs}") from None
        procs[1].send_signal(signal.SIGKILL)
        procs[1].wait(5)
        time.sleep(1.5)                    # agents 2, 3 are cut off: lost by their tokens
        procs[1] = _spawn(router1, tmp_path / "r1b.err")
        co.wait(timeout=90)
        err = (tmp_path / "co.err").read_text()
        assert co.returncode == 0, err
        doc = json.loads(res.read_text())
        for aid in (2, 3):
            assert f"agent {aid} lost (liveliness token gone)" in err
            assert f"agent {aid} alive again: rejoins at step" in err
            # back in step: whether it had to jump ahead (its `rejoins` counter) depends on how
            # far the fleet went while it was cut off - on a loaded machine, not at all
            assert f"agent {aid} is back in step with the fleet" in err, (err, {k: doc["agents"][k] for k in ("2", "3")})
        assert doc["died"] == [] and doc["steps"] == 40000 and doc["stopped_early"] == {}
        # every step of the agent the kill did not cut off is in (its telemetry stopped at the
        # rejoin step when the cut-off host gave up on the coordinator's return, and the fleet
        # after it, while the coordinator still reported success: issue 22)
        assert doc["agents"]["1"]["steps"] == 40000 and doc["leader"]["steps"] == 40000
        for p in procs[2:]:
            p.wait(timeout=15)
            assert p.returncode == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


# ------------------------------------------------------------------ bad input
def test_bad_agent_lists_hosts_and_router_endpoints_are_one_message_and_exit_2(tmp_path):
    bundles = tmp_path / "b"
    assert cornet("design", example_path(1), "--bundle", bundles).returncode == 0
    cases = [
        (["host", "--agents", "1,2,1", "--bundle-dir", bundles], "agent 1 is listed twice"),
        (["host", "--agents", "1,7", "--bundle-dir", bundles], "agent 7 is not in the fleet"),
        (["run", example_path(1), "--topology", "routed", "--hosts", "4"],
         "--hosts 4 is larger than the number of agent processes (3"),
        (["run", example_path(1), "--agents-per-process", "0"], "--agents-per-process: '0' is not an integer from 1"),
        (["router", "-l", "tcp/192.0.2.1:7447"], "cannot start the router listening on tcp/192.0.2.1:7447"),
    ]
    for argv, says in cases:
        r = cornet(*argv, timeout=30)
        assert r.returncode == 2, (argv, r.stderr)
        assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, (argv, r.stderr)
        assert "Traceback" not in r.stderr


def test_cut_off_names_the_nodes_behind_a_failed_router_whose_own_process_ran_on():
    topo = Topology.routed(6, 3, [7447, 7448])          # coordinator, leader, 3 agent processes, injector
    groups, names = [[1], [2], [3]], ["agent-1", "agent-2", "agent-3"]
    behind = {n: topo.group[2 + j] for j, g in enumerate(groups) for n in g}
    r1 = [n for n, r in behind.items() if r == 1]
    assert r1, topo.group
    from coordinator.launch.topology import cut_off
    assert cut_off([1, 2, 3], {"router-1": -9}, topo, groups, names) == {n: "router-1" for n in r1}
    # a node whose own process failed too died; a router that did not fail cuts nobody off
    assert cut_off(r1, {"router-1": -9, f"agent-{r1[0]}": 1}, topo, groups, names) == {
        n: "router-1" for n in r1[1:]}
    assert cut_off([1, 2, 3], {"agent-1": 1}, topo, groups, names) == {}
    assert cut_off([1, 2, 3], {"router-1": -9}, Topology.mesh([1, 2, 3, 4, 5, 6]), groups, names) == {}


def test_a_router_killed_by_hand_reports_its_clients_unreachable_not_dead(tmp_path):
    """`cornet run --topology routed --hosts 2` with router-1 SIGKILLed once the run is going
    (node 1 past step 1000): the agent behind it keeps running, cut off; the summary names it
    unreachable through router-1 (it said DIED)."""
    fleet = f"cut{uuid.uuid4().hex[:8]}"
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", example_path(1), "--topology", "routed",
                          "--hosts", "2", "--duration", "120", "--timeout", "1", "--fleet", fleet, "--json"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        routers = {}
        while len(routers) < 2:
            assert time.monotonic() < deadline and p.poll() is None, "the routers did not start"
            time.sleep(0.2)
            for pid, argv in children(p.pid):
                if "router" in argv:                     # router-1 dials router-0 (-e)
                    routers["router-1" if "-e" in argv else "router-0"] = (pid, argv[argv.index("-l") + 1])
        try:
            _wait_progress(routers["router-0"][1], fleet, node=1, step=1000, timeout=60, run=p)
        except AssertionError as exc:       # what the fleet said of itself, with the failure
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            out, err = p.communicate(timeout=30)
            raise AssertionError(f"{exc}\nrun's summary: {out[-2000:]}\nrun's stderr: {err[-3000:]}") from None
        os.kill(routers["router-1"][0], signal.SIGKILL)
        out, err = p.communicate(timeout=150)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 1 and out, err[-3000:]
    doc = json.loads(out)
    assert doc["failed"] == {"router-1": -9}, doc["failed"]
    assert doc["unreachable"] and set(doc["unreachable"].values()) == {"router-1"}, doc["unreachable"]
    assert doc["died"] == [] and doc["steps"] == 12000, doc["died"]
