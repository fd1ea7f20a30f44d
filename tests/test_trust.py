"""Trust that holds against members (issue 21, docs/security.md "threat model"): a secure
lockstep fleet on loopback (`cornet run --secure --ca`) with a rogue member holding a valid
certificate of the fleet CA (tests/rogue_member.py), which every child dials (`-e/--connect`).
Each attack must be refused and counted, and the run must still equal `cornet simulate`.
"""
import json
import subprocess
import sys
import time
from pathlib import Path

from shared import pki
from shared.keys import FleetKeys
from shared.policy import agents_of_host, capabilities, host_node, layout_of
from shared.scenario import load_scenario
from test_runtime_lockstep import _compare
from zenoh_util import free_port

ROOT = Path(__file__).resolve().parents[1]
FLEET = "trust1"
SCENARIO = "scenarios/paper-example-1.toml"


def fleet_ca(tmp_path: Path, rogue: str) -> dict:
    """The fleet CA; the rogue's certificate; an earlier coordinator certificate of the same CA."""
    ca, rd, old = tmp_path / "ca", tmp_path / "rogue", tmp_path / "old"
    pki.init_ca(ca, FLEET)
    pki.issue(ca, rogue, out_dir=rd)
    (rd / "ca.crt").write_bytes((ca / "ca.crt").read_bytes())
    pki.issue(ca, "coordinator", out_dir=old)          # e.g. a previous --ca run's coordinator
    return {"ca": ca, "rogue": rd, "old_key": old / "coordinator.key"}


def run_with_rogue(tmp_path: Path, attacks, duration: float, rogue="router/rogue", extra=(), timeout=120,
                   **spec_extra):
    """cornet run --secure --ca with `rogue` as a member, attacking; (run result, its stderr,
    the rogue's report, the run's --out dir, its logs dir)."""
    files = fleet_ca(tmp_path, rogue)
    listen = f"tls/127.0.0.1:{free_port()}"
    spec = {"fleet": FLEET, "listen": listen, "pki": str(files["rogue"]), "node": rogue,
            "scenario": str(ROOT / SCENARIO), "attacks": list(attacks), "old_key": str(files["old_key"]),
            "stop_file": str(tmp_path / "stop"), "ready_file": str(tmp_path / "ready"), "seconds": timeout,
            **spec_extra}
    (tmp_path / "rogue.json").write_text(json.dumps(spec))
    out, logs = tmp_path / "run", tmp_path / "logs"
    rogue_p = subprocess.Popen([sys.executable, str(ROOT / "tests/rogue_member.py"), str(tmp_path / "rogue.json")],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = None
    try:
        t = time.monotonic() + 30
        while not (tmp_path / "ready").exists():
            assert rogue_p.poll() is None, rogue_p.communicate()[1]
            assert time.monotonic() < t, "the rogue member did not start"
            time.sleep(0.05)
        run = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCENARIO, "--secure", "--ca",
                              str(files["ca"]), "--member", rogue, "--connect", listen, "--bundles", "zenoh",
                              "--duration", str(duration), "--json", "--out", str(out), "--logs", str(logs),
                              *extra], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        (tmp_path / "stop").touch()
        r_out, r_err = rogue_p.communicate(timeout=30)
    finally:
        (tmp_path / "stop").touch()
        if rogue_p.poll() is None:
            rogue_p.kill()
            rogue_p.wait()
    assert rogue_p.returncode == 0, r_err
    return run, json.loads(r_out), out, logs


def test_a_rogue_bundle_is_refused_counted_and_the_agent_runs_with_the_genuine_one(tmp_path):
    """A router member answers agent 3's bundle query with its bundle, Ku = 0 and the
    adapter "this:s", unsigned and signed with an earlier coordinator certificate's key:
    agent 3 refuses both (says so, counts them as invalid "bundle"), takes the coordinator's,
    and the run equals the simulation."""
    run, rogue, out, logs = run_with_rogue(tmp_path, ["bundle"], duration=5.0)
    assert run.returncode == 0, run.stderr
    assert rogue["bundle_queries"] >= 1 and rogue["bundle_replies"] >= 2, rogue
    doc = json.loads(run.stdout)
    a3 = doc["agents"]["3"]
    assert a3["invalid_by_reason"].get("bundle", 0) == 2, a3          # two distinct rogue replies
    assert all("bundle" not in a["invalid_by_reason"] for i, a in doc["agents"].items() if i != "3"), doc["agents"]
    # the run says what happened: the refusals in its summary (2, under --max-rejected 10)
    assert doc["rejected_control"]["by_node"] == {"agent/3": a3["invalid_by_reason"]["bundle"]}, doc["rejected_control"]
    err = (logs / "agent-3.err").read_text()
    assert "refused a bundle served at" in err and ": unsigned" in err and ": signature" in err, err
    assert "Zen of Python" not in err and "Beautiful is better" not in (logs / "agent-3.out").read_text()
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_a_replay_flood_is_refused_cheaply_and_the_run_reports_the_attack(tmp_path):
    """A router member replays genuine signed ASSIGN and CLOCK envelopes at 2k/s for the
    whole of a lockstep run: every replay is refused by its sequence number before any
    signature check, the run still equals cornet simulate exactly, and it fails (exit 1)
    with the refusals in its summary. (The flood slows a lockstep fleet down: every sample
    costs its receiver a Python callback; the realtime figures at 9k/s are in
    docs/security.md.)"""
    duration = 5.0
    run, rogue, out, logs = run_with_rogue(tmp_path, ["flood"], duration=duration,
                                           flood_rate=2000.0, flood_seconds=120.0)
    assert run.returncode == 1 and "the fleet was attacked" in run.stderr, run.stderr
    assert rogue["flood_rate"] >= 1800 and rogue["flood_puts"] >= 1000, rogue
    doc = json.loads(run.stdout)
    rc = doc["rejected_control"]
    # a large share reaches a receiver and is refused there (the flood outlasts the run: on an
    # idle machine a 5 s lockstep run ends while the rogue is still putting; measured 50-90 %)
    assert rc["by_reason"].get("replay", 0) > 0.25 * rogue["flood_puts"], (rc, rogue)
    assert set(rc["by_reason"]) <= {"replay"}, rc
    assert json.loads((out / "summary.json").read_text())["rejected_control"] == rc
    _compare(SCENARIO, out / "trajectories.npz", duration=duration)


