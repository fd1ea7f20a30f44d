"""The executed network's step map as a sparse matrix: memory and time linear in agents + edges.

`shared.certificate.step_blocks` is the one definition of the blocks; `step_matrix` adds
them into a dense matrix, `sparse_step_matrix` here assembles the same blocks as a CSR
matrix. The two are equal entry for entry: at most two blocks add into one entry (an
agent's own (z, x) and (z, z) terms), and a sum of two floats does not depend on its order.
The fused simulator (coordinator/analysis/reference.py::fused_states) propagates the whole network
with one sparse product per step instead of dense block powers (64 N^2 floats per graph:
857 MB at 100 agents, out of reach at 1,000).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from shared.certificate import step_blocks, step_dim


def sparse_step_matrix(bundles, adjacency: np.ndarray, delay: int, leader=None) -> sp.csr_matrix:
    """`shared.certificate.step_matrix` as a CSR matrix (exact zeros left out)."""
    N = step_dim(bundles, delay, leader)
    rows, cols, vals = [], [], []
    for r, c, blk in step_blocks(bundles, adjacency, delay, leader):
        i, j = np.nonzero(blk)
        if i.size:
            rows.append(i + r)
            cols.append(j + c)
            vals.append(blk[i, j])
    if not rows:
        return sp.csr_matrix((N, N))
    M = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(N, N))
    M = M.tocsr()
    M.sum_duplicates()
    return M
