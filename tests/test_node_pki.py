"""Least privilege per process (shared/node_pki.py): a node's pki directory holds the CA
certificate, the coordinator's certificate and its own certificate and key, nothing else;
the keys are moved (one copy each) and removed at the end."""
import os

import pytest

from shared import pki
from shared.node_pki import node_files, node_pki_dir, private_keys, remove_keys


def test_node_files_are_the_ca_the_coordinator_and_its_own():
    assert node_files("agent/3") == ("ca.crt", "coordinator.crt", "agent-3.crt", "agent-3.key")
    assert node_files("coordinator") == ("ca.crt", "coordinator.crt", "coordinator.key")


def test_each_node_directory_holds_only_its_own_key_and_verifies(tmp_path):
    d = tmp_path / "pki"
    pki.init_ca(d, "f1")
    nodes = ("coordinator", "leader", "agent/1", "agent/2")
    for n in nodes:
        pki.issue(d, n)
    pki.ca_key_path(d).unlink()
    dirs = {n: node_pki_dir(d, n, d / pki.file_stem(n)) for n in nodes}
    for n, nd in dirs.items():
        assert sorted(p.name for p in nd.iterdir()) == sorted(node_files(n))
        assert private_keys(nd) == [pki.key_path(nd, n)]
        assert oct(os.stat(pki.key_path(nd, n)).st_mode & 0o777) == "0o600"
        pki.load_node(nd, n, "f1")                                   # its own files verify
        pki.load_node(nd, "coordinator", "f1", with_key=False)       # and what it verifies against
    assert list(d.glob("*.key")) == []                # the issuing directory kept no key
    with pytest.raises(FileExistsError):
        node_pki_dir(d, "agent/1", dirs["agent/2"])
    assert len(remove_keys(d)) == len(nodes) and private_keys(d) == []


def test_the_revocation_list_travels_with_the_ca_certificate(tmp_path):
    d = tmp_path / "pki"
    pki.init_ca(d, "f1")
    for n in ("coordinator", "agent/1", "agent/2"):
        pki.issue(d, n)
    pki.revoke(d, pki.cert_path(d, "agent/2"))
    nd = node_pki_dir(d, "agent/1", d / "agent-1")
    assert sorted(p.name for p in nd.iterdir()) == sorted(node_files("agent/1") + ("ca.crl",))
    pki.load_node(nd, "agent/1", "f1")
    with pytest.raises(pki.ScenarioError, match="revoked"):
        pki.load_node(node_pki_dir(d, "agent/2", d / "agent-2"), "agent/2", "f1")