def test_secure_agent_hosts_hold_their_agents_roles_and_equal_simulation(tmp_path):
    """--secure --agents-per-process 2: each host process has one certificate,
    host/agents-<list>, whose policy is the union of its agents' roles; signed control is
    verified once per host; the lockstep run equals cornet simulate --agent-path exactly."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCENARIO, "--secure", "--agents-per-process",
                        "2", "--duration", "5", "--json", "--out", str(out)], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["secure"] is True and doc["rejected_control"]["total"] == 0, doc["rejected_control"]
    assert sorted(p.name for p in (out / "zenoh").iterdir()) == [
        "coordinator.json5", "host-agents-1-2.json5", "host-agents-3.json5", "leader.json5"]
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_secure_plant_processes_have_their_own_role_and_equal_simulation(tmp_path):
    """--secure --plants process: each plant process runs as plant/<i> (its meas and cmd keys,
    the clock, its bundle; nothing else), verifies the signed clock and its signed bundle;
    the lockstep run equals cornet simulate exactly."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCENARIO, "--secure", "--plants", "process",
                        "--bundles", "zenoh", "--duration", "5", "--json", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["secure"] is True and doc["rejected_control"]["total"] == 0, doc["rejected_control"]
    assert {f"plant-{i}.json5" for i in (1, 2, 3)} <= {p.name for p in (out / "zenoh").iterdir()}
    assert all(not p.get("lost") for p in doc["plants"].values()), doc["plants"]
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_roles_of_hosts_and_plant_processes_are_exactly_their_agents_and_keys():
    sc = load_scenario(ROOT / SCENARIO)
    lay = layout_of(sc, FLEET, hosts=("agents-1-2",), plants=(1, 2, 3))
    K = FleetKeys(FLEET)
    assert host_node([1, 2]) == "host/agents-1-2" and agents_of_host("host/agents-1-2") == (1, 2)
    assert agents_of_host("host/injector") is None
    assert "agent/1" not in lay.nodes and "host/agents-1-2" in lay.nodes and "plant/3" in lay.nodes
    h = capabilities(lay, "host/agents-1-2")
    assert set(h.put) == set(capabilities(lay, "agent/1").put) | set(capabilities(lay, "agent/2").put)
    assert K.out(3) not in h.put and K.assign(3) not in h.sub and K.faults not in h.put
    p2 = capabilities(lay, "plant/2")
    assert set(p2.put) == {K.plant_meas(2), K.plant_stats(2)} and set(p2.sub) == {K.plant_cmd(2), K.clock}
    assert p2.token == (K.plant_alive(2),) and p2.query == (K.bundle(2),) and p2.queryable == ()
    a1 = capabilities(lay, "agent/1")
    assert K.plant_cmd(1) in a1.put and K.plant_cmd(2) not in a1.put and K.plant_meas(2) not in a1.sub


