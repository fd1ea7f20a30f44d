"""The agent's checkpoint: a named record, written atomically (tmp file + rename).

It holds the plant state after step k (x[k+1], w[k+1]), u[k], and the observer state z of
step `z_step` (k + 1 once step k's advance is done, k while it is pending). A restarted
agent (`cornet agent --rejoin --checkpoint FILE`) restores it (agent/process.py: restore).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import msgpack
import numpy as np

VERSION = 2


class Checkpoint(NamedTuple):
    step: int            # k: the last step whose plant update is in x, w
    x: np.ndarray        # plant state x[k+1]
    w: np.ndarray        # offset exosystem state w[k+1]
    u: np.ndarray        # input u[k], held while the process was down
    z: np.ndarray        # observer state of step z_step
    z_step: int


def write(path: str, ck: Checkpoint) -> None:
    """Write `ck` to `path` atomically (tmp file, then os.replace)."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(msgpack.packb([VERSION, ck.step, ck.x.tobytes(), ck.w.tobytes(), ck.u.tobytes(),
                                ck.z.tobytes(), ck.z_step]))
    os.replace(tmp, path)


def read(path: str, shapes: dict[str, tuple]) -> Checkpoint:
    """The checkpoint of `path`, its vectors checked against `shapes` (x, w, u, z).
    Raises OSError, ValueError (or msgpack's errors) when it is missing or unreadable."""
    v, k, x, w, ub, zb, z_step = msgpack.unpackb(Path(path).read_bytes())
    x, w, u, z = (np.frombuffer(a, "<f8").copy() for a in (x, w, ub, zb))
    if (v != VERSION or x.shape != shapes["x"] or w.shape != shapes["w"] or u.shape != shapes["u"]
            or z.shape != shapes["z"] or not isinstance(z_step, int)):
        raise ValueError("shape")
    return Checkpoint(k, x, w, u, z, z_step)
