"""The coordinator's telemetry store: ground truth by step, and e_i computed from it.

Every array is allocated at construction (K steps, NaN until the step's row arrives), so
nothing appears lazily: `add` stores a batch (shared/wire.py TelemetryBatch) and feeds the
recorder; `tracking_errors` fills e_i[k] = Ds x_i + Dw w_i + D0 x0 (agent.plant.tracking_error)
for every step whose agent row is in. The leader's row of a step whose telemetry never came
(the leader down, or its samples lost) is its exact state from its model and x0(0)
(`fill_leader`, shared/exosystem.py), so e_i covers every step an agent ran.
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
        self.computed0 = np.zeros(K, bool)       # x0 of these steps from the model, not telemetry
        self.dims = {i: (A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2, A[i].p2) for i in ids}

    def add(self, nid: int, data: bytes) -> None:
        """A batch of telemetry rows of node `nid`, stored by step; a row of a step already
        stored is skipped (the same batch again: journal, cache). Raises wire.Invalid."""
        if nid == LEADER_ID:
            steps, rows = wire.decode_telemetry(data, wire.TELEM_LEADER, 0, self.X0.shape[1])
            if steps[-1] >= self.K:
                raise wire.Invalid("step")
            for k, x0 in zip(steps.tolist(), rows):
                if self.have[0][k]:          # had already (a resumed coordinator: journal + cache)
                    continue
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
        have = self.have[nid]
        for k, row in zip(steps.tolist(), rows):
            if have[k]:
                continue
            v = np.split(row, cuts)
            self.X[nid][k], self.W[nid][k], self.U[nid][k], self.Z[nid][k] = v[0], v[1], v[2], v[3]
            self.have[nid][k] = True
            if self.rec is not None:
                self.rec.add_agent_sample(nid, k, *v)

    def both(self, i: int) -> np.ndarray:
        """Steps whose rows of agent i and of the leader (telemetry or model) are both in."""
        return self.have[i] & (self.have[LEADER_ID] | self.computed0)

    def fill_leader(self) -> int:
        """x0 of every step some agent ran but whose leader telemetry is missing, from the
        leader's model (bit-identical to what the leader would have sent). Returns the count."""
        from shared.exosystem import LeaderTrajectory
        need = np.zeros(self.K, bool)
        for i in self.ids:
            need |= self.have[i]
        need &= ~self.have[LEADER_ID] & ~self.computed0
        ks = np.flatnonzero(need)
        if len(ks):
            L = self.fleet.leader
            self.X0[ks] = LeaderTrajectory(L.A0d, L.x_init).states(ks)
            self.computed0[ks] = True
        return len(ks)

    def tracking_errors(self) -> dict[int, np.ndarray]:
        """e_i by step (NaN where the agent's row is missing), into self.E; returns it."""
        self.fill_leader()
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
