"""The coordinator's telemetry store: ground truth by step, and e_i computed from it.

An agent whose plant reports no ground truth sends TELEM_MEASURED rows (u, z, y_s, y_d,
yhat): its x, w and e_i stay NaN, its measured residual r = y_d - yhat is kept (`R`).

Every array is allocated at construction (K steps, NaN until the step's row arrives), so
nothing appears lazily. With ``every = N`` (``--record-every N``) only the rows of steps
k % N == 0 are kept (row k // N: memory K / N), while `have` still marks every step that
arrived, so step counts stay exact; `row_dt` is the spacing of the kept rows. `add` stores a batch (shared/wire.py TelemetryBatch) and feeds the
recorder; `tracking_errors` fills e_i[k] = Ds x_i + Dw w_i + D0 x0 (agent.plant.tracking_error)
for every step whose agent row is in. The leader's row of a step whose telemetry never came
(the leader down, or its samples lost) is its exact state from its model and x0(0)
(`fill_leader`, shared/exosystem.py), so e_i covers every step an agent ran.
"""
from __future__ import annotations

import numpy as np

from shared import wire
from shared.keys import LEADER_ID, node_ids
from agent.plant import tracking_error


class TelemetryStore:
    """x, w, u, z per agent and x0, by step; `have[n][k]`: node n's row of step k arrived."""

    def __init__(self, fleet, K: int, recorder=None, every: int = 1):
        A, ids = fleet.agents, list(fleet.scenario.agent_ids)
        self.fleet, self.K, self.ids, self.rec = fleet, K, ids, recorder
        self.every = int(every)
        self.row_dt = float(fleet.scenario.dt) * self.every
        nr = -(-K // self.every)                  # kept rows: steps 0, N, 2N, ...
        self.X = {i: np.full((nr, A[i].n), np.nan) for i in ids}
        self.W = {i: np.full((nr, A[i].q), np.nan) for i in ids}
        self.U = {i: np.full((nr, A[i].m), np.nan) for i in ids}
        self.Z = {i: np.full((nr, A[i].nz), np.nan) for i in ids}
        self.E = {i: np.full((nr, A[i].Ds.shape[0]), np.nan) for i in ids}
        self.X0 = np.full((nr, fleet.leader.A0d.shape[0]), np.nan)
        self.R = {i: np.full((nr, A[i].p2), np.nan) for i in ids}      # measured residual y_d - yhat
        # np.full, not np.zeros: written now, so the whole store is resident from the start
        # (np.zeros' untouched pages became resident step by step: ~10 B per step, a steady
        # ~1 KB/s of RSS growth at 100 Hz in a realtime run, bench/bench_memory.py)
        self.have = {n: np.full(K, False) for n in node_ids(ids)}
        self.computed0 = np.full(K, False)       # x0 of these steps from the model, not telemetry
        self.truth = {i: np.full(nr, False) for i in ids}              # the kept row had ground truth
        self.slots = None          # coordinator.analysis.trajectories.TrajectorySlots of a rotated run
        self.dims = {i: wire.agent_row_widths(A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2) for i in ids}
        self.dims_m = {i: wire.agent_row_widths(A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2, truth=False)
                       for i in ids}
        # the row's `exact` flag (shared/wire.py agent_row_widths): z of the kept row reached
        # by the lockstep computation
        self.exact = {i: np.full(nr, False) for i in ids}

    def add(self, nid: int, data: bytes) -> None:
        """A batch of telemetry rows of node `nid`, stored by step; a row of a step already
        stored is skipped (the same batch again: journal, cache). Raises wire.Invalid."""
        if nid == LEADER_ID:
            steps, rows = wire.decode_telemetry(data, wire.TELEM_LEADER, 0, self.X0.shape[1])
            if steps[-1] >= self.K:
                raise wire.Invalid("step")
            N = self.every
            for k, x0 in zip(steps.tolist(), rows):
                if self.have[0][k]:          # had already (a resumed coordinator: journal + cache)
                    continue
                if k % N == 0:
                    self.X0[k // N] = x0
                self.have[0][k] = True
                if self.rec is not None:
                    self.rec.add_leader_sample(k, x0)
            if self.slots is not None:
                self.slots.observe(steps)
            return
        measured = wire.decode(data)[1] == wire.TELEM_MEASURED     # no ground truth (docs/plants.md)
        dims = self.dims_m[nid] if measured else self.dims[nid]
        steps, rows = wire.decode_telemetry(data, wire.TELEM_MEASURED if measured else wire.TELEM_AGENT,
                                            nid, sum(dims))
        if steps[-1] >= self.K:
            raise wire.Invalid("step")
        flags = rows[:, -1]
        if not np.all((flags == 0.0) | (flags == 1.0)):
            raise wire.Invalid("dims", "telemetry exact flag not 0 or 1")
        # a batch at once (the coordinator of 1,000 agents spent its time splitting rows):
        # the same floats land in the same places as row by row
        edges = np.concatenate(([0], np.cumsum(dims)))
        have = self.have[nid]
        new = ~have[steps]
        ks, rs = steps[new], rows[new]
        f = [rs[:, a:b] for a, b in zip(edges[:-1], edges[1:])]
        if measured:
            f = [None, None] + f
        N = self.every
        kept = ks % N == 0
        r = ks[kept] // N
        if len(r):
            if not measured:
                self.X[nid][r], self.W[nid][r] = f[0][kept], f[1][kept]
                self.truth[nid][r] = True
            self.U[nid][r], self.Z[nid][r] = f[2][kept], f[3][kept]
            self.R[nid][r] = f[5][kept] - f[6][kept]
            self.exact[nid][r] = f[7][kept, 0] == 1.0
        have[ks] = True
        if self.rec is not None:
            for j, k in enumerate(ks.tolist()):
                self.rec.add_agent_sample(nid, k, *(None if v is None else v[j] for v in f[:7]))
        if self.slots is not None:
            self.slots.observe(steps)

    def both(self, i: int) -> np.ndarray:
        """Kept rows (steps 0, N, 2N, ...) whose rows of agent i and of the leader (telemetry
        or model) are both in."""
        return (self.have[i] & (self.have[LEADER_ID] | self.computed0))[::self.every]

    def rows(self, a: int, b: int) -> slice:
        """The kept rows of the steps a <= k < b."""
        N = self.every
        return slice(-(-a // N), -(-b // N))

    def fill_leader(self) -> int:
        """x0 of every step some agent ran but whose leader telemetry is missing, from the
        leader's model (bit-identical to what the leader would have sent). Returns the count."""
        from shared.exosystem import LeaderTrajectory
        need = np.zeros(self.K, bool)
        for i in self.ids:
            need |= self.have[i]
        need &= ~self.have[LEADER_ID] & ~self.computed0
        ks = np.flatnonzero(need)
        kept = ks[ks % self.every == 0]
        if len(kept):
            L = self.fleet.leader
            self.X0[kept // self.every] = LeaderTrajectory(L.A0d, L.x_init).states(kept)
        self.computed0[ks] = True
        return len(ks)

    def tracking_errors(self) -> dict[int, np.ndarray]:
        """e_i by step (NaN where the agent's row is missing), into self.E; returns it."""
        self.fill_leader()
        for i in self.ids:
            b, e = self.fleet.agents[i], self.E[i]
            for k in np.flatnonzero(self.both(i) & self.truth[i]):
                e[k] = tracking_error(b, self.X[i][k], self.W[i][k], self.X0[k])
        return self.E

    def save(self, path: str) -> None:
        """e, x, w, u, z per agent (and `exact`, the rows' flag) and x0 into an .npz file;
        `every` (the step spacing of the rows) with them."""
        arrays = {"x0": self.X0, "every": np.array(self.every)}
        for i in self.ids:
            arrays[f"e_{i}"] = self.E[i]
            arrays[f"x_{i}"], arrays[f"w_{i}"] = self.X[i], self.W[i]
            arrays[f"u_{i}"], arrays[f"z_{i}"] = self.U[i], self.Z[i]
            arrays[f"exact_{i}"] = self.exact[i]
        np.savez(path, **arrays)
