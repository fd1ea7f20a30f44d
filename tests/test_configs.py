"""`cornet configs`: one JSON5 per process from a hosts file, every endpoint tls/, each
config carrying its own node's certificate and policy; bad input refused with one message
(exit 2) and nothing written."""
import json
import shutil
import stat
from pathlib import Path

import pytest
import zenoh

from coordinator.cli import main as cli
from shared import out_mac

ROOT = Path(__file__).resolve().parents[1]
HOSTS = ROOT / "deploy/secure/hosts.toml"
SCEN = ROOT / "scenarios/paper-example-1.toml"
NODES = ("coordinator", "leader", "agent/1", "agent/2", "agent/3", "observer/viewer")


@pytest.fixture(scope="module")
def pki_dir(example1_pki):
    return example1_pki


def _doc(path):
    text = path.read_text()
    return json.loads(text[text.index("{"):])


def test_every_process_gets_a_tls_config_with_its_own_node_and_policy(pki_dir, tmp_path):
    out = tmp_path / "out"
    assert cli(["configs", str(SCEN), "--hosts", str(HOSTS), "--pki", str(pki_dir), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.json5")) == sorted(f"{n.replace('/', '-')}.json5" for n in NODES)
    # each host's link keys (OUT edges, reports; shared/out_mac.py), 0600, its own processes' only
    keys = {p.parent.name: p for p in out.glob("keys/*/out-macs.key")}
    assert set(keys) == {"A", "B", "C"} and all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in keys.values())
    assert set(out_mac.load_keys(keys["B"])[0]) == {1} and set(out_mac.load_link_keys(keys["B"], "progress")) == {1}
    dialed = {}
    for n in NODES:
        p = out / f"{n.replace('/', '-')}.json5"
        doc = _doc(p)
        zenoh.Config.from_file(str(p))                      # Zenoh itself accepts the file
        tls = doc["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True and tls["listen_certificate"].endswith(f"/{n.replace('/', '-')}.crt")
        assert tls["root_ca_certificate"] == "/etc/cornet/pki/ca.crt"
        eps = doc["listen"]["endpoints"] + doc["connect"]["endpoints"]
        assert eps and all(e.startswith("tls/") for e in eps), eps
        acl = doc["access_control"]
        assert acl["enabled"] is True and acl["default_permission"] == "deny"
        assert f"cornet/example1/{n}" not in [c for s in acl["subjects"] for c in s["cert_common_names"]]
        dialed[n] = doc["connect"]["endpoints"]
    # one dialer per pair: agent 3 dials the four before it, the coordinator nobody, the
    # observer everyone (5 listeners)
    assert len(dialed["agent/3"]) == 4 and dialed["coordinator"] == [] and len(dialed["observer/viewer"]) == 5


def _fails(capsys, argv, out):
    rc = cli(argv)
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists(), err
    return err


def test_bad_certificate_or_hosts_file_is_refused_and_nothing_written(pki_dir, tmp_path, capsys):
    out = tmp_path / "out"
    d = tmp_path / "pki"
    shutil.copytree(pki_dir, d)
    (d / "agent-3.key").unlink()
    err = _fails(capsys, ["configs", str(SCEN), "--hosts", str(HOSTS), "--pki", str(d), "--out", str(out)], out)
    assert "agent-3.key" in err and "not found" in err
    shutil.copy(pki_dir / "agent-3.key", d / "agent-3.key")
    shutil.copy(pki_dir / "agent-1.crt", d / "agent-3.crt")
    err = _fails(capsys, ["configs", str(SCEN), "--hosts", str(HOSTS), "--pki", str(d), "--out", str(out)], out)
    assert "agent-3.crt" in err and "'agent/1'" in err
    bad = tmp_path / "hosts.toml"
    bad.write_text(HOSTS.read_text().replace('"agent/3" = { host = "C", port = 7453 }\n', ""))
    err = _fails(capsys, ["configs", str(SCEN), "--hosts", str(bad), "--pki", str(pki_dir), "--out", str(out)], out)
    assert "agent/3" in err
    bad.write_text(HOSTS.read_text().replace("port = 7453", "port = 7452"))
    err = _fails(capsys, ["configs", str(SCEN), "--hosts", str(bad), "--pki", str(pki_dir), "--out", str(out)], out)
    assert "port 7452" in err
    bad.write_text(HOSTS.read_text().replace('fleet = "example1"', 'fleet = "other"'))
    err = _fails(capsys, ["configs", str(SCEN), "--hosts", str(bad), "--pki", str(pki_dir), "--out", str(out)], out)
    assert "ca.crt" in err and "'other'" in err


def test_shipped_secure_configs_are_what_cornet_configs_generates(pki_dir, tmp_path):
    """deploy/secure/zenoh/*.json5 (the how-to's example) have not drifted from the generator."""
    out = tmp_path / "out"
    assert cli(["configs", str(SCEN), "--hosts", str(HOSTS), "--pki", str(pki_dir), "--out", str(out)]) == 0
    shipped = ROOT / "deploy/secure/zenoh"
    assert sorted(p.name for p in shipped.iterdir()) == sorted(p.name for p in out.glob("*.json5"))
    for p in out.glob("*.json5"):
        assert _doc(shipped / p.name) == _doc(p), p.name
