"""A partition at the transport level: host C (agents 2 and 3) loses its link to the
switch for 3 s in the middle of a realtime run of Example 1 across three namespaces
(tests/netns_util.py; the placement of deploy/HOWTO.md: host A leader + coordinator,
host B agent 1, host C agents 2 and 3), then gets it back.

Set-up as deploy/zenoh: every pair of processes has its own link, dialed by one side
only (zenoh#2806: peers that dial each other can stay split after a partition), gossip
on, multicast off; the lease is 1 s here (--cfg), so the loss is detected within about a
second on the cut-off side. Measured on this machine (see the printout): the coordinator
logs the loss of agent 2 or 3 within 1 s of the cut or, when Zenoh's transmit side is
stuck on the dead link (zenoh PR #1896), only when the link comes back; typical run:
both lost at step 751, both rejoined at step 1085 (3.3 s later); tails 2e-3 / 2e-3 / 6e-3
with the paper's design, 2e-5 / 6e-5 with the executed design at load ~10 (below).

Asserted: no process crashes (agents and leader exit 0, the coordinator writes its
result, nothing prints a traceback), the coordinator detects the loss (liveliness),
telemetry of every agent resumes after the heal, the agent that was not cut off
(agent 1) stays converged, and the cut-off agents rejoin (the coordinator's "alive
again" / rejoin of docs/runtime.md) and reconverge (bounds below).
"""
import json
import re
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

import netns_util as nu

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios" / "paper-example-1.toml"
DURATION = 30.0
CUT_AT, CUT_FOR = 7.0, 3.0          # run seconds after step 0, seconds down

# skipped without root / ip netns, a failure then under CORNET_REQUIRE_NETNS=1 (tests/conftest.py)
pytestmark = [pytest.mark.netns, pytest.mark.slow]


# The bounds. The executed design's fault-free tails (simulate, 30 s) are ~1e-10, far below
# what a realtime run on two shared cores keeps: an overrun in the last 3 s (u held a step)
# leaves ~1e-5 (measured 1.8e-5 / 6.3e-5 at load ~10 beside a full test run), so "15 x the
# fault-free tail" (this file's bound while the design was the paper's) failed whenever the
# load made one (issue 22's fault suite run 5 times under load: run 2). And the executed
# design keeps a cut-off agent's estimates exact by its model, so a 3 s partition barely
# shows (simulate of this partition: agents 2, 3 at 0.018 / 3e-4 just after the heal, as
# without it; never healed, tails 1.7e-4): the run shows the heal by the rejoins and the
# telemetry (above), and bounds every tail as tests/test_netns_routed.py does - agent 1,
# never cut off, at most 0.01; agents 2 and 3 at most 0.05 (an unstable agent 2 not
# regulating grows to O(1) within seconds).
CUT_OFF_MAX, AGENT1_MAX = 0.05, 0.01


def _run_start(net, deadline: float) -> float:
    """The wall time (time.time()) of step 0, as the coordinator announces it."""
    while time.monotonic() < deadline:
        m = re.search(r"realtime run starts: step 0 at wall time ([0-9.]+)", net.log("coordinator"))
        if m:
            return float(m.group(1))
        time.sleep(0.1)
    pytest.fail(f"the realtime run did not start within 40 s of launch\n{net.logs()}")


