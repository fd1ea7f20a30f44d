"""Long runs stay within a disk: decimation (--record-every) and rotation of the .rrd
(--rotate-mb, --rotate-seconds), each rotated file a complete recording of its own."""
from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from coordinator.recorder import FleetRecorder  # noqa: E402
from test_recorder import RERUN, read_rrd, small_fleet, telemetry, verify  # noqa: E402


def verify_each(files) -> None:
    """`rerun rrd verify` on every file (one call: it checks each file on its own)."""
    import subprocess
    res = subprocess.run([str(RERUN), "rrd", "verify", *map(str, files)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and f"{len(files)} files verified" in res.stdout + res.stderr, res.stderr


def feed(rec, fleet, steps: int, switch_every: int = 0) -> None:
    for kind, args in telemetry(fleet, steps):
        if kind == "leader":
            k = args[0]
            if switch_every and k % switch_every == 0:
                rec.topology(k, f"g{k // switch_every % 2}", [(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)][: 1 + k % 3])
            rec.add_leader_sample(*args)
        else:
            rec.add_agent_sample(*args)


def text_steps(path) -> list[int]:
    """Steps of the TextLog entries under `events`."""
    out = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == "events" and "step" in chunk.timeline_names:
            out += chunk.to_record_batch().column("step").to_pylist()
    return sorted(out)


def test_record_every_keeps_every_nth_step_and_every_event(tmp_path):
    fleet = small_fleet()
    path = tmp_path / "dec.rrd"
    with FleetRecorder(fleet, "dec", rrd=str(path), batch_steps=64, record_every=7) as rec:
        feed(rec, fleet, 500, switch_every=50)
        rec.event(333, "not on the decimated grid")
    verify(path)
    got = read_rrd(path)
    for ent in ("leader/y", "agents/1/y", "agents/2/e", "agents/3/estimate_error"):
        assert sorted(got[ent]) == list(range(0, 500, 7)), ent
    # topology events at every switch (multiples of 50, most not multiples of 7) and the event at 333
    assert text_steps(path) == sorted(list(range(0, 500, 50)) + [333])


def test_rotation_by_size_gives_complete_files_that_together_hold_every_step(tmp_path):
    fleet = small_fleet()
    base = tmp_path / "rot.rrd"
    with FleetRecorder(fleet, "rot-size", rrd=str(base), batch_steps=100, rotate_bytes=2 ** 18) as rec:
        feed(rec, fleet, 3000, switch_every=1000)
        files = rec.files
    assert len(files) >= 3 and files[0].endswith("rot-0000.rrd"), files
    union: dict[str, set] = {}
    verify_each(files)                               # each one valid on its own
    for f in files:
        got = read_rrd(f)
        assert got["leader/y"], f
        for ent, ks in got.items():
            union.setdefault(ent, set()).update(ks)
        # each file carries the topology in force when it starts: a graph view is never empty
        steps = text_steps(f)
        assert steps and steps[0] <= min(got["leader/y"]), (f, steps[:3])
    for ent in ("leader/y", "agents/1/y", "agents/3/e"):
        assert union[ent] == set(range(3000)), ent
    # the size is checked after each batch: a file exceeds it by at most about one batch. A
    # batch is 100 steps of 3 agents at the bytes per step this recording has (~1 KB per step
    # with the residual series: 3000 steps ~3 MB); the bound allows two batches, since the file's
    # size on disk lags what was sent by the sink's own buffering
    sizes = [Path(f).stat().st_size for f in files]
    batch = sum(sizes) / 3000 * 100
    assert all(s >= 2 ** 18 for s in sizes[:-1]) and max(sizes) < 2 ** 18 + 2 * batch, (sizes, batch)


def test_rotation_by_time_splits_at_multiples_of_the_period(tmp_path):
    fleet = small_fleet()                      # dt = 0.01 s: 10 s = 1000 steps
    base = tmp_path / "t.rrd"
    with FleetRecorder(fleet, "rot-time", rrd=str(base), batch_steps=100, rotate_seconds=10.0) as rec:
        feed(rec, fleet, 3500)
        files = rec.files
    assert len(files) == 4, files              # [0, 10) [10, 20) [20, 30) [30, 35) s, batch-aligned
    verify_each(files)
    for j, f in enumerate(files):
        ks = sorted(read_rrd(f)["leader/y"])
        assert ks[0] == 1000 * j and ks[-1] == min(1000 * (j + 1), 3500) - 1, (f, ks[0], ks[-1])
