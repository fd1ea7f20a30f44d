"""A zenoh-pico client behind a zenoh-python router (what a C agent is behind `cornet router`)
negotiates QoS, and its link delivers again after a congestion.

zenoh-pico 1.9.0 asks for no QoS on unicast; on such a link zenoh's router, once a
congestion-DROP sample found its queue full, drops every later DROP sample to that client for
good (its pipeline sets the congested bit of priority Data and clears the bit of queue 0:
docs/embedded.md, "Topology: why a router"): the 1 kHz mixed fleet's C agent heard nothing
after its start. cornet's zenoh-pico patches (coordinator/embedded/pico_patches.py, "QoS: ...")
make zenoh-pico ask for QoS. Here the client's read task stalls 1 s on its first sample while
a Python peer puts a burst of 3 x 20,000 samples and then 3 keys at 1 kHz: the router's queue
congests and drops; afterwards the client must hear the steady samples. Without the patches
it hears none after the stall (bench/zenoh_pico_router_rate.py --compare --client-stall 1000:
50,968 of 90,000, then 0/s; with them 78,411, +3,500/s). ~10 s.
"""
import shutil
import subprocess
import threading
import time

import pytest
import zenoh

for tool in ("cc", "cmake"):
    if shutil.which(tool) is None:
        pytest.skip(f"no {tool} on this machine: zenoh-pico cannot be built", allow_module_level=True)

from scenario_util import ROOT
from zenoh_util import free_port
from coordinator.embedded import c_build

KEYS, RATE, STEADY = 3, 1000.0, 5.0


def _conf(mode: str, key: str, ep: str) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", f'"{mode}"')
    c.insert_json5(f"{key}/endpoints", f'["{ep}"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def _wait(cond, seconds: float, what: str) -> None:
    t_end = time.monotonic() + seconds
    while not cond():
        assert time.monotonic() < t_end, f"not within {seconds:g} s: {what}"
        time.sleep(0.02)


def pico_after_congestion(tmp_path, patches=c_build.ZENOH_PICO_PATCHES) -> tuple[list[bool], int, int, int]:
    """For a zenoh-pico client built with `patches`: (the router's view of its link to the
    client: is_qos, what the client received in the last 2 s of the steady phase, in all,
    samples put). The client prints its count at each of its seconds; a thread notes when
    each count arrives."""
    zp = c_build.zenoh_pico(patches=patches)
    exe = tmp_path / "zenoh_pico_sub"
    subprocess.run(["cc", "-O2", "-DZENOH_LINUX", f"-I{zp}/include", str(ROOT / "bench" / "zenoh_pico_sub.c"),
                    str(zp / "lib" / "libzenohpico.a"), "-lpthread", "-o", str(exe)], check=True, timeout=120)
    ep = f"tcp/127.0.0.1:{free_port()}"
    marks = []                                   # (arrival time, the client's count)

    def read(stream):
        tok = ""
        for ch in iter(lambda: stream.read(1), ""):
            if ch.isspace():
                if tok:
                    marks.append((time.monotonic(), int(tok)))
                tok = ""
            else:
                tok += ch
    with zenoh.open(_conf("router", "listen", ep)) as router, zenoh.open(_conf("peer", "connect", ep)) as peer:
        pubs = [peer.declare_publisher(f"bench/out/{i}", congestion_control=zenoh.CongestionControl.DROP)
                for i in range(KEYS)]
        sub = subprocess.Popen([str(exe), ep, "30000", "48", "1000"], stdout=subprocess.PIPE, text=True)
        reader = threading.Thread(target=read, args=(sub.stdout,), daemon=True)
        reader.start()
        try:
            _wait(lambda: all(p.matching_status.matching for p in pubs), 20, "the client's subscription at the peer")
            qos = [t.is_qos for t in router.info.transports() if "client" in str(t.whatami).lower()]
            put = 0
            for _ in range(20_000):          # the burst: more than the router's queue and the socket hold
                for p in pubs:
                    p.put(b"x" * 48)
                put += KEYS
            t0 = time.monotonic()
            for k in range(1, int(STEADY * RATE) + 1):      # then 1 kHz per key
                for p in pubs:
                    p.put(b"x" * 48)
                put += KEYS
                d = t0 + k / RATE - time.monotonic()
                if d > 0:
                    time.sleep(d)
            t_end = time.monotonic()
            _wait(lambda: marks and marks[-1][0] > t_end + 1.5, 10, "the client's counts after the steady phase")
        finally:
            sub.kill()
            sub.wait()
            reader.join(timeout=5)

    def count_at(t):
        return max((c for tm, c in marks if tm <= t), default=0)
    return qos, count_at(t_end) - count_at(t_end - 2.0), marks[-1][1], put


def test_zenoh_pico_client_negotiates_qos_and_hears_after_a_congestion(tmp_path):
    qos, last_2s, got, put = pico_after_congestion(tmp_path)
    print(f"\nzenoh-pico client: QoS {qos}, {last_2s:,} received in the last 2 s at 3 kHz, {got:,} of {put:,} in all")
    assert qos == [True], f"the router's link to the zenoh-pico client: QoS {qos}"
    # the last 2 s of the steady phase: 3 keys at 1 kHz = 6,000 put; without QoS the client
    # hears 0 of them (the link dropped everything after the stall). Bound 1,500: a quarter
    # of the rate, for a loaded machine; a count arrives up to 1 s late, hence 2 s.
    assert last_2s >= 1500, f"the client received {last_2s:,} in the last 2 s at 3 kHz ({got:,} of {put:,} in all)"
    # and the stall did congest the router's queue (else the test shows nothing)
    assert got < put, f"the client received all {put:,}: no congestion"
