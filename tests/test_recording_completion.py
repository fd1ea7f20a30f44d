"""A recording whose writer was killed (no footer) is found and completed, nothing lost
(coordinator/record/rrd_repair.py): unit-level on a SIGKILLed recorder, and through `cornet run`
when its coordinator is killed by hand (not by a fault plan)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from coordinator.record.rrd_repair import complete_recording, complete_recordings, incomplete_path, rerun_cli, verify
from proc_util import child_with
from test_recorder import read_rrd

ROOT = Path(__file__).resolve().parents[1]

KILLED_WRITER = """
import os, signal, sys
sys.path.insert(0, {tests!r})
import test_recorder_long_runs as t
from coordinator.record.recorder import FleetRecorder
fleet = t.small_fleet()
rec = FleetRecorder(fleet, "killed", rrd=sys.argv[1], batch_steps=100)
t.feed(rec, fleet, 1050, switch_every=700)
rec._file.flush()
os.kill(os.getpid(), signal.SIGKILL)
"""


def _killed_recording(path: Path) -> None:
    r = subprocess.run([sys.executable, "-c", KILLED_WRITER.format(tests=str(ROOT / "tests")), str(path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr


def test_a_recording_without_footer_is_completed_and_the_original_kept(tmp_path):
    rrd = tmp_path / "k.rrd"
    _killed_recording(rrd)
    cli = rerun_cli()
    ok, why = verify(cli, str(rrd))
    assert not ok and "footer" in why.lower(), why
    before = rrd.read_bytes()
    steps_before = read_rrd(rrd)                 # what the killed file holds, read as it is
    line = complete_recording(cli, str(rrd))
    assert line and "was incomplete" in line and "kept as" in line, line
    assert verify(cli, str(rrd))[0]
    assert Path(incomplete_path(str(rrd))).read_bytes() == before      # the original, byte for byte
    got = read_rrd(rrd)
    assert set(got) == set(steps_before)
    for ent, ks in steps_before.items():         # every sample the killed file held is there
        assert got[ent] == ks, ent
    assert len(steps_before["leader/y"]) >= 900        # about ten batches of 100 were sent before the kill
    assert complete_recording(cli, str(rrd)) is None                   # complete now: nothing to do
    assert complete_recordings(str(tmp_path / "*.rrd")) == []          # the kept original is not touched


def test_cornet_run_whose_coordinator_is_killed_says_so_and_completes_the_recording(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "run", "scenarios/paper-example-1.toml",
                          "--duration", "2000", "--timeout", "1", "--out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        rrd = out / "run.rrd"
        deadline = time.monotonic() + 60
        while not (rrd.exists() and rrd.stat().st_size > 300_000):    # batches are being written
            assert time.monotonic() < deadline and p.poll() is None, "the recording did not grow"
            time.sleep(0.1)
        co = child_with(p.pid, ["coordinator"])
        os.kill(co, signal.SIGKILL)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 1, err
        assert "the coordinator failed (status -9)" in err, err
        assert f"{rrd} was incomplete" in err and "rewritten complete" in err, err
        cli = rerun_cli()
        assert verify(cli, str(rrd))[0]
        assert not verify(cli, incomplete_path(str(rrd)))[0]
        assert read_rrd(rrd)["leader/y"], "the completed recording holds the run's samples"
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
