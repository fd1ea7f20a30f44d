"""`cornet pki` (shared/pki.py): a fleet CA and node certificates that openssl verifies,
keys 0600 and never half-written, and every bad file refused with one message naming it
(exit 2), before anything uses it."""
import datetime as dt
import os
import shutil
import stat
import subprocess

import pytest

from shared import pki
from coordinator.cli import main as cli


@pytest.fixture(scope="module")
def ca_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    assert cli(["pki", "init", str(d), "--fleet", "f1"]) == 0
    for node in ("coordinator", "leader", "agent/1", "agent/2", "observer/viewer"):
        assert cli(["pki", "issue", str(d), node, "--days", "30"]) == 0
    return d


def test_files_keys_0600_and_common_names_say_fleet_and_node(ca_dir):
    for stem in ("ca", "coordinator", "leader", "agent-1", "agent-2", "observer-viewer"):
        assert stat.S_IMODE(os.stat(ca_dir / f"{stem}.key").st_mode) == 0o600, stem
        assert (ca_dir / f"{stem}.crt").exists()
    assert not [p for p in ca_dir.iterdir() if p.name.startswith(".")]      # no temporary file left
    ident = pki.load_node(ca_dir, "agent/2", fleet="f1")
    assert ident.common_name == "cornet/f1/agent/2"
    # --days 30: valid for 30 days, within the 5 minutes of back-dating for clock skew
    span = ident.cert.not_valid_after_utc - ident.cert.not_valid_before_utc
    assert abs(span - dt.timedelta(days=30, minutes=5)) < dt.timedelta(seconds=5)


def test_certificates_verify_with_openssl(ca_dir):
    # docs/security.md: certificates openssl verifies; openssl is part of the machine (no skip)
    assert shutil.which("openssl"), "openssl is not installed: the certificates cannot be checked by it"
    r = subprocess.run(["openssl", "verify", "-CAfile", str(ca_dir / "ca.crt"),
                        *(str(ca_dir / f"{s}.crt") for s in ("coordinator", "leader", "agent-1", "observer-viewer"))],
                       capture_output=True, text=True, timeout=20)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(": OK") == 4


def _err(capsys, argv):
    rc = cli(argv)
    return rc, capsys.readouterr().err


def test_existing_ca_is_not_replaced(ca_dir, capsys):
    before = (ca_dir / "ca.key").read_bytes()
    rc, err = _err(capsys, ["pki", "init", str(ca_dir), "--fleet", "f1"])
    assert rc == 2 and "ca.key" in err and "already exists" in err
    assert (ca_dir / "ca.key").read_bytes() == before


@pytest.mark.parametrize("node", ["agent/0", "agent/x", "robot", "observer/", "host/a/b"])
def test_bad_node_name_is_refused(ca_dir, capsys, node):
    rc, err = _err(capsys, ["pki", "issue", str(ca_dir), node])
    assert rc == 2 and repr(node) in err


def test_missing_unreadable_or_foreign_files_name_the_file_and_reason(ca_dir, tmp_path, capsys):
    d = tmp_path / "d"
    shutil.copytree(ca_dir, d)
    (d / "leader.key").unlink()
    rc, err = _err(capsys, ["pki", "check", str(d), "leader"])
    assert rc == 2 and "leader.key" in err and "not found" in err
    (d / "leader.key").mkdir()                                   # unreadable as a file
    rc, err = _err(capsys, ["pki", "check", str(d), "leader"])
    assert rc == 2 and "leader.key" in err and "cannot read" in err
    # a certificate of another CA, of the same fleet name
    other = tmp_path / "other"
    pki.init_ca(other, "f1")
    pki.issue(other, "agent/1")
    shutil.copy(other / "agent-1.crt", d / "agent-1.crt")
    rc, err = _err(capsys, ["pki", "check", str(d), "agent/1"])
    assert rc == 2 and "agent-1.crt" in err and "not issued by the fleet CA" in err
    # the key of another node
    shutil.copy(ca_dir / "agent-1.crt", d / "agent-1.crt")
    shutil.copy(ca_dir / "agent-2.key", d / "agent-1.key")
    rc, err = _err(capsys, ["pki", "check", str(d), "agent/1"])
    assert rc == 2 and "agent-1.key" in err and "does not belong" in err
    # the certificate of another node under this node's name
    shutil.copy(ca_dir / "agent-2.crt", d / "agent-1.crt")
    rc, err = _err(capsys, ["pki", "check", str(d), "agent/1"])
    assert rc == 2 and "agent-1.crt" in err and "'agent/2'" in err


def test_wrong_fleet_and_expired_certificates_are_refused(ca_dir, tmp_path, capsys):
    with pytest.raises(Exception) as e:
        pki.load_node(ca_dir, "agent/1", fleet="f2")
    assert "fleet 'f1'" in str(e.value) and "ca.crt" in str(e.value)
    d = tmp_path / "d"
    shutil.copytree(ca_dir, d)
    now = dt.datetime.now(dt.timezone.utc)
    pki.issue(d, "observer/old", not_before=now - dt.timedelta(days=3), not_after=now - dt.timedelta(days=1))
    rc, err = _err(capsys, ["pki", "check", str(d), "observer/old"])
    assert rc == 2 and "observer-old.crt" in err and "expired" in err
