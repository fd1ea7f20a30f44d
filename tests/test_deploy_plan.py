"""`cornet plan --deploy HOSTS.toml --out DIR [--pki DIR]`: the launch plan placed on real
hosts, one directory per host (coordinator/launch/deploy.py). The commands are the plan's (each
parsed by its node's own parser), the Zenoh configs are those `cornet configs` writes for
the same hosts file, and a host receives only its own nodes' keys."""
from __future__ import annotations

import json
import shlex
import stat
from pathlib import Path

from coordinator.cli import main as cli
from shared import out_mac
from test_launch_plan import _node_parser

from test_configs import HOSTS, SCEN

ROOT = Path(__file__).resolve().parents[1]
PLACES = {"coordinator": ("A", "192.0.2.1:7447"), "leader": ("A", "192.0.2.1:7448"), "agent/1": ("B", "192.0.2.2:7451"),
          "agent/2": ("C", "192.0.2.3:7452"), "agent/3": ("C", "192.0.2.3:7453")}


def _json(path: Path) -> dict:
    text = path.read_text()
    return json.loads(text[text.index("{"):])


def _commands(host_dir: Path) -> list[list[str]]:
    lines = [ln for ln in (host_dir / "commands.sh").read_text().splitlines() if ln.startswith("/")]
    return [shlex.split(ln.rstrip(" &")) for ln in lines]


def test_plain_deployment_places_the_plan_on_its_hosts(tmp_path):
    out = tmp_path / "dep"
    assert cli(["plan", str(SCEN), "--run-mode", "realtime", "--deploy", str(HOSTS), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["A", "B", "C"]
    order = []
    for host in ("A", "B", "C"):
        for argv in _commands(out / host):
            role = argv[1]
            args = _node_parser(role).parse_args(argv[2:])          # what that node's own parser takes
            node = "coordinator" if role == "coordinator" else "leader" if role == "leader" else f"agent/{args.id}"
            assert PLACES[node][0] == host, f"{node} runs on {host}"
            assert args.fleet == "example1" and args.run_mode == "realtime" and args.pki is None
            stem = node.replace("/", "-")
            assert args.config == f"/etc/cornet/zenoh/{stem}.json5"
            conf = _json(out / host / "zenoh" / f"{stem}.json5")
            assert conf["listen"]["endpoints"] == [f"tcp/{PLACES[node][1]}"]
            order.append((node, conf["connect"]["endpoints"]))
            unit = (out / host / "systemd" / f"cornet-{stem}.service").read_text()
            assert f"ExecStart={' '.join(shlex.quote(a) for a in argv)}\n" in unit
            if role == "coordinator":
                assert args.bundle_dir is None, "a deployed coordinator designs the fleet itself"
            if role in ("agent", "leader"):
                assert args.bundle is None, "agents ask the coordinator's queryable"
    # each pair dialed by one side only: every process dials exactly the ones placed before it
    seen = []
    for node, dial in sorted(order, key=lambda t: list(PLACES).index(t[0])):
        assert dial == [f"tcp/{PLACES[n][1]}" for n in seen], (node, dial)
        seen.append(node)
    assert "observer-viewer.json5" in {p.name for p in (out / "A" / "zenoh").iterdir()}


def test_secure_deployment_gives_each_host_its_own_keys_and_the_configs_cornet_configs_writes(tmp_path, example1_pki):
    pki_dir = example1_pki
    out, ref = tmp_path / "dep", tmp_path / "configs"
    assert cli(["plan", str(SCEN), "--deploy", str(HOSTS), "--pki", str(pki_dir), "--out", str(out)]) == 0
    assert cli(["configs", str(SCEN), "--hosts", str(HOSTS), "--pki", str(pki_dir), "--out", str(ref)]) == 0
    hosts = {"A": ("coordinator", "leader", "observer/viewer"), "B": ("agent/1",), "C": ("agent/2", "agent/3")}
    for host, nodes in hosts.items():
        stems = [n.replace("/", "-") for n in nodes]
        for s in stems:
            assert (out / host / "zenoh" / f"{s}.json5").read_text() == (ref / f"{s}.json5").read_text()
        keys = sorted(p.name for p in (out / host / "pki").iterdir())
        assert keys == sorted({"ca.crt", "coordinator.crt", "out-macs.key"} | {f"{s}.crt" for s in stems}
                              | {f"{s}.key" for s in stems})
        send, recv = out_mac.load_keys(out / host / "pki" / "out-macs.key")   # OUT keys of its own nodes only
        ids = {0 if n == "leader" else int(n.split("/")[1]) for n in nodes if n == "leader" or n.startswith("agent/")}
        assert set(send) == ids and set(recv) <= ids, (host, send.keys(), recv.keys())
        reports = out_mac.load_link_keys(out / host / "pki" / "out-macs.key", "progress")
        assert set(reports) == ({0, 1, 2, 3} if "coordinator" in nodes else ids), (host, reports.keys())
        for k in (out / host / "pki").glob("*.key"):
            assert stat.S_IMODE(k.stat().st_mode) == 0o600
        for argv in _commands(out / host):
            args = _node_parser(argv[1]).parse_args(argv[2:])
            assert args.pki == "/etc/cornet/pki"
            assert args.run_id == "paper-example-1-example1", "signatures cover the run id: every process knows it"


def test_what_cannot_be_deployed_is_refused_by_name(tmp_path, capsys):
    plan = tmp_path / "faults.toml"
    plan.write_text('[[fault]]\nkind = "kill"\nnode = "agent/2"\nstart = 1.0\n')
    for extra, needle in ((["--agents-per-process", "2"], "one process per agent"),
                          (["--faults", str(plan)], "launcher"), (["--secure"], "--pki DIR")):
        rc = cli(["plan", str(SCEN), "--deploy", str(HOSTS), "--out", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "o").exists(), needle


def test_the_shipped_deployment_is_what_the_plan_generates(tmp_path):
    """deploy/generated/ (deploy/HOWTO.md) is regenerated, not edited: the same command gives
    the same files."""
    out = tmp_path / "dep"
    assert cli(["plan", str(SCEN), "--run-mode", "realtime", "--deploy", str(HOSTS), "--out", str(out)]) == 0
    shipped = ROOT / "deploy" / "generated"
    got = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    want = {p.relative_to(shipped): p.read_bytes() for p in shipped.rglob("*") if p.is_file()}
    assert got.keys() == want.keys()
    stale = [str(k) for k in got if got[k] != want[k]]
    assert not stale, f"deploy/generated/ is stale, regenerate it: {stale}"
