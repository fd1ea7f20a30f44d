"""Trajectory files of a long run: the coordinator's rows written slot by slot as the run
passes them (``--rotate-seconds S`` / ``--rotate-mb MB`` of `cornet run` and `cornet coordinator`),
instead of one trajectories.npz at the end.

Slot j holds the steps [j S, (j + 1) S) (the kept rows of them, with ``--record-every``);
it is written as ``<stem>-<j:04d>.npz`` once the telemetry has run one more slot past its
end (rows of a slower node arrive within that), and the rest at the end of the run. Each
file is complete on its own: ``steps`` (the step of every row), ``every``, ``x0`` and
e, x, w, u, z per agent, NaN where a row never came. A row that arrives after its slot was
written stays in memory (the summary uses it) and is counted in `late_rows`.

`read_saved` reads either form (one file, or the slot files of a stem) as one set of rows.
"""
from __future__ import annotations

import glob
import os

import numpy as np

from agent.plant import tracking_error_rows


def slot_steps_for(store, dt: float, rotate_seconds: float | None, rotate_bytes: int | None) -> int | None:
    """Steps per slot for --rotate-seconds (of run time) and/or --rotate-mb (the rows of a
    slot take 8 bytes per float): the smaller, at least one kept row."""
    cands = []
    if rotate_seconds:
        cands.append(int(round(rotate_seconds / dt)))
    if rotate_bytes:
        per_row = 8 * (store.X0.shape[1] + 1 + sum(store.X[i].shape[1] + store.W[i].shape[1] + store.U[i].shape[1]
                                                   + store.Z[i].shape[1] + store.E[i].shape[1] for i in store.ids))
        cands.append(max(1, rotate_bytes // per_row) * store.every)
    if not cands:
        return None
    return max(store.every, min(cands))


class TrajectorySlots:
    """Writes the rows of `store` (coordinator.runtime.telemetry.TelemetryStore) in slot files."""

    def __init__(self, store, path: str, slot_steps: int):
        self.store, self.S = store, int(slot_steps)
        stem, ext = os.path.splitext(str(path))
        self.stem, self.ext = stem, ext or ".npz"
        self.next = 0                     # the first slot not yet written
        self.files: list[str] = []
        self.late_rows = 0
        self.slots = -(-store.K // self.S)

    def path(self, j: int) -> str:
        return f"{self.stem}-{j:04d}{self.ext}"

    def observe(self, steps: np.ndarray) -> None:
        """Telemetry rows of these steps have been stored: count those whose slot is already
        on disk, and write every slot the telemetry has run a whole slot past."""
        self.late_rows += int((steps < self.next * self.S).sum())
        k = int(steps.max())
        while self.next < self.slots and (self.next + 2) * self.S - 1 <= k:
            self._write(self.next)
            self.next += 1

    def finish(self) -> list[str]:
        """Write the slots not yet written (the end of the run); the list of files."""
        while self.next < self.slots:
            self._write(self.next)
            self.next += 1
        return self.files

    def _write(self, j: int) -> None:
        st = self.store
        a, b = j * self.S, min((j + 1) * self.S, st.K)
        rows = st.rows(a, b)
        arrays = {"steps": np.arange(rows.start, rows.stop, dtype=np.int64) * st.every,
                  "every": np.array(st.every), "x0": st.X0[rows]}
        for i in st.ids:
            bd = st.fleet.agents[i]
            arrays[f"e_{i}"] = tracking_error_rows(bd.Ds, bd.Dw, bd.D0, st.X[i][rows], st.W[i][rows], st.X0[rows])
            arrays[f"x_{i}"], arrays[f"w_{i}"] = st.X[i][rows], st.W[i][rows]
            arrays[f"u_{i}"], arrays[f"z_{i}"] = st.U[i][rows], st.Z[i][rows]
            arrays[f"exact_{i}"] = st.exact[i][rows]
        path = self.path(j)
        tmp = f"{path}.tmp{self.ext}"
        np.savez(tmp, **arrays)
        os.replace(tmp, path)             # a reader sees a whole slot file or none
        self.files.append(path)


def saved_files(path: str) -> list[str]:
    """The trajectory file `path`, or, when it was rotated, its slot files in order."""
    if os.path.exists(path):
        return [path]
    stem, ext = os.path.splitext(str(path))
    return sorted(glob.glob(f"{glob.escape(stem)}-[0-9][0-9][0-9][0-9]{ext or '.npz'}"))


def read_saved(path: str) -> dict[str, np.ndarray]:
    """The rows of one trajectory file or of all slot files of a stem, concatenated in step
    order; `every` as an int."""
    files = saved_files(path)
    if not files:
        raise FileNotFoundError(path)
    parts = [np.load(f) for f in files]
    out: dict = {"every": int(parts[0]["every"]) if "every" in parts[0].files else 1}
    for key in parts[0].files:
        if key != "every":
            out[key] = np.concatenate([p[key] for p in parts]) if len(parts) > 1 else parts[0][key]
    return out
