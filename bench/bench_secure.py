"""What a trusted fleet costs (not a test): python bench/bench_secure.py [--quick]

  1. lockstep steps/s of Example 1 and of the 20-agent fleet, secure (`cornet run
     --secure`: mutual TLS, ACL, signed ASSIGN/CLOCK) versus plain, measured side by side
     in one run, alternating, median of each (goal: secure at most 15 % slower); and the
     steady-state CPU per step of the whole fleet (long run minus short run: start-up
     cancels, and CPU time is steadier than wall time on a loaded machine)
  2. connection set-up: zenoh.open to the first peer over tcp/ versus tls/ (mutual TLS)
  3. signing OUT samples too: Ed25519 sign + verify per sample, against the per-step cost
     of a lockstep step (what an option to sign OUT would add)
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.bench_runtime import cornet_run, fleet_20  # noqa: E402


def _one_run(scenario: str, duration: str, *extra: str) -> tuple[float | None, float, int]:
    """steps/s of one run (None if it failed twice: a loaded machine can exceed cornet
    run's start-up budget), the CPU seconds of the whole run (every process: user + sys,
    start-up included; steadier than wall time on a shared machine) and the number of
    signed control messages."""
    for _ in range(2):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        try:
            d = cornet_run(scenario, "--duration", duration, *extra)
        except RuntimeError as exc:
            why = [ln for ln in str(exc).strip().splitlines() if "private keys" not in ln] or ["?"]
            print(f"  (a run failed: {why[-1]}; again)", flush=True)
            continue
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if "--secure" in extra:
            assert d.get("secure") is True, "the secure run does not say secure: true"
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        return d["steps_per_s"], cpu, d.get("signed_messages", 0)
    return None, 0.0, 0


def side_by_side(scenario: str, duration: str, rounds: int) -> dict:
    """Plain and secure runs alternating, `rounds` of each: medians and the slowdown."""
    plain, secure, cpu_p, cpu_s, signed = [], [], [], [], 0
    for _ in range(rounds):
        p, cp, _ = _one_run(scenario, duration)
        s, cs, n = _one_run(scenario, duration, "--secure")
        if p is not None and s is not None:
            plain.append(p)
            secure.append(s)
            cpu_p.append(cp)
            cpu_s.append(cs)
            signed = n
    if not plain:
        raise RuntimeError(f"{scenario}: no pair of runs completed")
    p, s = statistics.median(plain), statistics.median(secure)
    return {"plain": p, "secure": s, "slowdown": 1.0 - s / p, "plain_all": plain, "secure_all": secure,
            "signed": signed, "cpu_plain": statistics.median(cpu_p), "cpu_secure": statistics.median(cpu_s)}


def marginal_cpu(scenario: str, short: float, long: float, rounds: int) -> dict:
    """CPU seconds per step of the whole fleet (every process, user + sys) in the steady
    state, plain and secure: (CPU of a `long` run - CPU of a `short` run) / the steps
    between them, so start-up (PKI, TLS handshakes, bundles) cancels out. CPU time, not wall
    time: on a shared machine the load stretches wall time far more than the CPU a run
    needs. Runs alternate plain/secure, short/long; medians of `rounds`."""
    dt = 0.01
    per = {"plain": [], "secure": []}
    for _ in range(rounds):
        for kind, extra in (("plain", ()), ("secure", ("--secure",))):
            cs = _one_run(scenario, f"{short:g}", *extra)[1]
            cl = _one_run(scenario, f"{long:g}", *extra)[1]
            if cs > 0 and cl > 0:
                per[kind].append((cl - cs) / ((long - short) / dt))
    if not per["plain"] or not per["secure"]:
        raise RuntimeError(f"{scenario}: no pair of runs completed")
    p, s = statistics.median(per["plain"]), statistics.median(per["secure"])
    return {"plain_us": 1e6 * p, "secure_us": 1e6 * s, "extra": s / p - 1.0,
            "plain_all": [1e6 * x for x in per["plain"]], "secure_all": [1e6 * x for x in per["secure"]]}


def print_marginal(m1: dict) -> None:
    print(f"steady-state CPU per lockstep step of the whole fleet, Example 1 ((CPU of a long run - CPU of a "
          f"short one) / the steps between): plain {m1['plain_us']:.0f} us, secure {m1['secure_us']:.0f} us "
          f"(+{100 * m1['extra']:.1f} %; goal <= 15 %)\n"
          f"  all: plain {[round(x) for x in m1['plain_all']]}, secure {[round(x) for x in m1['secure_all']]}",
          flush=True)


def connect_time(tries: int) -> dict:
    """Seconds from zenoh.open to the first peer, over tcp/ and over tls/ with mutual TLS."""
    import zenoh
    from shared import pki
    from shared.policy import tls_config
    from tests.zenoh_util import free_port
    d = Path(tempfile.mkdtemp(prefix="cornet-bench-pki-"))
    pki.init_ca(d, "bench")
    for n in ("agent/1", "agent/2"):
        pki.issue(d, n)

    def conf(proto, node, listen=None, connect=None):
        c = zenoh.Config()
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("open/return_conditions/connect_scouted", "false")     # as every cornet process
        if listen:
            c.insert_json5("listen/endpoints", json.dumps([listen]))
        if connect:
            c.insert_json5("connect/endpoints", json.dumps([connect]))
        if proto == "tls":
            f = pki.file_stem(node)
            c.insert_json5("transport/link/tls", json.dumps(tls_config(str(d / "ca.crt"), str(d / f"{f}.crt"),
                                                                        str(d / f"{f}.key"))))
        return c
    out = {}
    for proto in ("tcp", "tls"):
        ts = []
        for _ in range(tries):
            ep = f"{proto}/127.0.0.1:{free_port()}"
            with zenoh.open(conf(proto, "agent/1", listen=ep)):
                t0 = time.perf_counter()
                with zenoh.open(conf(proto, "agent/2", connect=ep)) as s:
                    while not list(s.info.peers_zid()):
                        time.sleep(0.0005)
                    ts.append(time.perf_counter() - t0)
        out[proto] = statistics.median(ts)
    return out


def sign_out_cost(n: int) -> dict:
    """Per OUT sample: seal (Ed25519 sign) and open (verify) of an envelope the size of an
    Example 1 output (p2 = 1: y_d and yhat, 8 bytes each), in microseconds."""
    import numpy as np
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from shared import signing, wire
    from shared.keys import FleetKeys
    key = Ed25519PrivateKey.generate()
    k = FleetKeys("bench").out(1)
    s = signing.Signer(key, 1)
    v = signing.Verifier(key.public_key(), 1, rate=float("inf"), burst=float("inf"))   # the cost, not the limit
    y = np.ones(1)
    msgs = [wire.encode_out(1, i, y, y) for i in range(n)]
    t = time.perf_counter()
    sealed = [s.seal(k, m) for m in msgs]
    t_sign = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for e in sealed:
        v.open(k, e)
    t_verify = (time.perf_counter() - t) / n
    return {"sign_us": t_sign * 1e6, "verify_us": t_verify * 1e6, "bytes": len(sealed[0]) - len(msgs[0])}


def mac_out_cost(n: int) -> dict:
    """The alternatives to an Ed25519 signature per OUT sample (docs/security.md, routers):
    a keyed BLAKE2b tag (16 bytes) and an HMAC-SHA256 tag per sample and receiver, and one
    Ed25519 verification of a host's batch of 10 outputs; microseconds, best of 3."""
    import hashlib
    import hmac
    import timeit

    import numpy as np
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from shared import wire
    y = np.ones(1)
    m = wire.encode_out(1, 1234, y, y)
    key = os.urandom(32)
    tag = hashlib.blake2b(m, key=key, digest_size=16).digest()
    best = lambda f, k=n: min(timeit.repeat(f, number=k, repeat=3)) / k * 1e6
    sk = Ed25519PrivateKey.generate()
    batch = m * 10
    sig = sk.sign(batch)
    # the receiving path as it runs: agent.node.out_sample's callback, without and with the tag check
    import queue
    from agent.node import out_sample
    from shared import out_mac

    class _B:
        def __init__(self, b):
            self.b = b

        def to_bytes(self):
            return self.b

    class _Smp:
        def __init__(self, p, a):
            self.payload, self.attachment = _B(p), (_B(a) if a else None)

    class _Node:
        def __init__(self, recv):
            from agent.counters import Counters
            self.out_recv, self.c = recv, Counters()
    q = queue.SimpleQueue()
    ek = out_mac.edge_key(key, 1, 2)
    plain_cb, keyed_cb = out_sample(_Node(None), 1, q, None, 2), out_sample(_Node({1: ek}), 1, q, ek, 2)
    s0 = _Smp(m, None)
    # a fresh step each (the tagged callback refuses a step it took already, a replay)
    k3 = out_mac.edge_key(key, 1, 3)
    fresh = iter([_Smp(mk, out_mac.attach({2: ek, 3: k3}, mk)) for mk in (wire.encode_out(1, i, y, y)
                                                                           for i in range(3 * n))])
    return {"callback_plain_us": best(lambda: (plain_cb(s0), q.get_nowait())),
            "callback_tagged_us": best(lambda: (keyed_cb(next(fresh)), q.get_nowait())),
            "attach2_us": best(lambda: out_mac.attach({2: ek, 3: ek}, m)),
            "decode_us": best(lambda: wire.decode(m)),
            "blake2b_us": best(lambda: hmac.compare_digest(hashlib.blake2b(m, key=key, digest_size=16).digest(), tag)),
            "hmac_sha256_us": best(lambda: hmac.digest(key, m, "sha256")),
            "batch10_verify_us": best(lambda: sk.public_key().verify(sig, batch), max(1, n // 10))}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs, fewer rounds")
    ap.add_argument("--only-cpu", action="store_true", help="only the steady-state CPU per step (Example 1)")
    a = ap.parse_args()
    rounds = 3 if a.quick else 5
    if a.only_cpu:
        print(f"cores: {os.cpu_count()}; load average {os.getloadavg()[0]:.1f} at the start")
        print_marginal(marginal_cpu("scenarios/paper-example-1.toml", 10.0, 40.0 if a.quick else 80.0, rounds))
        print(f"load average {os.getloadavg()[0]:.1f} at the end")
        return 0
    print(f"cores: {os.cpu_count()}; load average {os.getloadavg()[0]:.1f} at the start; {rounds} alternating "
          "rounds of plain and secure, medians")
    d1 = "30" if a.quick else "60"
    e1 = side_by_side("scenarios/paper-example-1.toml", d1, rounds)
    print(f"lockstep Example 1: plain {e1['plain']:.0f} steps/s, secure {e1['secure']:.0f} steps/s, "
          f"secure slower by {100 * e1['slowdown']:.1f} % (goal <= 15 %)\n"
          f"  all runs: plain {[round(x) for x in e1['plain_all']]}, secure {[round(x) for x in e1['secure_all']]}; "
          f"{e1['signed']} signed ASSIGN/CLOCK in {float(d1) / 0.01:.0f} steps, each verified by 4 nodes\n"
          f"  CPU of a whole run (all processes, start-up included): plain {e1['cpu_plain']:.2f} s, "
          f"secure {e1['cpu_secure']:.2f} s (+{100 * (e1['cpu_secure'] / e1['cpu_plain'] - 1):.1f} %)")
    print_marginal(marginal_cpu("scenarios/paper-example-1.toml", 10.0, 40.0 if a.quick else 80.0, rounds))
    with tempfile.TemporaryDirectory() as td:
        sc20 = str(fleet_20(Path(td) / "fleet20.toml"))
        e20 = side_by_side(sc20, "5" if a.quick else "10", rounds)
    print(f"lockstep 20-agent fleet: plain {e20['plain']:.0f} steps/s, secure {e20['secure']:.0f} steps/s, "
          f"secure slower by {100 * e20['slowdown']:.1f} % (goal <= 15 %)\n"
          f"  all runs: plain {[round(x) for x in e20['plain_all']]}, secure {[round(x) for x in e20['secure_all']]}\n"
          f"  CPU of a whole run: plain {e20['cpu_plain']:.2f} s, secure {e20['cpu_secure']:.2f} s "
          f"(+{100 * (e20['cpu_secure'] / e20['cpu_plain'] - 1):.1f} %)")
    c = connect_time(5 if a.quick else 10)
    print(f"connection set-up to the first peer: tcp {1e3 * c['tcp']:.1f} ms, tls (mutual) {1e3 * c['tls']:.1f} ms")
    so = sign_out_cost(2000)
    per_step_us = 1e6 / e1["plain"]
    print(f"signing OUT too: sign {so['sign_us']:.0f} us + verify {so['verify_us']:.0f} us per sample "
          f"(+{so['bytes']} bytes); Example 1 agents hear 1-2 outputs a step, a lockstep step is "
          f"{per_step_us:.0f} us of the fleet's wall time: about "
          f"{100 * (so['sign_us'] + 2 * so['verify_us']) / per_step_us:.0f} % per agent-step")
    mc = mac_out_cost(20000)
    print(f"alternatives per OUT sample: decode {mc['decode_us']:.1f} us; keyed BLAKE2b tag {mc['blake2b_us']:.1f} us, "
          f"HMAC-SHA256 {mc['hmac_sha256_us']:.1f} us (per receiver); one Ed25519 verification of a host's "
          f"10-output batch {mc['batch10_verify_us']:.0f} us\n"
          f"  as cornet runs it: tagging an OUT for 2 receivers {mc['attach2_us']:.1f} us at the sender; the "
          f"receiver's callback {mc['callback_plain_us']:.2f} us plain, {mc['callback_tagged_us']:.2f} us with the tag check")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
