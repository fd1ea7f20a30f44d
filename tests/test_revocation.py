"""Revocation (`cornet pki revoke DIR NODE`, shared/pki.py): a CA-signed CRL beside ca.crt
that every process's checks honour; openssl agrees. Zenoh 1.x has no CRL option, so the
runtime side is what cornet's own checks refuse (docs/security.md "Revocation")."""
import subprocess
import sys
from pathlib import Path

from shared import pki

ROOT = Path(__file__).resolve().parents[1]
FLEET = "rv1"


def cornet(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_a_revoked_certificate_is_refused_by_every_check_and_by_openssl(tmp_path):
    d = tmp_path / "ca"
    pki.init_ca(d, FLEET)
    for n in ("coordinator", "agent/1", "agent/2"):
        pki.issue(d, n)
    lost = tmp_path / "lost"                        # an agent/2 certificate handed out earlier, lost
    pki.issue(d, "agent/2", out_dir=lost)
    r = cornet("pki", "revoke", str(d), "agent/2", "--cert", str(lost / "agent-2.crt"))
    assert r.returncode == 0 and "revoked" in r.stdout, r.stderr
    r = cornet("pki", "revoke", str(d), "agent/1")
    assert r.returncode == 0, r.stderr
    assert len(pki.revoked_serials(pki.load_ca(d))) == 2
    # openssl reads the CRL and finds the certificate on it; the current agent/2 still verifies
    ok = ["openssl", "verify", "-crl_check", "-CAfile", str(d / "ca.crt"), "-CRLfile", str(d / "ca.crl")]
    v = subprocess.run([*ok, str(lost / "agent-2.crt")], capture_output=True, text=True)
    assert v.returncode != 0 and "revoked" in (v.stdout + v.stderr), v
    assert subprocess.run([*ok, str(d / "agent-2.crt")], capture_output=True).returncode == 0
    # every process refuses its own revoked certificate before it opens a session (exit 2, one line)
    r = cornet("pki", "check", str(d), "agent/1")
    assert r.returncode == 2 and "revoked" in r.stderr and "ca.crl" in r.stderr, r.stderr
    r = cornet("agent", "--id", "1", "--fleet", FLEET, "--pki", str(d), "-l", "tls/127.0.0.1:0")
    assert r.returncode == 2 and "agent-1.crt: revoked" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    # and refuses to verify signed control against a revoked coordinator certificate
    r = cornet("pki", "revoke", str(d), "coordinator")
    assert r.returncode == 0, r.stderr
    cfg = tmp_path / "a2.json5"
    cfg.write_text('{"listen": {"endpoints": ["tls/127.0.0.1:0"]}, "access_control": {"enabled": true, '
                   '"default_permission": "deny"}}')
    r = cornet("agent", "--id", "2", "--fleet", FLEET, "--pki", str(d), "-c", str(cfg))
    assert r.returncode == 2 and "coordinator.crt: revoked" in r.stderr, r.stderr
    # a CRL not signed by the fleet CA is refused, naming it
    other = tmp_path / "other"
    pki.init_ca(other, FLEET)
    pki.issue(other, "agent/1")
    pki.revoke(other, other / "agent-1.crt")
    (d / "ca.crl").write_bytes((other / "ca.crl").read_bytes())
    r = cornet("pki", "check", str(d), "agent/2")
    assert r.returncode == 2 and "ca.crl: not signed by the fleet CA" in r.stderr, r.stderr


def test_revoke_refuses_another_nodes_certificate_or_a_missing_one(tmp_path):
    d = tmp_path / "ca"
    pki.init_ca(d, FLEET)
    pki.issue(d, "agent/1")
    r = cornet("pki", "revoke", str(d), "agent/3", "--cert", str(d / "agent-1.crt"))
    assert r.returncode == 2 and "'agent/1'" in r.stderr and "'agent/3'" in r.stderr, r.stderr
    r = cornet("pki", "revoke", str(d), "agent/4")
    assert r.returncode == 2 and "agent-4.crt" in r.stderr and "not found" in r.stderr, r.stderr
    assert not (d / "ca.crl").exists()
