"""One agent's samples between two sends of the recorder, preallocated."""
from __future__ import annotations

import numpy as np

from coordinator.record.blueprint import entity_paths


class AgentBuffer:
    """One agent's samples since the last send, one row [x, w, u, z, y_d, yhat] per sample
    in arrival order, and the rows (`late`) whose leader sample had not arrived by then."""

    def __init__(self, bundle, cap: int):
        b = bundle
        self.b = b
        self.id = b.agent_id
        self.paths = entity_paths(b.agent_id)
        self.Ds, self.Dw, self.D0 = (np.asarray(b.Ds, float), np.asarray(b.Dw, float), np.asarray(b.D0, float))
        self.W, self.E = np.asarray(b.W, float), np.asarray(b.E, float)
        self.q = b.q
        sizes = {"x": b.n, "w": b.q, "u": b.m, "z": self.E.shape[1], "y_d": b.p2, "yhat": b.p2}
        self.sizes = sizes
        off, self.sl = 0, {}
        for name, s in sizes.items():
            self.sl[name] = slice(off, off + s)
            off += s
        self.rows = np.zeros((cap, off))
        self.ks = np.zeros(cap, np.int64)
        self.count = 0
        self.late_k = np.zeros(0, np.int64)
        self.late = np.zeros((0, off))
        self.no_x, self.no_w = np.full(b.n, np.nan), np.full(b.q, np.nan)   # no ground truth
        self.said_no_truth = False
