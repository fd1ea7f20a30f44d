"""The coordinator's telemetry store: ground truth by step, and e_i computed from it.

Every array is allocated at construction (K steps, NaN until the step's row arrives), so
nothing appears lazily: `add` stores a batch (shared/wire.py TelemetryBatch) and feeds the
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

    def __init__(self, fleet, K: int, recorder=None):
        A, ids = fleet.agents, list(fleet.scenario.agent_ids)
        self.fleet, self.K, self.ids, self.rec = fleet, K, ids, recorder
        self.X = {i: np.full((K, A[i].n), np.nan) for i in ids}
        self.W = {i: np.full((K, A[i].q), np.nan) for i in ids}
        self.U = {i: np.full((K, A[i].m), np.nan) for i in ids}
        self.Z = {i: np.full((K, A[i].nz), np.nan) for i in ids}
        self.E = {i: np.full((K, A[i].Ds.shape[0]), np.nan) for i in ids}
        self.X0 = np.full((K, fleet.leader.A0d.shape[0]), np.nan)
        self.have = {n: np.zeros(K, bool) for n in [LEADER_ID] + ids}
        self.dims = {i: (A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2, A[i].p2) for i in ids}

    def add(self, nid: int, data: bytes) -> None:
        """A batch of telemetry rows of node `nid`, stored by step. Raises wire.Invalid."""
        if nid == LEADER_ID:
            steps, rows = wire.decode_telemetry(data, wire.TELEM_LEADER, 0, self.X0.shape[1])
            if steps[-1] >= self.K:
                raise wire.Invalid("step")
            for k, x0 in zip(steps.tolist(), rows):
                self.X0[k] = x0
                self.have[0][k] = True
                if self.rec is not None:
                    self.rec.add_leader_sample(k, x0)
            return
        dims = self.dims[nid]
        steps, rows = wire.decode_telemetry(data, wire.TELEM_AGENT, nid, sum(dims))
        if steps[-1] >= self.K:
            raise wire.Invalid("step")
        cuts = np.cumsum(dims)[:-1]
        for k, row in zip(steps.tolist(), rows):
            v = np.split(row, cuts)
            self.X[nid][k], self.W[nid][k], self.U[nid][k], self.Z[nid][k] = v[0], v[1], v[2], v[3]
            self.have[nid][k] = True
            if self.rec is not None:
                self.rec.add_agent_sample(nid, k, *v)

    def both(self, i: int) -> np.ndarray:
        """Steps whose rows of agent i and of the leader are both in."""
        return self.have[i] & self.have[LEADER_ID]

    def tracking_errors(self) -> dict[int, np.ndarray]:
        """e_i by step (NaN where a row is missing), into self.E; returns it."""
        for i in self.ids:
            b, e = self.fleet.agents[i], self.E[i]
            for k in np.flatnonzero(self.both(i)):
                e[k] = tracking_error(b, self.X[i][k], self.W[i][k], self.X0[k])
        return self.E

    def save(self, path: str) -> None:
        """e, x, w, u, z per agent and x0 into an .npz file."""
        arrays = {"x0": self.X0}
        for i in self.ids:
            arrays[f"e_{i}"] = self.E[i]
            arrays[f"x_{i}"], arrays[f"w_{i}"] = self.X[i], self.W[i]
            arrays[f"u_{i}"], arrays[f"z_{i}"] = self.U[i], self.Z[i]
        np.savez(path, **arrays)
