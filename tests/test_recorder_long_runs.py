"""Long runs stay within a disk: decimation (--record-every) and rotation of the .rrd
(--rotate-mb, --rotate-seconds), each rotated file a complete recording of its own."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rerun.chunk import RrdReader

from coordinator.record.recorder import FleetRecorder
from test_recorder import RERUN, read_rrd, small_fleet, telemetry, verify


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
        feed(rec, fleet, 2000, switch_every=700)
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
        assert union[ent] == set(range(2000)), ent
    # --rotate-mb is a maximum (as RotatingFileHandler's maxBytes): a file is replaced before
    # the next batch would take it past the size (measured: 216-220 KB of the 256 KiB at 100
    # steps per batch, ~0.84 of it; each file starts with ~90 KB of blueprint and names). Every
    # file but the last is more than half full: the rotation is not early either
    sizes = [Path(f).stat().st_size for f in files]
    assert max(sizes) <= 2 ** 18 and all(s >= 2 ** 17 for s in sizes[:-1]), sizes


def test_rotation_by_time_splits_at_multiples_of_the_period(tmp_path):
    fleet = small_fleet()                      # dt = 0.01 s: 10 s = 1000 steps
    base = tmp_path / "t.rrd"
    with FleetRecorder(fleet, "rot-time", rrd=str(base), batch_steps=100, rotate_seconds=10.0) as rec:
        feed(rec, fleet, 2500)
        files = rec.files
    assert len(files) == 3, files              # [0, 10) [10, 20) [20, 25) s
    verify_each(files)
    for j, f in enumerate(files):
        ks = sorted(read_rrd(f)["leader/y"])
        assert ks[0] == 1000 * j and ks[-1] == min(1000 * (j + 1), 2500) - 1, (f, ks[0], ks[-1])


def test_trajectories_keep_every_nth_step_and_count_every_step():
    """coordinator.runtime.telemetry.TelemetryStore with every = N: rows of steps 0, N, 2N, ... hold
    exactly what was sent (e from them), `have` still counts every step, and the metrics'
    row spacing is N dt."""
    import numpy as np

    from agent.plant import tracking_error
    from coordinator.runtime.telemetry import TelemetryStore

    fleet = small_fleet()
    K, N = 230, 7
    full = TelemetryStore(fleet, K)
    dec = TelemetryStore(fleet, K, every=N)
    sent = {i: [] for i in fleet.agents}
    x0s = []
    for kind, args in telemetry(fleet, K):          # what _telemetry_messages sends, by step
        if kind == "leader":
            x0s.append(args[1])
        else:
            sent[args[0]].append(args[2:])
    for nid, data in _telemetry_messages(fleet, K):
        full.add(nid, data)
        dec.add(nid, data)
    E_full, E_dec = full.tracking_errors(), dec.tracking_errors()
    assert dec.X0.shape[0] == -(-K // N) and dec.row_dt == 0.07
    for i, b in fleet.agents.items():
        assert dec.have[i].sum() == K                        # every step counted
        for r, k in enumerate(range(0, K, N)):
            x, w = sent[i][k][0], sent[i][k][1]
            assert np.array_equal(dec.X[i][r], x) and np.array_equal(dec.U[i][r], sent[i][k][2])
            # the same e as the full store at that step, bit for bit (same function, same inputs)
            assert np.array_equal(E_dec[i][r], E_full[i][k])
            assert np.allclose(E_dec[i][r], tracking_error(b, x, w, x0s[k]), rtol=0, atol=0)
    assert dec.rows(0, K) == slice(0, -(-K // N)) and dec.rows(8, 15) == slice(2, 3)


def _telemetry_messages(fleet, K):
    """The wire batches (node, bytes) of a K-step lockstep run of `fleet`, in arrival order."""
    from shared import wire
    msgs = []
    lead = wire.TelemetryBatch(wire.TELEM_LEADER, 0, (2,), lambda d: msgs.append((0, d)))
    batches = {i: wire.TelemetryBatch(wire.TELEM_AGENT, i, wire.agent_row_widths(b.n, b.q, b.m, b.nz, b.p1, b.p2),
                                      lambda d, i=i: msgs.append((i, d))) for i, b in fleet.agents.items()}
    exact = np.ones(1)
    for kind, args in telemetry(fleet, K):
        if kind == "leader":
            lead.add(*args)
        else:
            batches[args[0]].add(*args[1:], exact)
    lead.flush()
    for b in batches.values():
        b.flush()
    return msgs


def test_rotated_trajectories_are_written_as_the_run_passes_and_read_back_whole(tmp_path):
    import numpy as np

    from coordinator.runtime.telemetry import TelemetryStore
    from coordinator.analysis.trajectories import TrajectorySlots, read_saved

    fleet = small_fleet()
    K, N, S = 400, 3, 60                       # 7 slots of 60 steps (the last one 40)
    store = TelemetryStore(fleet, K, every=N)
    slots = store.slots = TrajectorySlots(store, str(tmp_path / "traj.npz"), S)
    msgs = _telemetry_messages(fleet, K)
    half = len(msgs) // 2
    for nid, data in msgs[:half]:
        store.add(nid, data)
    written_midway = len(slots.files)
    assert 1 <= written_midway < 7              # streamed: some slots on disk before the end
    for nid, data in msgs[half:]:
        store.add(nid, data)
    files = slots.finish()
    assert len(files) == 7 and slots.late_rows == 0
    for j, f in enumerate(files):               # each file on its own: its steps, every, arrays
        z = np.load(f)
        assert z["steps"][0] == -(-j * S // N) * N and int(z["every"]) == N and z["steps"][-1] < min((j + 1) * S, K)
    got = read_saved(str(tmp_path / "traj.npz"))
    E = store.tracking_errors()
    assert np.array_equal(got["steps"], np.arange(0, K, N))
    for i in fleet.agents:
        assert np.array_equal(got[f"x_{i}"], store.X[i]) and np.array_equal(got[f"z_{i}"], store.Z[i])
        # e from the same rows by the vectorised formula: equal to the per-step one to rounding
        assert np.allclose(got[f"e_{i}"], E[i], rtol=1e-12, atol=1e-12)
    # a row of a slot already written (a very late batch) is counted, not lost from memory
    store.add(*msgs[0])
    assert slots.late_rows > 0
