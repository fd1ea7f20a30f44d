"""A secure fleet on three "hosts" (network namespaces, tests/netns_util.py) with the
configs of `cornet configs` (the deploy/HOWTO.md placement: host A coordinator and leader,
B agent 1, C agents 2 and 3) and `--pki` on every process, attacked from a fourth host X
by every attacker of tests/secure_attack.py while the lockstep run goes on; the run must
still equal the simulation bit for bit (1e-12, as tests/test_netns_fleet.py argues).
"""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import netns_util as nu
from coordinator.launch.secure_config import process_config, render, tls_files
from shared import pki
from shared.keys import FleetKeys
from shared.policy import layout_of
from shared.scenario import load_scenario
from secure_attack import assert_fleet_refused, idle_edge_key
from test_secure_fleet import make_pki, scenario
from test_runtime_lockstep import _compare

ROOT = Path(__file__).resolve().parents[1]
FLEET = "sec1"              # make_pki's fleet
DURATION = 25.0

pytestmark = [pytest.mark.netns, pytest.mark.slow]     # conftest: a skip, or in CI a failure


def _hosts_toml(net, pki_dir) -> str:
    lines = [f'fleet = "{FLEET}"', f'pki_path = "{pki_dir}"']
    for h in ("A", "B", "C", "X"):
        lines += [f"[hosts.{h}]", f'address = "{net.addr[h]}"']
    lines += ["[processes]", 'coordinator = { host = "A", port = 7447 }', 'leader = { host = "A", port = 7448 }',
              '"agent/1" = { host = "B", port = 7451 }', '"agent/2" = { host = "C", port = 7452 }',
              '"agent/3" = { host = "C", port = 7453 }', '"observer/tap" = { host = "X" }',
              '"router/relay" = { host = "X" }']
    return "\n".join(lines) + "\n"


def test_secure_fleet_across_namespaces_with_cornet_configs_resists_attackers(tmp_path):
    scp = scenario(tmp_path)
    sc = load_scenario(scp)
    files = make_pki(tmp_path, sc)
    ca = files["ca"]
    for node in ("coordinator", "leader", "agent/1"):
        pki.issue(ca, node)
    bundles = tmp_path / "bundles"
    r = subprocess.run([*nu.cornet_argv(), "design", str(scp), "--bundle", str(bundles)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    K = int(round(DURATION / sc.dt))
    res, npz = tmp_path / "result.json", tmp_path / "run.npz"
    with nu.Testbed(["A", "B", "C", "X"], logdir=tmp_path / "logs") as net:
        (tmp_path / "hosts.toml").write_text(_hosts_toml(net, ca))
        cfg = tmp_path / "cfg"
        r = subprocess.run([*nu.cornet_argv(), "configs", str(scp), "--hosts", str(tmp_path / "hosts.toml"),
                            "--pki", str(ca), "--out", str(cfg)], cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        place = {"coordinator": "A", "leader": "A", "agent-1": "B", "agent-2": "C", "agent-3": "C"}
        # what each host keeps in its pki_path (deploy/HOWTO.md): the CA's and the coordinator's
        # certificates, its own nodes' files and its link keys from `cornet configs` (OUT, reports)
        for h in ("A", "B", "C"):
            d = tmp_path / f"pki-{h}"
            d.mkdir()
            own = [f"{n}.{x}" for n, hh in place.items() if hh == h for x in ("crt", "key")]
            for f in dict.fromkeys(["ca.crt", "coordinator.crt", *own]):
                shutil.copy2(ca / f, d / f)
            shutil.copy2(cfg / "keys" / h / "out-macs.key", d / "out-macs.key")
        z = {n: ["-c", str(cfg / f"{n}.json5"), "--pki", str(tmp_path / f"pki-{place[n]}")] for n in place}
        eps = [f"tls/{net.addr[h]}:{nu.port_of(n)}" for n, h in place.items()]
        # the witness next to the attacker on host X, with agent 3's own policy
        listen = f"tls/{net.addr['X']}:7460"
        layout = layout_of(sc, FLEET, observers=("tap",), routers=("relay",))
        (tmp_path / "witness.json5").write_text(render(process_config(
            layout, "agent/3", [], [listen], tls_files(ca, "agent/3"), gossip=False), "witness"))
        spec = {"fleet": FLEET, "endpoints": eps, "seconds": 60, "K": K, "pki": str(ca),
                "other": str(files["other"]), "expired": str(files["expired"]), "attacker_listen": listen,
                "witness_config": str(tmp_path / "witness.json5"), "stop_file": str(tmp_path / "stop")}
        (tmp_path / "spec.json").write_text(json.dumps(spec))
        net.run_in("X", [sys.executable, str(ROOT / "tests/secure_attack.py"), str(tmp_path / "spec.json")],
                   log="attack", cwd=ROOT)
        procs = nu.start_fleet(
            net, scp, place, z, fleet=FLEET,
            coordinator_args=["--duration", str(DURATION), "--bundle-dir", str(bundles), "--result", str(res),
                              "--save", str(npz), "--wait", "20"],
            node_args={"leader": ["--bundle", str(bundles / "leader.bundle")]}, cwd=ROOT)
        co = procs["coordinator"]
        co.wait(timeout=90)
        (tmp_path / "stop").touch()
        rcs = net.wait_all(30)
        assert all(rc == 0 for rc in rcs.values()), f"exit statuses {rcs}\n{net.logs()}"
        obs = json.loads(net.log("attack", "out"))
    doc = json.loads(res.read_text())
    assert doc["secure"] is True and doc["steps"] == K and doc["died"] == [], doc
    _compare(str(scp), npz, duration=DURATION)
    reasons = {}
    for a in doc["agents"].values():
        assert a["steps"] == K and a["timeouts"] == 0 and a["stale"] == 0, a
        for rsn, n in a["invalid_by_reason"].items():
            reasons[rsn] = reasons.get(rsn, 0) + n
    assert reasons.get("signature", 0) > 0 and reasons.get("replay", 0) > 0, reasons
    # the relay's forged OUT of agent 1, refused by the tags of the deployment's link keys
    # (or before the tag by a step already taken: "replay")
    assert reasons.get("mac", 0) > 0 and set(reasons) <= {"signature", "replay", "mac"}, \
        reasons
    for name in ("nocert", "plain", "other", "expired"):
        assert obs[name] == {"peers": 0, "samples": 0, "tokens": 0}, (name, obs[name])
    assert_fleet_refused(obs["tls_probes"])
    assert obs["agent2"]["clock_received"] > 0 and obs["agent2"]["bundle_queries_answered"] == 0, obs
    assert obs["observer"]["telemetry"] > 0 and obs["observer"]["clock"] == 0 and obs["observer"]["assign"] == 0
    k = FleetKeys(FLEET)
    w = obs["witness"]
    assert idle_edge_key(k, 1, 2) in w["tokens"] and k.alive("agent", 1) not in w["tokens"], w
    assert w["out1"] == 0 and w["assign3"] == 0 and w["clock"] == 0 and w["bundle_replies"] == 0, w
