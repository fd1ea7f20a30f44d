"""The fleet policy (shared/policy.py): capabilities derived from the key layout, and the
per-process Zenoh ACL that enforces them. Checked with Zenoh's own key-expression
inclusion, which is how its access control matches a message against a rule."""
import json

import pytest
import zenoh

from shared import policy
from shared.keys import FleetKeys
from shared.scenario import load_scenario

K = FleetKeys("f")
LAYOUT = policy.FleetLayout("f", (1, 2, 3), {1: (0,), 2: (1, 3), 3: (0, 2)}, observers=("viewer",))


def _allows(acl, subject_node, flow, message, key):
    """Does `acl` let `subject_node` (a peer) pass `message` on `key` in `flow`?"""
    sid = subject_node.replace("/", "-")
    pol = [p for p in acl["policies"] if sid in p["subjects"]]
    rules = {r["id"]: r for r in acl["rules"]}
    for p in pol:
        for rid in p["rules"]:
            r = rules[rid]
            if flow in r["flows"] and message in r["messages"] and any(
                    zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]):
                return True
    return False


def test_hears_follows_every_graph_of_the_scenario():
    # Example 1's graphs as [source, receiver] edges: g1 (0,1) (2,1) (1,2) (2,3); g2 (0,1)
    # (1,2) (3,2) (2,3); g3 (0,1) (1,2) (2,3); g0 none
    sc = load_scenario("scenarios/paper-example-1.toml")
    assert policy.hears_from_scenario(sc) == {1: (0, 2), 2: (1, 3), 3: (2,)}


def test_agent_capabilities_are_its_own_keys():
    c = policy.capabilities(LAYOUT, "agent/2")
    assert set(c.put) == {K.out(2), K.telemetry(2), K.progress(2), K.report(2)}
    assert set(c.sub) == {K.out(1), K.out(3), K.assign(2), K.clock}
    assert c.query == (K.bundle(2),) and c.queryable == ()
    assert K.alive("agent", 2) in c.token


FORBIDDEN_FOR_AGENT2 = [("put", K.out(1)), ("put", K.assign(1)), ("put", K.assign(2)), ("put", K.clock),
                        ("put", K.telemetry(1)), ("declare_queryable", K.bundle(1)), ("reply", K.bundle(2)),
                        ("liveliness_token", K.alive("agent", 1)), ("liveliness_token", K.alive("coordinator")),
                        ("liveliness_token", K.edge_token(2, 1, 0)), ("declare_subscriber", K.assign(1)),
                        ("query", K.bundle(1))]


@pytest.mark.parametrize("receiver", ["coordinator", "leader", "agent/1", "agent/3", "observer/viewer"])
def test_agent2_cannot_act_as_agent1_or_the_coordinator_at_any_receiver(receiver):
    acl = policy.acl_config(LAYOUT, receiver)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    for message, key in FORBIDDEN_FOR_AGENT2:
        assert not _allows(acl, "agent/2", "ingress", message, key), (receiver, message, key)
    if receiver in ("agent/1", "agent/3", "coordinator"):
        assert _allows(acl, "agent/2", "ingress", "put", K.out(2))
        assert _allows(acl, "agent/2", "ingress", "liveliness_token", K.alive("agent", 2))


def test_only_the_coordinator_puts_assign_and_clock_and_serves_bundles():
    for receiver in LAYOUT.nodes:
        acl = policy.acl_config(LAYOUT, receiver)
        for peer in LAYOUT.nodes:
            if peer == receiver:
                continue
            for message, key in [("put", K.assign(1)), ("put", K.clock), ("reply", K.bundle(1)),
                                 ("declare_queryable", K.bundle(0))]:
                assert _allows(acl, peer, "ingress", message, key) == (peer == "coordinator"), \
                    (receiver, peer, message, key)


def test_observer_receives_telemetry_and_may_send_nothing_but_that_subscription():
    for receiver in ("coordinator", "leader", "agent/1"):
        acl = policy.acl_config(LAYOUT, receiver)
        assert _allows(acl, "observer/viewer", "ingress", "declare_subscriber", K.telemetry_all)
        for message in ("put", "liveliness_token", "query", "declare_queryable", "reply"):
            assert not _allows(acl, "observer/viewer", "ingress", message, "cornet/f/**"), (receiver, message)
        assert not _allows(acl, "observer/viewer", "ingress", "declare_subscriber", K.clock)
        assert not _allows(acl, "observer/viewer", "egress", "put", K.clock)
        assert not _allows(acl, "observer/viewer", "egress", "liveliness_token", K.alive("agent", 1))
    acl = policy.acl_config(LAYOUT, "agent/1")
    assert _allows(acl, "observer/viewer", "egress", "put", K.telemetry(1))


def test_acl_and_tls_config_load_into_zenoh():
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(policy.acl_config(LAYOUT, "agent/1")))
    conf.insert_json5("transport/link/tls", json.dumps(policy.tls_config("/x/ca.crt", "/x/a.crt", "/x/a.key")))
    assert json.loads(conf.get_json("access_control/enabled")) is True


def test_common_names_round_trip_and_bad_ones_are_none():
    for node in LAYOUT.nodes:
        assert policy.parse_common_name(policy.common_name("f", node)) == ("f", node)
    for cn in ("f/agent/1", "cornet/f", "cornet/f/agent/0", "cornet/f/x/1", "cornet/a b/leader"):
        assert policy.parse_common_name(cn) is None
