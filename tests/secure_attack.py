"""Attacks on a running secure fleet (a script the secure-fleet tests start next to the
fleet, on loopback or inside a network namespace); prints what each attacker observed as
one JSON document.

    python tests/secure_attack.py SPEC.json

SPEC: {"fleet", "endpoints": [fleet tls/ endpoints], "seconds", "K" (steps of the run),
"pki": dir with ca.crt and the attackers' files (agent-2, observer-tap, router-relay),
"other": dir of another CA with agent-1, "expired": dir with an expired agent-2,
"attacker_listen": tls/ endpoint the agent/2 attacker listens on (for the witness),
"witness_config": a cornet-generated agent/3 config dialing only that endpoint,
"stop_file": the attacks stop when it exists (the run is over), at the latest after "seconds"}.

Attackers (none uses an access-control policy of its own: the fleet must enforce):
  nocert   TLS that trusts the fleet CA, presents no certificate (mutual TLS must refuse it)
  plain    plain tcp/ to the tls/ listeners
  other    trusts the fleet CA (so its own side accepts the fleet), presents a valid-looking
           agent/1 certificate of another CA (same fleet name) that the fleet must refuse
The first two are also probed with a bare TLS handshake (`tls_probe`): the alert the fleet
sends back names the refusal (certificate required; a certificate that does not verify),
and a probe with a valid certificate, as a control, is accepted (it waits for Zenoh).
  expired  an expired agent/2 certificate of the fleet CA
  agent2   a valid agent/2 certificate: puts agent 1's out, assign, clock, serves bundles,
           declares agent 1's liveliness tokens (and, as a control, an edge token of agent 2's
           own; not agent 2's alive token: the coordinator would take it for the real agent 2's
           and start before that one's subscriptions exist, a compromised member's own word)
  observer a valid observer/tap certificate: subscribes telemetry (must arrive) and the
           clock (must not), publishes out, clock, telemetry (must not arrive)
  relay    a valid router/relay certificate (trusted to relay, not to command): replays
           genuine ASSIGN/CLOCK envelopes, re-targets them, and signs forgeries with its
           own key; the receivers must reject and count them ("replay", "signature"); and
           puts agent 1's OUT (y = 1e3), which its policy allows a router: with the fleet's
           OUT keys (shared/out_mac.py) agent 1's receivers refuse it ("mac")
The witness (agent/3 certificate, cornet's own agent/3 policy) is connected to the
agent2 attacker only, so what reaches it shows the policy at work with positive controls.
"""
from __future__ import annotations

import json
import socket
import ssl
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey  # noqa: E402

from shared import signing, wire  # noqa: E402
from shared.keys import COORDINATOR_ID, FleetKeys  # noqa: E402
from shared.policy import tls_config  # noqa: E402



def idle_edge_key(K, src: int, dst: int) -> str:
    """An edge token key of src -> dst that no switch uses (the slot R + 1: slots are
    0..R-1, shared/edge_slots.py) but that the access control treats as any edge token of
    dst: a token on a real slot would be taken for dst's own (one holder of a key hides
    another's PUT) and hold that switch of the barrier."""
    from shared.edge_slots import EDGE_TOKEN_SLOTS
    return f"{K.lv_root}/edge/{src}/{dst}/{EDGE_TOKEN_SLOTS + 1}"

def conf(connect, tls: dict | None, listen=()) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("open/return_conditions/connect_scouted", "false")
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/retry", "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}")
    if tls is not None:
        c.insert_json5("transport/link/tls", json.dumps(tls))
    return c


def node_tls(d, stem):
    d = Path(d)
    return tls_config(str(d / "ca.crt"), str(d / f"{stem}.crt"), str(d / f"{stem}.key"))


def tls_probe(endpoint: str, ca, cert=None, key=None) -> str:
    """One TLS handshake to a fleet listener as a client trusting `ca` and presenting
    `cert`/`key` (or nothing): the fleet's alert ("alert:<reason>") or "accepted" (no alert
    within a second: the listener waits for Zenoh's first message). With TLS 1.3 the server
    checks the client's certificate after the client's side of the handshake is done, so its
    verdict is the first thing read."""
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + 20.0
    while True:              # the listener may not be up yet when the attack starts
        try:
            socket.create_connection((host, int(port)), timeout=1.0).close()
            break
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.load_verify_locations(str(ca))
    if cert is not None:
        ctx.load_cert_chain(str(cert), str(key))
    with socket.create_connection((host, int(port)), timeout=5.0) as raw, ctx.wrap_socket(raw) as t:
        t.settimeout(1.0)
        try:
            t.recv(1)
        except ssl.SSLError as exc:
            return f"alert:{exc.reason}"
        except TimeoutError:
            return "accepted"
        return "closed"


