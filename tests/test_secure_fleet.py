"""A secure fleet on loopback (`cornet run --secure`, docs/security.md), attacked while a
lockstep run goes on; the run must still equal the simulation bit for bit.

One fleet, every attacker of tests/secure_attack.py at once: no certificate, plain TCP,
another CA, an expired certificate, a valid agent/2 certificate acting as agent 1 and as
the coordinator, an observer that tries to publish, and a relay (a router certificate,
trusted to relay but not to command) that replays, re-targets and forges signed ASSIGN
and CLOCK. The scenario is Example 1 with agent 3 also hearing agent 1 in g3, so that a
forged output of agent 1 would reach a node whose policy names agent 2 (agent 2 itself
refuses everything from a second holder of its own name).
"""
import datetime as dt
import json
import subprocess
import sys
import time
from pathlib import Path


from coordinator.launch.secure_config import process_config, render, tls_files
from secure_attack import assert_fleet_refused, idle_edge_key
from scenario_util import example_doc, write
from shared import pki
from shared.keys import FleetKeys
from shared.node_pki import node_files, private_keys
from shared.policy import layout_of
from shared.scenario import load_scenario
from test_runtime_lockstep import _compare
from zenoh_util import free_port

ROOT = Path(__file__).resolve().parents[1]
FLEET = "sec1"
DURATION = 25.0          # 2500 lockstep steps (g1, g2, g3 where agent 3 hears agent 1, g0, g1): seconds of attacks
MEMBERS = ("observer/tap", "router/relay")


def cornet(*args, timeout=60, **kw):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, **kw)


def scenario(tmp_path) -> Path:
    doc = example_doc(1)
    for g in doc["graph"]:
        if g["name"] == "g3":
            g["edges"] = g["edges"] + [[1, 3]]
    return write(tmp_path, doc, "secure-example.toml")


def make_pki(tmp_path: Path, sc) -> dict:
    ca = tmp_path / "ca"
    pki.init_ca(ca, FLEET)
    for node in ("agent/2", "agent/3", "observer/tap", "router/relay"):
        pki.issue(ca, node)
    exp = tmp_path / "expired"
    exp.mkdir()
    (exp / "ca.crt").write_bytes((ca / "ca.crt").read_bytes())
    now = dt.datetime.now(dt.timezone.utc)
    pki.issue(ca, "agent/2", not_before=now - dt.timedelta(days=2), not_after=now - dt.timedelta(hours=1),
              out_dir=exp)
    other = tmp_path / "other"
    pki.init_ca(other, FLEET)
    pki.issue(other, "agent/1")
    listen = f"tls/127.0.0.1:{free_port()}"
    layout = layout_of(sc, FLEET, observers=("tap",), routers=("relay",))
    witness = tmp_path / "witness.json5"
    witness.write_text(render(process_config(layout, "agent/3", [], [listen], tls_files(ca, "agent/3"),
                                             gossip=False), "test witness: agent/3 policy"))
    return {"ca": ca, "expired": exp, "other": other, "listen": listen, "witness": witness}


def wait_configs(out: Path, nodes, proc, timeout=30.0) -> list[str]:
    t = time.monotonic() + timeout
    paths = [out / "zenoh" / f"{pki.file_stem(n)}.json5" for n in nodes]
    while not all(p.exists() for p in paths):
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < t, "the run wrote no configs"
        time.sleep(0.05)
    eps = []
    for p in paths:
        text = p.read_text()
        eps += json.loads(text[text.index("{"):])["listen"]["endpoints"]
    return eps