def test_secure_routed_hosts_equal_simulation(tmp_path):
    """--secure --agents-per-process 2 --topology routed --hosts 2: two routers with their own
    certificates and policies (router/r0, router/r1), every process a client of its group's
    router whose policy names that router only; the lockstep run equals cornet simulate."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", SCENARIO, "--secure", "--agents-per-process",
                        "2", "--topology", "routed", "--hosts", "2", "--duration", "5", "--json", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["secure"] is True and doc["rejected_control"]["total"] == 0, doc["rejected_control"]
    cfg = {p.stem: json.loads(p.read_text()[p.read_text().index("{"):]) for p in (out / "zenoh").iterdir()}
    assert cfg["router-r0"]["mode"] == "router" and cfg["host-agents-3"]["mode"] == "client"
    assert [s["id"] for s in cfg["host-agents-3"]["access_control"]["subjects"]] == ["router-r1"]
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_a_router_forging_agent_1s_out_is_refused_by_its_edge_tags(tmp_path):
    """A router member (trusted to relay: its policy lets it put on every out key) publishes
    agent 1's OUT with y = 1e3 at every step through a lockstep run: without a valid tag of
    edge 1 -> i none is used (counted "mac"), the run equals cornet simulate exactly and
    fails with exit 1 (the attack reported)."""
    run, rogue, out, logs = run_with_rogue(tmp_path, ["out"], duration=5.0, out_rate=2000.0)
    assert run.returncode == 1 and "the fleet was attacked" in run.stderr, run.stderr
    assert rogue["out_puts"] >= 1000, rogue
    doc = json.loads(run.stdout)
    rc = doc["rejected_control"]
    # refused by its tag ("mac"), or before it, by its step alone, when that step was taken
    # already ("replay": the rogue cycles over the run's steps)
    assert rc["by_reason"].get("mac", 0) > 100 and set(rc["by_reason"]) <= {"mac", "replay"}, rc
    assert set(rc["by_node"]) <= {"agent/2", "agent/3"}, rc        # who hears agent 1
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_a_router_forging_agent_1s_plant_measurements_and_commands_is_refused(tmp_path):
    """--secure --plants process with a router member putting agent 1's plant measurement
    (y = 1e3) and commands to its plant process (u = 1e3) at 2k/s each through a lockstep
    run: without a valid tag of the plant link none is used (counted "mac" at agent 1 and at
    plant/1), the run equals cornet simulate exactly and fails with exit 1 (the attack
    reported)."""
    run, rogue, out, logs = run_with_rogue(tmp_path, ["plant"], duration=5.0, out_rate=2000.0,
                                           extra=("--plants", "process"))
    assert run.returncode == 1 and "the fleet was attacked" in run.stderr, run.stderr
    assert rogue["plant_puts"] >= 1000, rogue
    doc = json.loads(run.stdout)
    rc = doc["rejected_control"]
    assert set(rc["by_reason"]) == {"mac"}, rc
    # both ends refused what reached them (a forged measurement with a step agent 1 already
    # has is dropped earlier still, as a repeat, by its step alone)
    assert rc["by_node"].get("agent/1", 0) > 100 and rc["by_node"].get("plant/1", 0) > 100, rc
    assert set(rc["by_node"]) <= {"agent/1", "plant/1"}, rc
    assert all(not p.get("lost") for p in doc["plants"].values()), doc["plants"]
    _compare(SCENARIO, out / "trajectories.npz", duration=5.0)


def test_tokens_a_router_declares_are_not_believed(tmp_path):
    """A router member declares agent 3's liveliness token and the coordinator's from before
    the start, agent 3's edge tokens once the run is past step 0 (beside agent 3's own: held
    first, a second holder of an edge key hides the PUT the barrier waits for, a stall that
    docs/security.md states), and keeps them while agent 3 is killed for good at
    1.5 s of a lockstep run (a lone Zenoh subscriber then never sees agent 3's token go:
    two sessions' tokens of one key are one token); it also replays agent 3's latest
    PROGRESS, tag and all, 100 times a second. The coordinator believes a node alive only
    with its authenticated, fresh PROGRESS (coordinator/runtime/liveness.py): it refuses
    every replay by its number, finds agent 3 silent, says it is lost, tells the fleet (a
    signed "lost"), and the others run to the end; the run reports agent 3 as the plan's
    loss and fails for the refused replays (exit 1)."""
    plan = tmp_path / "kill3.toml"
    plan.write_text('[[fault]]\nkind = "kill"\nnode = "agent/3"\nstart = 1.5\n')
    duration = 4.0
    run, rogue, out, logs = run_with_rogue(tmp_path, ["tokens"], duration=duration,
                                           extra=("--faults", str(plan), "--timeout", "1"))
    assert run.returncode == 1 and "the fleet was attacked" in run.stderr, run.stderr
    doc = json.loads(run.stdout)
    assert doc["lost_by_fault"] == [3] and doc["died"] == [], (doc["lost_by_fault"], doc["died"])
    rc = doc["rejected_control"]
    assert rogue["progress_replays"] >= 100 and set(rc["by_reason"]) == {"replay"}, (rc, rogue)
    assert rc["by_node"] == {"coordinator": rc["total"]} and rc["total"] > 0.5 * rogue["progress_replays"], rc
    K = int(round(duration / 0.01))
    assert doc["agents"]["1"]["steps"] == K and doc["agents"]["2"]["steps"] == K, doc["agents"]
    err = (logs / "coordinator.err").read_text()
    assert "agent 3 lost (silent for" in err and "no authenticated PROGRESS" in err, err
