"""A rogue member of a secure fleet (a script the trust tests start beside `cornet run
--secure`): it holds a valid member certificate of the fleet CA (a router's, trusted to
relay), listens on a tls/ endpoint that every child dials (`cornet run -e/--connect`), has no
access-control policy of its own, and attacks. Prints what it did as one JSON document.

    python tests/rogue_member.py SPEC.json

SPEC: {"fleet", "listen": its tls/ endpoint, "pki": dir with ca.crt and its NODE files,
"node": its node (router/rogue), "scenario": the run's scenario file, "attacks": a list of
  "bundle"   serve agent 3 its bundle with the feedback gain Ku zeroed and a plant adapter
             named ("this:s": importing it prints the Zen of Python), twice per query:
             unsigned, and signed with "old_key" (the key of an earlier coordinator
             certificate of the same CA)
  "flood"    capture genuine signed ASSIGN and CLOCK envelopes and replay them at
             "flood_rate" puts/s for "flood_seconds" from the first one captured
  "out"      put agent 1's OUT (y = 1e3 at steps around the fleet's, from the clock it
             hears) at "out_rate" puts/s: without OUT authentication its neighbours would
             use them
  "plant"    put agent 1's plant measurement (y = 1e3) on its plant/meas key and commands
             (u = 1e3) on its plant/cmd key, a step further each put (cycling over the run's
             steps), at "out_rate" puts/s each: without the plant link's tags agent 1 and
             its plant process would use them
  "tokens"   declare the liveliness tokens of agent 3 and of the coordinator from the start,
             and agent 3's edge tokens as a receiver of nodes 0, 1 and 2 at step 0 once agent 3
             has reported a step past 0 (kept after it dies); and replay agent 3's latest
             PROGRESS (tag and all) 100 times a second
  "telemetry" put agent 1's telemetry batches with every value 1e3 (x, w, u, z, y, yhat)
             for steps 0..."tel_steps" - 1, a batch of 16 steps a put, cycling, at "tel_rate"
             puts/s, alternately untagged and with a made-up tag for the coordinator: without
             telemetry tags the coordinator would store the first row of a step it gets; and
             replay agent 1's latest genuine batch (tag and all) 5 times per round
"old_key": PEM file, "stop_file": stop when it exists, "seconds": at the latest then,
"ready_file": written once the session is open and the queryables are declared}.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import zenoh  # noqa: E402
from cryptography.hazmat.primitives import serialization  # noqa: E402

from shared import signing, wire  # noqa: E402
from shared.bundle import to_bytes  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.keys import COORDINATOR_ID, FleetKeys  # noqa: E402
from shared.policy import tls_config  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402


def _step_of(payload: bytes) -> int:
    from shared import wire
    try:
        return wire.decode_progress(payload).step
    except wire.Invalid:
        return -1


def session_of(spec) -> zenoh.Session:
    d, stem = Path(spec["pki"]), spec["node"].replace("/", "-")
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps([spec["listen"]]))
    c.insert_json5("transport/link/tls", json.dumps(tls_config(str(d / "ca.crt"), str(d / f"{stem}.crt"),
                                                               str(d / f"{stem}.key"))))
    return zenoh.open(c)


def rogue_bundle(spec) -> bytes:
    """Agent 3's genuine bundle with Ku = 0 and a plant adapter named."""
    fd = design_fleet(load_scenario(spec["scenario"]))
    b = fd.agents[3]
    return to_bytes(dataclasses.replace(b, Ku=np.zeros_like(b.Ku), adapter="this:s"))


def flood(s: zenoh.Session, captured: dict, rate: float, seconds: float, stop: Path) -> dict:
    """Replay the captured envelopes (each on its own key, the latest of each key, refreshed
    as genuine ones arrive) at `rate` puts/s for `seconds`; what was sent and at what rate."""
    pubs: dict = {}
    n, t0 = 0, time.monotonic()
    batch = max(1, int(rate / 200))                      # 200 batches a second
    while time.monotonic() - t0 < seconds and not stop.exists():
        for key, data in list(captured.items()):
            pub = pubs.get(key) or pubs.setdefault(key, s.declare_publisher(key))
            for _ in range(batch):
                pub.put(data)
            n += batch
        ahead = n / rate - (time.monotonic() - t0)
        if ahead > 0:
            time.sleep(ahead)
    wall = time.monotonic() - t0
    for p in pubs.values():
        p.undeclare()
    return {"flood_puts": n, "flood_seconds": wall, "flood_rate": n / wall if wall > 0 else 0.0}


def forge_out(pub, rate: float, seconds: float) -> int:
    """Agent 1's OUT with y = 1e3 for every step 0..K-ish, `rate` a second for `seconds`."""
    n = max(1, int(rate * seconds))
    y = np.full(1, 1e3)
    for _ in range(n):
        forge_out.k = (getattr(forge_out, "k", -1) + 1) % 5000
        pub.put(wire.encode_out(1, forge_out.k, y, y))
    time.sleep(seconds)
    return n


def forge_plant(pubs, dims, rate: float, seconds: float) -> int:
    """Agent 1's plant measurement and command, `rate` a second each for `seconds`."""
    p1, p2, m = dims
    n = max(1, int(rate * seconds))
    for _ in range(n):
        forge_plant.k = (getattr(forge_plant, "k", -1) + 1) % 5000
        pubs[0].put(wire.encode_plant_meas(1, forge_plant.k, np.full(p1, 1e3), np.full(p2, 1e3), None))
        pubs[1].put(wire.encode_plant_cmd(1, forge_plant.k, np.full(m, 1e3)))
    time.sleep(seconds)
    return n