def test_secure_lockstep_run_resists_every_attacker_and_equals_simulation(tmp_path):
    scp = scenario(tmp_path)
    sc = load_scenario(scp)
    files = make_pki(tmp_path, sc)
    out = tmp_path / "run"
    K = int(round(DURATION / sc.dt))
    run = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", str(scp), "--secure", "--ca",
                            str(files["ca"]), "--fleet", FLEET, *sum((["--member", m] for m in MEMBERS), []),
                            "--out", str(out), "--json", "--duration", str(DURATION), "--bundles", "zenoh"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    attack = None
    try:
        nodes = ["coordinator", "leader"] + [f"agent/{i}" for i in sc.agent_ids]
        eps = wait_configs(out, nodes, run)
        # least privilege: each process's directory holds the CA's and the coordinator's
        # certificates and its own certificate and key, nothing else; no key elsewhere
        for n in nodes + list(MEMBERS) + ["host/injector"]:
            nd = out / "pki" / pki.file_stem(n)
            if nd.exists():
                # the link keys (shared/out_mac.py): OUT edges and reports; the coordinator's reports
                edge_keys = ("out-macs.key",) if n in ("leader", "coordinator") or n.startswith("agent/") else ()
                assert sorted(p.name for p in nd.iterdir()) == sorted(node_files(n) + edge_keys), n
            else:
                assert n == "host/injector", n          # only with a fault plan or a live status
        # certificates of a --ca run live hours (--cert-hours, default 12), not the CA's year
        cert = pki.load_node(out / "pki" / "agent-1", "agent/1", FLEET, with_key=False).cert
        left = cert.not_valid_after_utc - dt.datetime.now(dt.timezone.utc)
        assert dt.timedelta(hours=11.9) < left <= dt.timedelta(hours=12), left
        assert {p.relative_to(out / "pki").parts[0] for p in private_keys(out / "pki")} == \
            {pki.file_stem(n) for n in nodes + list(MEMBERS)}
        spec = {"fleet": FLEET, "endpoints": eps, "seconds": 60, "K": K, "pki": str(files["ca"]),
                "other": str(files["other"]), "expired": str(files["expired"]),
                "attacker_listen": files["listen"], "witness_config": str(files["witness"]),
                "stop_file": str(tmp_path / "stop")}
        (tmp_path / "spec.json").write_text(json.dumps(spec))
        attack = subprocess.Popen([sys.executable, str(ROOT / "tests/secure_attack.py"), str(tmp_path / "spec.json")],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        stdout, stderr = run.communicate(timeout=120)
        (tmp_path / "stop").touch()
        a_out, a_err = attack.communicate(timeout=30)
    finally:
        for p in (run, attack):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    # the relay's forgeries and replays are an attack the run reports: exit 1, the counts in
    # the summary (coordinator/launch/attack_report.py), the run complete and equal to the simulation
    assert run.returncode == 1 and "the fleet was attacked" in stderr, stderr
    assert attack.returncode == 0, a_err
    doc, obs = json.loads(stdout), json.loads(a_out)
    assert doc["rejected_control"]["total"] > 10
    assert set(doc["rejected_control"]["by_reason"]) <= {"signature", "replay", "mac"}, doc["rejected_control"]
    assert doc["secure"] is True and doc["steps"] == K
    # the run: every step executed, nothing forged used, and equal to the simulation
    _compare(str(scp), out / "trajectories.npz", duration=DURATION)
    reasons = {}
    for a in doc["agents"].values():
        assert a["steps"] == K and a["timeouts"] == 0 and a["stale"] == 0, a
        for r, n in a["invalid_by_reason"].items():
            reasons[r] = reasons.get(r, 0) + n
    # the relay's forgeries and replays reached the receivers and were rejected, counted;
    # nothing of the other attackers arrived at all (it would show as unsigned, decode, ... or
    # as a difference from the simulation; the witness below shows the policy at work)
    assert reasons.get("signature", 0) > 0 and reasons.get("replay", 0) > 0, reasons
    # the relay's forged OUT of agent 1 (a router may put on every out key): refused by its
    # tag ("mac"), or before it by its step alone when that step was taken already
    # ("replay": agent/node.py SeenSteps, cheapest first)
    assert reasons.get("mac", 0) > 0 and obs["sent"]["relay_out1"] > 20, (reasons, obs["sent"])
    assert set(reasons) <= {"signature", "replay", "mac"}, reasons
    assert obs["sent"]["out1"] > 20 and obs["sent"]["replay"] > 0 and obs["relay"]["replayed"] > 0, obs
    for name in ("nocert", "plain", "other", "expired"):
        assert obs[name] == {"peers": 0, "samples": 0, "tokens": 0}, (name, obs[name])
    assert_fleet_refused(obs["tls_probes"])
    # agent/2: connected and served what agent 2 may receive (the clock), never asked for a bundle
    assert obs["agent2"]["peers"] >= 1 and obs["agent2"]["clock_received"] > 0, obs["agent2"]
    assert obs["agent2"]["bundle_queries_answered"] == 0, obs["agent2"]
    # observer: telemetry yes, control no
    assert obs["observer"]["telemetry"] > 0 and obs["observer"]["clock"] == 0 and obs["observer"]["assign"] == 0
    # the witness (agent 3's own policy) next to the agent/2 attacker: agent 2's own tokens
    # arrive (the link works), agent 1's do not; no forged out, assign, clock or bundle
    K_ = FleetKeys(FLEET)
    w = obs["witness"]
    assert w["peers"] == 1, w
    assert idle_edge_key(K_, 1, 2) in w["tokens"], w
    assert K_.alive("agent", 1) not in w["tokens"] and idle_edge_key(K_, 2, 1) not in w["tokens"], w
    assert w["out1"] == 0 and w["assign3"] == 0 and w["clock"] == 0 and w["bundle_replies"] == 0, w
    # the run's private keys are gone when it ends, and it says so
    assert private_keys(out) == [] and "removed the run's" in stderr, stderr


def test_bad_ca_or_fleet_is_one_message_exit_2_and_nothing_started(tmp_path):
    ca = tmp_path / "ca"
    pki.init_ca(ca, FLEET)
    scp = ROOT / "scenarios/paper-example-1.toml"
    r = cornet("run", str(scp), "--secure", "--ca", str(ca), "--fleet", "otherfleet", "--out", str(tmp_path / "o1"))
    assert r.returncode == 2 and "ca.crt" in r.stderr and "'otherfleet'" in r.stderr, r.stderr
    (ca / "ca.key").unlink()
    r = cornet("run", str(scp), "--secure", "--ca", str(ca), "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "ca.key" in r.stderr and "not found" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    r = cornet("run", str(scp), "--secure", "--cert-hours", "0.1", "--out", str(tmp_path / "o3"))
    assert r.returncode == 2 and "--cert-hours 0.1" in r.stderr and "expire before the run ends" in r.stderr, r.stderr
    for o in ("o1", "o2", "o3"):
        assert not (tmp_path / o / "zenoh").exists() and not (tmp_path / o / "summary.json").exists()


def test_a_process_refuses_a_bad_key_or_a_plain_config_before_it_starts(tmp_path):
    d = tmp_path / "pki"
    pki.init_ca(d, FLEET)
    for n in ("coordinator", "agent/1"):
        pki.issue(d, n)
    (d / "agent-1.key").write_text("not a key")
    r = cornet("agent", "--id", "1", "--fleet", FLEET, "--pki", str(d), "-l", "tls/127.0.0.1:0", timeout=30)
    assert r.returncode == 2 and "agent-1.key" in r.stderr and "PEM" in r.stderr, r.stderr
    pki.issue(d, "agent/1")
    r = cornet("agent", "--id", "1", "--fleet", FLEET, "--pki", str(d), "-l", "tcp/127.0.0.1:0", timeout=30)
    assert r.returncode == 2 and "tcp/127.0.0.1:0" in r.stderr and "tls/" in r.stderr, r.stderr
    r = cornet("agent", "--id", "1", "--fleet", "f2", "--pki", str(d), "-l", "tls/127.0.0.1:0", timeout=30)
    assert r.returncode == 2 and "ca.crt" in r.stderr and "'f2'" in r.stderr, r.stderr
