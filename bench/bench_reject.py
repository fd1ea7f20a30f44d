"""What a refused replay costs a receiver, against an accepted sample (docs/security.md,
"cheap rejection"): the subscriber callbacks cornet runs (agent/node.py control_sample,
out_sample; agent/plant_client.py's measurement callback), fed samples with the payload and
attachment as zenoh.ZBytes (what Zenoh hands a callback), timed with timeit.

    PYTHONPATH=. python bench/bench_reject.py [--n 20000]

Rows, in µs per sample (best of 5 rounds):
  signed control (CLOCK)  replayed: refused in the callback by its sequence number alone
                          (Verifier.stale) | the same replay on the path before this
                          change (queued, taken, decoded, refused by Verifier.open) |
                          accepted (queued, taken, decoded, Ed25519-verified)
  OUT (tagged)            replayed: refused by its step alone (SeenSteps) | before: tag
                          checked, queued, taken, decoded (the table then refused it) |
                          accepted (tag checked, queued, taken, decoded)
  plant measurement       replayed: refused by its step alone | accepted (tag, queued)
The load average is printed with the figures (the machine is shared).
"""
from __future__ import annotations

import argparse
import os
import queue
import timeit
from types import SimpleNamespace

import numpy as np
import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from agent.counters import Counters
from agent.node import T_CLOCK, T_OUT, control_sample, out_sample
from shared import out_mac, signing, wire


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def sample(data: bytes, att: bytes | None = None, key: str = "k"):
    return SimpleNamespace(key_expr=key, payload=zenoh.ZBytes(data),
                           attachment=None if att is None else zenoh.ZBytes(att))


def per_call(fn, items, rounds: int = 5) -> float:
    """Best of `rounds` of fn over every item, µs per item."""
    best = float("inf")
    for _ in range(rounds):
        t = timeit.timeit(lambda: [fn(x) for x in items], number=1)
        best = min(best, t)
    return 1e6 * best / len(items)


def control_rows(n: int) -> dict:
    sk = Ed25519PrivateKey.generate()
    signer = signing.Signer(sk, -1, run="bench")
    key = "cornet/b/clock"
    inner = wire.encode(wire.CLOCK, -1, 100, "grant", 120)
    n_ok = max(200, n // 10)                         # each accepted one costs a verification
    fresh = [sample(signer.seal(key, inner), key=key) for _ in range(n_ok + 1)]
    q: queue.SimpleQueue = queue.SimpleQueue()
    c = Counters()
    holder = SimpleNamespace(verifier=signing.Verifier(sk.public_key(), -1, run="bench", rate=1e12, burst=1e12))
    cb = control_sample(holder, T_CLOCK, 0, key, q, c.bad)

    def take():                                      # the node's loop: take and open
        _, _, data = q.get_nowait()
        try:
            holder.verifier.open(key, data)
        except wire.Invalid as exc:
            c.bad(exc.reason)

    def accept(smp):
        cb(smp)
        take()
    accepted = per_call(accept, fresh[:-1], rounds=1)
    replay = [fresh[-2]] * n                          # the last accepted, again and again
    now = per_call(cb, replay)
    assert q.empty() and c.invalid["replay"] >= n

    def before(smp):                                 # the callback and loop before this change
        q.put((T_CLOCK, 0, smp.payload.to_bytes()))
        take()
    then = per_call(before, replay)
    return {"replayed": now, "before": then, "accepted": accepted}


def out_rows(n: int) -> dict:
    ek = os.urandom(32)
    y = np.array([0.25])
    data = [wire.encode_out(1, k, y, y) for k in range(n)]
    smps = [sample(d, out_mac.attach({2: ek, 3: os.urandom(32)}, d)) for d in data]
    q: queue.SimpleQueue = queue.SimpleQueue()
    node = SimpleNamespace(out_recv={1: ek}, c=Counters())
    buf = np.zeros(1)

    def take():
        _, _, d = q.get_nowait()
        wire.decode_out(d, 1, 1, buf)
    cb = out_sample(node, 1, q, ek, 2)

    def accept(smp):
        cb(smp)
        take()
    accepted = per_call(accept, smps, rounds=1)
    replay = [smps[-1]] * n
    now = per_call(cb, replay)
    assert q.empty() and node.c.invalid["replay"] >= n

    def verify_only(smp):                            # the callback before: tag, then queued
        att = smp.attachment
        if out_mac.verify(att.to_bytes() if att is not None else None, 2, ek, smp.payload.to_bytes()):
            q.put((T_OUT, 1, smp.payload.to_bytes()))
        take()
    then = per_call(verify_only, replay)
    return {"replayed": now, "before": then, "accepted": accepted}


def plant_rows(n: int) -> dict:
    from agent.adapters import AdapterOptions
    from agent.plant_client import ZenohPlant
    from shared.design import design_fleet
    from shared.keys import FleetKeys
    from shared.scenario import load_scenario
    b = design_fleet(load_scenario("scenarios/paper-example-1.toml")).agents[1]
    pk = os.urandom(32)
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    c = Counters()
    with zenoh.open(conf) as s:
        zp = ZenohPlant(b, AdapterOptions(spec="zenoh", session=s, keys=FleetKeys("bench"), link_key=pk, bad=c.bad))
        zs, zd = np.zeros(b.p1), np.zeros(b.p2)
        smps = []
        for k in range(n):
            d = wire.encode_plant_meas(1, k, zs, zd, None)
            smps.append(sample(d, out_mac.attach({1: pk}, d, out_mac.MEAS)))
        cb = zp._meas_sample(zp.inbox)

        def accept(smp):
            cb(smp)
            zp._handle(zp.inbox.get_nowait())
            zp.lo += 1
        accepted = per_call(accept, smps[:zp.H], rounds=1)
        replay = [smps[zp.H - 1]] * n
        now = per_call(cb, replay)
        zp.close()
    return {"replayed": now, "before": None, "accepted": accepted}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=20000, help="samples per row (default 20000)")
    args = p.parse_args()
    start = load()
    rows = {"signed control (CLOCK)": control_rows(args.n), "OUT (tagged)": out_rows(args.n),
            "plant measurement": plant_rows(args.n)}
    print(f"load average at start {start}, at end {load()} ({os.cpu_count()} cores)")
    print(f"{'us per sample':<24} {'replay refused':>15} {'replay, before':>15} {'accepted':>10}")
    for name, r in rows.items():
        before = "-" if r["before"] is None else f"{r['before']:.2f}"
        print(f"{name:<24} {r['replayed']:>15.2f} {before:>15} {r['accepted']:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
