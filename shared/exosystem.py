"""The leader's exact state at any step, from its model and x0(0) alone.

The group exosystem is autonomous, x0[k+1] = A0d x0[k] (the sampled eq:exo-leader,
A0d = expm(A0 dt)), so its state at step k is a pure function of (A0d, x0(0), k). A
restarted leader takes x0[J] from here for its rejoin step J (no checkpoint), and the
coordinator and the recorder take the leader's ground truth from here for the steps whose
telemetry is missing (the leader down, or its samples lost).

"Exact" means bit for bit what the leader process computes: the same product, in the same
order (`advance`, which `agent.plant.LeaderStep` uses), k times from x0(0) - not
expm(A0 k dt) x0(0), which differs in the last bits and would break the lockstep-equals-
simulation check. k products of an n0 x n0 matrix: microseconds per step; `LeaderTrajectory`
keeps what it has computed so that a gap of many steps costs one pass.
"""
from __future__ import annotations

import numpy as np


def advance(A0d: np.ndarray, x0: np.ndarray, out: np.ndarray) -> np.ndarray:
    """One step of the leader exosystem: out = A0d x0 (the one definition of it)."""
    return np.matmul(A0d, x0, out=out)


def leader_state(A0d: np.ndarray, x_init: np.ndarray, k: int) -> np.ndarray:
    """x0[k] = A0d^k x0(0), computed as k steps of `advance` (bit-identical to the leader).

    Parameters
    ----------
    A0d : (n0, n0) array, the sampled leader matrix.
    x_init : (n0,) array, x0(0).
    k : step, k >= 0.
    """
    if k < 0:
        raise ValueError(f"leader_state: step {k} < 0")
    x = np.array(x_init, dtype=float)
    nxt = np.zeros_like(x)
    for _ in range(int(k)):
        advance(A0d, x, nxt)
        x, nxt = nxt, x
    return x


class LeaderTrajectory:
    """x0[k] for any k, computed once in order and kept (steps 0 .. the highest asked)."""

    def __init__(self, A0d: np.ndarray, x_init: np.ndarray):
        self.A0d = np.asarray(A0d, dtype=float)
        x = np.array(x_init, dtype=float)
        self._x = np.zeros((64, x.shape[0]))
        self._x[0] = x
        self._n = 1
        self._tmp = np.zeros_like(x)

    def at(self, k: int) -> np.ndarray:
        """x0[k] (a view into the kept trajectory: copy it to keep it)."""
        if k < 0:
            raise ValueError(f"LeaderTrajectory: step {k} < 0")
        if k >= self._n:
            if k >= len(self._x):
                grown = np.zeros((max(2 * len(self._x), k + 1), self._x.shape[1]))
                grown[:self._n] = self._x[:self._n]
                self._x = grown
            for j in range(self._n, k + 1):
                # through a separate buffer, exactly as the leader's ping-pong arrays
                advance(self.A0d, self._x[j - 1], self._tmp)
                self._x[j] = self._tmp
            self._n = k + 1
        return self._x[k]

    def states(self, ks) -> np.ndarray:
        """x0 of each step in ks, as rows."""
        ks = np.asarray(ks, dtype=np.int64)
        if len(ks):
            self.at(int(ks.max()))
        return self._x[ks].copy()
