"""A live viewer: `cornet run --connect URL` streams the coordinator's recording and each
agent's own entities (`cornet agent --rerun-connect URL --run-id ID`) into one recording."""
import signal
import subprocess
import sys

import pytest

from test_recorder import ROOT, free_port, read_rrd, rerun_binary, wait_for_port

# the viewer saves without a footer when interrupted (its own format); the reader scans it
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")


def test_run_connect_merges_recorder_and_agent_side_entities(tmp_path):
    port = free_port()
    out = tmp_path / "viewer.rrd"
    viewer = subprocess.Popen([str(rerun_binary()), "--port", str(port), "--save", str(out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-2.toml",
                            "--duration", "3", "--json", "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
    finally:
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(timeout=10)
        except subprocess.TimeoutExpired:
            viewer.kill()
    got = read_rrd(out)
    steps = 300
    for i in (1, 2, 3):
        assert sorted(got[f"agents/{i}/e"]) == list(range(steps))          # the recorder's, from telemetry
        assert len(got[f"agents/{i}/agent/r"]) > 0                         # the agent's own logger


def test_run_stopped_with_sigterm_leaves_a_complete_recording(tmp_path):
    """SIGTERM once the fleet has run a few hundred steps (seen on agent 1's telemetry by
    a monitor session the fleet joins, not guessed with a fixed sleep: at load ~130 the
    fleet had not started after 6 s)."""
    import time
    import uuid

    import msgpack
    import zenoh

    from shared.keys import FleetKeys
    from test_recorder import verify
    from zenoh_util import listening_peer
    rrd = tmp_path / "run.rrd"
    fleet = f"sigterm-{uuid.uuid4().hex[:8]}"
    conf, ep = listening_peer()
    with zenoh.open(conf) as monitor:
        seen = {"k": -1}
        sub = monitor.declare_subscriber(FleetKeys(fleet).telemetry(1), lambda smp: seen.__setitem__(
            "k", max(seen["k"], msgpack.unpackb(smp.payload.to_bytes())[3])))
        p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml",
                              "--run-mode", "realtime", "--duration", "60", "--json", "--rrd", str(rrd), "--fleet", fleet,
                              "--connect", ep], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 90
            while seen["k"] < 300 and time.monotonic() < deadline and p.poll() is None:
                time.sleep(0.1)
            assert seen["k"] >= 300, "the fleet did not reach step 300"
            p.send_signal(signal.SIGTERM)
            out, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                p.kill()
        del sub
    assert p.returncode != 0                # interrupted, and says so
    verify(rrd)
    got = read_rrd(rrd)
    # the recorder may trail the telemetry on a loaded machine, but 300 steps were sent
    assert len(got["agents/1/e"]) > 50