@pytest.fixture(scope="module")
def partitioned_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("partition")
    place = {"coordinator": "A", "leader": "A", "agent-1": "B", "agent-2": "C", "agent-3": "C"}
    res, npz = tmp / "result.json", tmp / "run.npz"
    with nu.Testbed(["A", "B", "C"], logdir=tmp / "logs") as net:
        eps = nu.fleet_endpoints(net, place)
        z = {n: nu.mesh_flags(eps, n, connect=nu.dial_earlier(eps, n)) +
             ["--cfg", "transport/link/tx/lease:1000", "--cfg", "transport/link/tx/keep_alive:4"] for n in place}
        t_launch = time.monotonic()
        procs = nu.start_fleet(net, SCEN, place, z, fleet=f"pt{uuid.uuid4().hex[:8]}", run_mode="realtime",
                               coordinator_args=["--duration", str(DURATION), "--result", str(res),
                                                 "--save", str(npz), "--wait", "20"])
        # cut at run time CUT_AT (step 0 is when the coordinator says the run starts, not launch)
        t0_wall = _run_start(net, deadline=time.monotonic() + 40.0)
        time.sleep(max(0.0, t0_wall + CUT_AT - time.time()))
        t_cut = time.monotonic()
        net.link_down("C")
        time.sleep(CUT_FOR)
        net.link_up("C")
        t_heal = time.monotonic()
        rcs = net.wait_all(DURATION + 25.0 - (time.monotonic() - t_launch))
        logs = {n: net.log(n) for n in procs}
        summary = net.logs()
    doc = json.loads(res.read_text()) if res.exists() else None
    data = dict(np.load(npz)) if npz.exists() else None
    out = dict(rcs=rcs, logs=logs, summary=summary, doc=doc, data=data, t_cut=t_cut - t_launch,
               t_heal=t_heal - t_launch)
    if doc:
        print("\npartition of host C:", {a: (r["max_abs_e_tail"], r["steps"], r["stale"]) for a, r in
                                         doc["agents"].items()}, "died", doc["died"])
        print(logs["coordinator"].strip())
    return out


def test_partition_no_process_crashes_and_the_coordinator_detects_the_loss(partitioned_run):
    r = partitioned_run
    rcs, doc = r["rcs"], r["doc"]
    assert all(rcs[n] == 0 for n in ("leader", "agent-1", "agent-2", "agent-3")), (rcs, r["summary"])
    # the coordinator exits 1 when it saw a node die (docs/runtime.md), 0 otherwise; both are orderly
    assert rcs["coordinator"] in (0, 1) and doc is not None, (rcs, r["summary"])
    assert not any("Traceback" in text for text in r["logs"].values()), r["summary"]
    lost = [i for i in (2, 3) if f"agent {i} lost" in r["logs"]["coordinator"]]
    assert lost, f"the coordinator did not report the loss of agent 2 or 3:\n{r['logs']['coordinator']}"
    for i in lost:       # ... and each one it lost rejoins (docs/runtime.md)
        assert f"agent {i} alive again: rejoins at step" in r["logs"]["coordinator"], r["logs"]["coordinator"]
    # A node on the healthy side (agent 1 on host B, the leader on host A) can stall on its
    # sends to the dead link (zenoh PR #1896) long enough to miss its lease: seen once in
    # five CI runs, agent 1 lost 0.8 s after the cut and back 2.5 s later. Tolerated only as
    # a transient: every such loss must be followed by the node being alive again (the
    # other tests of this file check that agent 1 stays converged).
    log = r["logs"]["coordinator"]
    for name in ("agent 1", "leader"):
        assert log.count(f"{name} lost") <= log.count(f"{name} alive again"), log


def test_partition_telemetry_resumes_after_the_heal_and_agent_1_stays_converged(partitioned_run):
    doc, data = partitioned_run["doc"], partitioned_run["data"]
    assert doc is not None and data is not None, partitioned_run["summary"]
    K = doc["steps"]
    tail = slice(int(0.9 * K), K)
    for i in (1, 2, 3):
        e = data[f"e_{i}"]
        seen = ~np.isnan(e[tail, 0])
        # the last 3 s are 15 s after the heal: every agent's telemetry reaches the coordinator again
        assert seen.mean() >= 0.9, (i, seen.mean())
    # agent 1 hears the leader in every graph and nobody on host C in g2, g3; losing agent 2
    # in g1 may slow it, not unsettle it
    assert doc["agents"]["1"]["max_abs_e_tail"] <= AGENT1_MAX, doc["agents"]["1"]


def test_partition_the_cut_off_agents_reconverge_after_the_heal(partitioned_run):
    doc = partitioned_run["doc"]
    assert doc is not None, partitioned_run["summary"]
    for i in ("2", "3"):
        # 17 s after the heal (one g0 interval among them)
        assert doc["agents"][i]["max_abs_e_tail"] <= CUT_OFF_MAX, (i, doc["agents"][i])