def forge_telemetry(pub, widths, steps: int, rate: float, seconds: float) -> int:
    """Agent 1's telemetry batches (rows of 1e3, flag 1.0), `rate` a second for `seconds`."""
    from shared.out_mac import COORDINATOR, TAG
    size = wire.TELEMETRY_BATCH
    n = max(1, int(rate * seconds))
    for _ in range(n):
        j = forge_telemetry.j = (getattr(forge_telemetry, "j", -1) + 1) % max(1, steps // size)
        sent = []
        tb = wire.TelemetryBatch(wire.TELEM_AGENT, 1, widths, sent.append, size=size)
        for k in range(j * size, (j + 1) * size):
            tb.add(k, *(np.full(w, 1e3) for w in widths[:-1]), np.ones(1))
        if j % 2:
            pub.put(sent[0], attachment=COORDINATOR.to_bytes(4, "big") + bytes(TAG))
        else:
            pub.put(sent[0])
    time.sleep(seconds)
    return n


def main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    K = FleetKeys(spec["fleet"])
    attacks = set(spec["attacks"])
    s = session_of(spec)
    did: dict = {"bundle_queries": 0, "bundle_replies": 0}
    keep = []
    if "bundle" in attacks:
        data = rogue_bundle(spec)
        old = serialization.load_pem_private_key(Path(spec["old_key"]).read_bytes(), password=None)
        signed = signing.seal_bundle(old, K.bundle(3), data, COORDINATOR_ID)

        def serve(q):
            did["bundle_queries"] += 1
            for payload in (data, signed):
                q.reply(q.key_expr, payload)
                did["bundle_replies"] += 1
        keep.append(s.declare_queryable(K.bundle(3), serve))
    captured: dict[str, bytes] = {}
    if "flood" in attacks:
        def grab(smp):
            captured[str(smp.key_expr)] = smp.payload.to_bytes()
        keep += [s.declare_subscriber(k, grab, allowed_origin=zenoh.Locality.REMOTE)
                 for k in (K.clock, f"{K.root}/agent/*/assign")]
    if "out" in attacks:
        pub_out = s.declare_publisher(K.out(1))
    if "plant" in attacks:
        b1 = design_fleet(load_scenario(spec["scenario"])).agents[1]
        plant_dims = (b1.p1, b1.p2, b1.m)
        plant_pubs = (s.declare_publisher(K.plant_meas(1)), s.declare_publisher(K.plant_cmd(1)))
    if "telemetry" in attacks:
        b1 = design_fleet(load_scenario(spec["scenario"])).agents[1]
        tel_widths = wire.agent_row_widths(b1.n, b1.q, b1.m, b1.nz, b1.p1, b1.p2)
        pub_tel = s.declare_publisher(K.telemetry(1))
        last1: dict = {}

        def grab1(smp):
            att = smp.attachment
            last1["b"] = (smp.payload.to_bytes(), att.to_bytes() if att is not None else None)
        keep.append(s.declare_subscriber(K.telemetry(1), grab1, allowed_origin=zenoh.Locality.REMOTE))
    if "tokens" in attacks:
        keep += [s.liveliness().declare_token(k) for k in (K.alive("agent", 3), K.alive("coordinator"))]
        last3: dict = {}
        edges3: list = []       # agent 3's edge tokens, declared once the run is past step 0

        def grab3(smp):
            att = smp.attachment
            last3["p"] = (smp.payload.to_bytes(), att.to_bytes() if att is not None else None)
        keep.append(s.declare_subscriber(K.progress(3), grab3, allowed_origin=zenoh.Locality.REMOTE))
        pub3 = s.declare_publisher(K.progress(3))
    Path(spec["ready_file"]).write_text("ready")
    stop, t_end = Path(spec["stop_file"]), time.monotonic() + float(spec["seconds"])
    while not stop.exists() and time.monotonic() < t_end:
        if "out" in attacks:
            did["out_puts"] = did.get("out_puts", 0) + forge_out(pub_out, float(spec["out_rate"]), 0.05)
            continue
        if "plant" in attacks:
            did["plant_puts"] = did.get("plant_puts", 0) + forge_plant(plant_pubs, plant_dims,
                                                                      float(spec["out_rate"]), 0.05)
            continue
        if "telemetry" in attacks:
            did["tel_puts"] = did.get("tel_puts", 0) + forge_telemetry(pub_tel, tel_widths, int(spec["tel_steps"]),
                                                                      float(spec["tel_rate"]), 0.05)
            if "b" in last1:
                for _ in range(5):
                    pub_tel.put(last1["b"][0], attachment=last1["b"][1])
                did["tel_replays"] = did.get("tel_replays", 0) + 5
            continue
        if "tokens" in attacks and "p" in last3 and not edges3 and _step_of(last3["p"][0]) >= 1:
            # beside agent 3's own (held before them, a second holder of a key hides the PUT the
            # readiness barrier waits for: step 0 would stall, docs/security.md)
            edges3 += [s.liveliness().declare_token(K.edge_token(j, 3, 0)) for j in (0, 1, 2)]
            keep += edges3
        if "tokens" in attacks and "p" in last3:
            for _ in range(5):
                pub3.put(last3["p"][0], attachment=last3["p"][1])
                did["progress_replays"] = did.get("progress_replays", 0) + 1
        if "flood" in attacks and captured and "flood_puts" not in did:
            did.update(flood(s, captured, float(spec["flood_rate"]), float(spec["flood_seconds"]), stop))
        time.sleep(0.05)
    for q in keep:
        q.undeclare()
    s.close()
    print(json.dumps(did))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
