"""An agent's checkpoint file: what a restarted agent restores (docs/faults.md, kill).

Format (msgpack array, version 2): ``[2, k, x, w, u, z, z_step]`` with x, w, u, z as
little-endian float64 bytes: the plant state after step k (x[k+1], w[k+1]), the input u[k]
held, and the observer state z of step `z_step`. Written to a temporary file and renamed
(atomic), read back by `decode`, which treats the file as outside data: anything but a
checkpoint of this agent's dimensions is a `CheckpointError` with the reason, never
another exception (the agent then starts afresh and says so).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import msgpack
import numpy as np

VERSION = 2
MAX_BYTES = 16 * 1024 * 1024


class CheckpointError(ValueError):
    """The checkpoint cannot be used; the message says why."""


@dataclass(frozen=True)
class Checkpoint:
    k: int               # last completed step
    x: np.ndarray        # plant state x[k+1]
    w: np.ndarray        # individual exosystem w[k+1]
    u: np.ndarray        # input u[k]
    z: np.ndarray        # observer state of step z_step
    z_step: int


def encode(k: int, x: np.ndarray, w: np.ndarray, u: np.ndarray, z: np.ndarray, z_step: int) -> bytes:
    f8 = lambda a: np.ascontiguousarray(a, "<f8").tobytes()  # noqa: E731
    return msgpack.packb([VERSION, int(k), f8(x), f8(w), f8(u), f8(z), int(z_step)])


def write(path: str, ck_bytes: bytes) -> None:
    """tmp file, then rename over `path` (a reader sees the old or the new file, whole)."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(ck_bytes)
    os.replace(tmp, path)


def decode(data: bytes, n: int, q: int, m: int, nz: int) -> Checkpoint:
    """A checkpoint of an agent with these dimensions, or CheckpointError."""
    if len(data) > MAX_BYTES:
        raise CheckpointError(f"{len(data):,} bytes, more than {MAX_BYTES:,}")
    try:
        doc = msgpack.unpackb(data, raw=False)
    except Exception as exc:               # msgpack raises several types on arbitrary bytes
        raise CheckpointError(f"not msgpack ({type(exc).__name__})") from None
    if not isinstance(doc, list) or len(doc) != 7:
        raise CheckpointError(f"expected a list of 7 items, found {type(doc).__name__}")
    v, k, xb, wb, ub, zb, z_step = doc
    if v != VERSION or isinstance(v, bool):
        raise CheckpointError(f"version {v!r}, expected {VERSION}")
    for name, val in (("k", k), ("z_step", z_step)):
        if isinstance(val, bool) or not isinstance(val, int) or not -1 <= val < 2 ** 62:
            raise CheckpointError(f"{name} = {val!r} is not a step number")
    arrays = []
    for name, b, size in (("x", xb, n), ("w", wb, q), ("u", ub, m), ("z", zb, nz)):
        if not isinstance(b, bytes) or len(b) != 8 * size:
            got = len(b) // 8 if isinstance(b, bytes) else type(b).__name__
            raise CheckpointError(f"{name} has {got} values, expected {size}")
        a = np.frombuffer(b, "<f8").copy()
        if not np.isfinite(a).all():
            raise CheckpointError(f"{name} has non-finite values")
        arrays.append(a)
    x, w, u, z = arrays
    return Checkpoint(k=k, x=x, w=w, u=u, z=z, z_step=z_step)
