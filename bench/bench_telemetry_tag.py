"""What tagging telemetry costs (docs/security.md, "telemetry"): per batch (16 steps of one
agent of Example 1), the sender's tag (shared/out_mac.py, as agent/node.py put_telemetry
makes it) and the coordinator's subscriber callback plain, secure and accepted
(coordinator/runtime/telemetry_guard.py: step peeked, tag checked, then queued), and
secure refusing a repeat of a stored step; samples as zenoh.ZBytes (what Zenoh hands a
callback), timeit, best of 5 rounds.

    PYTHONPATH=. python bench/bench_telemetry_tag.py [--n 20000]
"""
from __future__ import annotations

import argparse
import os
import timeit
from types import SimpleNamespace

import numpy as np
import zenoh

from coordinator.runtime.telemetry import TelemetryStore
from coordinator.runtime.telemetry_guard import TelemetryGuard
from shared import out_mac, wire
from shared.design import design_fleet
from shared.keys import FleetKeys
from shared.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    n = ap.parse_args().n
    fd = design_fleet(load_scenario("scenarios/paper-example-1.toml"))
    b = fd.agents[1]
    widths = wire.agent_row_widths(b.n, b.q, b.m, b.nz, b.p1, b.p2)
    sent: list = []
    tb = wire.TelemetryBatch(wire.TELEM_AGENT, 1, widths, sent.append)
    for k in range(32, 32 + wire.TELEMETRY_BATCH):
        tb.add(k, *(np.full(w, 0.5) for w in widths[:-1]), np.ones(1))
    data, key = sent[0], os.urandom(32)
    att = out_mac.attach({out_mac.COORDINATOR: key}, data, out_mac.TELEMETRY)
    smp = SimpleNamespace(key_expr=FleetKeys("b").telemetry(1), payload=zenoh.ZBytes(data),
                          attachment=zenoh.ZBytes(att))
    store = TelemetryStore(fd, 1000)
    q: list = []
    plain = lambda s: q.append(s.payload.to_bytes())
    secure = TelemetryGuard({i: key for i in range(4)}, store.have).wrap(plain)

    def best(f) -> float:
        out = min(timeit.repeat(f, number=n, repeat=5)) / n * 1e6
        q.clear()
        return out
    print(f"load average {os.getloadavg()[0]:.1f}; batch of {wire.TELEMETRY_BATCH} steps, {len(data)} bytes; us per batch")
    print(f"  sender's tag                    {best(lambda: out_mac.attach({out_mac.COORDINATOR: key}, data, out_mac.TELEMETRY)):6.2f}")
    print(f"  callback, plain                 {best(lambda: plain(smp)):6.2f}")
    print(f"  callback, secure, accepted      {best(lambda: secure(smp)):6.2f}")
    store.have[1][32 + wire.TELEMETRY_BATCH - 1] = True
    print(f"  callback, secure, repeat        {best(lambda: secure(smp)):6.2f}")


if __name__ == "__main__":
    main()
