"""The coordinator's telemetry store: ground truth by step, and e_i computed from it.

Every array is allocated at construction (K steps, NaN until the step's row arrives), so
nothing appears lazily. With ``every = N`` (``--record-every N``) only the rows of steps
k % N == 0 are kept (row k // N: memory K / N), while `have` still marks every step that
arrived, so step counts stay exact; `row_dt` is the spacing of the kept rows. `add` stores a batch (shared/wire.py TelemetryBatch) and feeds the
recorder; `tracking_errors` fills e_i[k] = Ds x_i + Dw w_i + D0 x0 (agent.plant.tracking_error)
for every step whose agent and leader rows are both in.
"""
from __future__ import annotations

import numpy as np

from shared import wire
from shared.keys import LEADER_ID
from agent.plant import tracking_error


class TelemetryStore:
    """x, w, u, z per agent and x0, by step; `have[n][k]`: node n's row of step k arrived."""

    def __init__(self, fleet, K: int, recorder=None, every: int = 1):
        A, ids = fleet.agents, list(fleet.scenario.agent_ids)
        self.fleet, self.K, self.ids, self.rec = fleet, K, ids, recorder
        self.every = int(every)
        self.row_dt = float(fleet.scenario.dt) * self.every
        R = -(-K // self.every)                   # kept rows: steps 0, N, 2N, ...
        self.X = {i: np.full((R, A[i].n), np.nan) for i in ids}
        self.W = {i: np.full((R, A[i].q), np.nan) for i in ids}
        self.U = {i: np.full((R, A[i].m), np.nan) for i in ids}
        self.Z = {i: np.full((R, A[i].nz), np.nan) for i in ids}
        self.E = {i: np.full((R, A[i].Ds.shape[0]), np.nan) for i in ids}
        self.X0 = np.full((R, fleet.leader.A0d.shape[0]), np.nan)
        self.have = {n: np.zeros(K, bool) for n in [LEADER_ID] + ids}
        self.slots = None          # coordinator.trajectories.TrajectorySlots of a rotated run
        self.dims = {i: (A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2, A[i].p2) for i in ids}

    def add(self, nid: int, data: bytes) -> None:
        """A batch of telemetry rows of node `nid`, stored by step. Raises wire.Invalid."""
        if nid == LEADER_ID:
            steps, rows = wire.decode_telemetry(data, wire.TELEM_LEADER, 0, self.X0.shape[1])
            if steps[-1] >= self.K:
                raise wire.Invalid("step")
            N = self.every
            for k, x0 in zip(steps.tolist(), rows):
                if k % N == 0:
                    self.X0[k // N] = x0
                self.have[0][k] = True
                if self.rec is not None:
                    self.rec.add_leader_sample(k, x0)
            if self.slots is not None:
                self.slots.observe(steps)
            return
        dims = self.dims[nid]
        steps, rows = wire.decode_telemetry(data, wire.TELEM_AGENT, nid, sum(dims))
        if steps[-1] >= self.K:
            raise wire.Invalid("step")
        cuts = np.cumsum(dims)[:-1]
        N = self.every
        for k, row in zip(steps.tolist(), rows):
            v = np.split(row, cuts)
            if k % N == 0:
                r = k // N
                self.X[nid][r], self.W[nid][r], self.U[nid][r], self.Z[nid][r] = v[0], v[1], v[2], v[3]
            self.have[nid][k] = True
            if self.rec is not None:
                self.rec.add_agent_sample(nid, k, *v)
        if self.slots is not None:
            self.slots.observe(steps)

    def both(self, i: int) -> np.ndarray:
        """Kept rows (steps 0, N, 2N, ...) whose rows of agent i and of the leader are both in."""
        return (self.have[i] & self.have[LEADER_ID])[::self.every]

    def rows(self, a: int, b: int) -> slice:
        """The kept rows of the steps a <= k < b."""
        N = self.every
        return slice(-(-a // N), -(-b // N))

    def tracking_errors(self) -> dict[int, np.ndarray]:
        """e_i by step (NaN where a row is missing), into self.E; returns it."""
        for i in self.ids:
            b, e = self.fleet.agents[i], self.E[i]
            for k in np.flatnonzero(self.both(i)):
                e[k] = tracking_error(b, self.X[i][k], self.W[i][k], self.X0[k])
        return self.E

    def save(self, path: str) -> None:
        """e, x, w, u, z per agent and x0 into an .npz file; `every` (the step spacing of the
        rows) with them."""
        arrays = {"x0": self.X0, "every": np.array(self.every)}
        for i in self.ids:
            arrays[f"e_{i}"] = self.E[i]
            arrays[f"x_{i}"], arrays[f"w_{i}"] = self.X[i], self.W[i]
            arrays[f"u_{i}"], arrays[f"z_{i}"] = self.U[i], self.Z[i]
        np.savez(path, **arrays)