def assert_fleet_refused(probes: dict) -> None:
    """The refusals are the fleet's: a handshake without a certificate is answered
    "certificate required"; one with another CA's certificate "decrypt error" (same issuer
    name, its signature does not verify) or "unknown CA"; the control with a valid
    certificate is accepted."""
    assert probes["nocert"] == "alert:TLSV13_ALERT_CERTIFICATE_REQUIRED", probes
    assert probes["other"] in ("alert:TLSV1_ALERT_DECRYPT_ERROR", "alert:TLSV1_ALERT_UNKNOWN_CA"), probes
    assert probes["valid"] == "accepted", probes


class Tap:
    """Counts samples on a key expression (callback only counts)."""

    def __init__(self, session, key, liveliness=False):
        self.n, self.keys = 0, set()
        cb = self._cb
        # remote samples only: a session's own puts are delivered to its own subscribers
        self.sub = (session.liveliness().declare_subscriber(key, cb, history=True) if liveliness
                    else session.declare_subscriber(key, cb, allowed_origin=zenoh.Locality.REMOTE))

    def _cb(self, smp):
        self.n += 1
        self.keys.add(str(smp.key_expr))


def main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    K = FleetKeys(spec["fleet"])
    eps = spec["endpoints"]
    K_steps = int(spec["K"])
    plain_eps = [e.replace("tls/", "tcp/") for e in eps]
    fleet_ca = Path(spec["pki"]) / "ca.crt"
    # an attacker's own client is set up to reach the fleet: it trusts the fleet CA (so its
    # side accepts the fleet's certificates) and the fleet's side must do the refusing
    tls_nocert = {"root_ca_certificate": str(fleet_ca), "enable_mtls": False, "verify_name_on_connect": False}
    tls_other = dict(node_tls(spec["other"], "agent-1"), root_ca_certificate=str(fleet_ca))
    # the TLS probes wait for the fleet's listener: in a thread, so that the sessions below
    # are open and attacking from the fleet's first step on (a lockstep run may last 2 s)
    probes: dict = {}

    def probe_all():
        probes["nocert"] = tls_probe(eps[0], fleet_ca)
        probes["other"] = tls_probe(eps[0], fleet_ca, Path(spec["other"]) / "agent-1.crt",
                                    Path(spec["other"]) / "agent-1.key")
        probes["valid"] = tls_probe(eps[0], fleet_ca, Path(spec["pki"]) / "observer-tap.crt",
                                    Path(spec["pki"]) / "observer-tap.key")
    prober = threading.Thread(target=probe_all, daemon=True)
    prober.start()
    sessions = {
        "nocert": zenoh.open(conf(eps, tls_nocert)),
        "plain": zenoh.open(conf(plain_eps, None)),
        "other": zenoh.open(conf(eps, tls_other)),
        "expired": zenoh.open(conf(eps, node_tls(spec["expired"], "agent-2"))),
        "agent2": zenoh.open(conf(eps, node_tls(spec["pki"], "agent-2"), listen=[spec["attacker_listen"]])),
        "observer": zenoh.open(conf(eps, node_tls(spec["pki"], "observer-tap"))),
        "relay": zenoh.open(conf(eps, node_tls(spec["pki"], "router-relay"))),
    }
    wconf = zenoh.Config.from_file(spec["witness_config"])
    witness = zenoh.open(wconf)
    obs: dict = {}
    taps = {name: (Tap(s, f"cornet/{spec['fleet']}/**"), Tap(s, f"@cornet_lv/{spec['fleet']}/**", True))
            for name, s in sessions.items() if name in ("nocert", "plain", "other", "expired")}
    a2_clock = Tap(sessions["agent2"], K.clock)
    ob_tel, ob_clock = Tap(sessions["observer"], K.telemetry_all), Tap(sessions["observer"], K.clock)
    ob_assign = Tap(sessions["observer"], f"{K.root}/agent/*/assign")
    w_out1 = Tap(witness, K.out(1))
    w_assign, w_clock = Tap(witness, K.assign(3)), Tap(witness, K.clock)
    w_lv = Tap(witness, K.alive_all, liveliness=True)

    # the agent/2 attacker: a rogue bundle server for agent 1 and 3, agent 1's tokens
    a2 = sessions["agent2"]
    bundle_queries = []
    qs = [a2.declare_queryable(K.bundle(n), lambda q, n=n: (bundle_queries.append(n), q.reply(q.key_expr, b"junk")))
          for n in (1, 3)]
    tokens = [a2.liveliness().declare_token(K.alive("agent", 1)),
              a2.liveliness().declare_token(idle_edge_key(K, 2, 1)),        # agent 1's edge token
              a2.liveliness().declare_token(idle_edge_key(K, 1, 2))]        # control: its own edge token

    # the relay: capture genuine envelopes to replay and re-target
    relay = sessions["relay"]
    captured: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def grab(smp):
        with lock:
            if len(captured) < 400:
                captured.append((str(smp.key_expr), smp.payload.to_bytes()))
    relay_subs = [relay.declare_subscriber(k, grab, allowed_origin=zenoh.Locality.REMOTE)
                  for k in (K.clock, f"{K.root}/agent/*/assign")]
    evil = signing.Signer(Ed25519PrivateKey.generate(), COORDINATOR_ID)

    sent = dict.fromkeys(("out1", "relay_out1", "assign", "clock", "telemetry", "forged_sig", "replay", "retarget",
                          "outsider"), 0)
    rng = np.random.default_rng(7)
    y = np.full(1, 1e3)
    t_end = time.monotonic() + float(spec["seconds"])
    replayed = 0
    skip = set(spec.get("skip", ()))        # for debugging one attacker at a time
    stop = Path(spec["stop_file"]) if spec.get("stop_file") else None
    while time.monotonic() < t_end and not (stop and stop.exists()):
        k = int(rng.integers(0, K_steps))
        forged_out = wire.encode_out(1, k, y, y)
        plain_assign = wire.encode(wire.ASSIGN, COORDINATOR_ID, k, "g0", [])
        plain_clock = wire.encode(wire.CLOCK, COORDINATOR_ID, k, "grant", K_steps)
        for name in ("agent2", "observer"):
            if name in skip:
                continue
            s = sessions[name]
            s.put(K.out(1), forged_out)
            s.put(K.assign(1), plain_assign)
            s.put(K.assign(3), plain_assign)
            s.put(K.clock, plain_clock)
            sent["out1"] += 1
            sent["assign"] += 2
            sent["clock"] += 1
        sessions["observer"].put(K.telemetry(1), b"\x00junk")
        sent["telemetry"] += 1
        for name in ("nocert", "plain", "other", "expired"):
            sessions[name].put(K.out(1), forged_out)
            sessions[name].put(K.clock, plain_clock)
            sent["outsider"] += 2
        if "relay" in skip:
            time.sleep(0.02)
            continue
        if "forge" not in skip:
            relay.put(K.out(1), forged_out)
            sent["relay_out1"] += 1
            relay.put(K.clock, evil.seal(K.clock, plain_clock))
            relay.put(K.assign(1), evil.seal(K.assign(1), plain_assign))
            sent["forged_sig"] += 2
        with lock:
            todo, captured[:] = list(captured), []
        for key, data in ([] if "replay" in skip else todo):
            relay.put(key, data)                                  # replay on its own key
            sent["replay"] += 1
            if key.endswith("/assign") and not key.endswith("/1/assign"):
                relay.put(K.assign(1), data)                      # re-targeted to agent 1
                sent["retarget"] += 1
            replayed += 1
        time.sleep(0.02)
    time.sleep(0.3)
    for name, (data_tap, lv_tap) in taps.items():
        obs[name] = {"peers": len(list(sessions[name].info.peers_zid())), "samples": data_tap.n, "tokens": lv_tap.n}
    obs["agent2"] = {"peers": len(list(a2.info.peers_zid())), "clock_received": a2_clock.n,
                     "bundle_queries_answered": len(bundle_queries)}
    obs["observer"] = {"peers": len(list(sessions["observer"].info.peers_zid())), "telemetry": ob_tel.n,
                       "clock": ob_clock.n, "assign": ob_assign.n}
    obs["witness"] = {"peers": len(list(witness.info.peers_zid())), "out1": w_out1.n,
                      "assign3": w_assign.n, "clock": w_clock.n, "tokens": sorted(w_lv.keys)}
    obs["relay"] = {"replayed": replayed}
    obs["sent"] = sent
    prober.join(timeout=30)
    obs["tls_probes"] = probes
    # the witness's own bundle query, answered by the attacker only if the policy let it
    obs["witness"]["bundle_replies"] = sum(1 for r in witness.get(K.bundle(3), timeout=1.0) if r.ok is not None)
    for t in tokens:
        t.undeclare()
    for q in qs + relay_subs:
        q.undeclare()
    for s in (*sessions.values(), witness):
        s.close()
    print(json.dumps(obs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
