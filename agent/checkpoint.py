"""The agent's checkpoint: a named record, written atomically (tmp file + rename).

It holds the plant state after step k (x[k+1], w[k+1]), u[k], and the observer state z of
step `z_step` (k + 1 once step k's advance is done, k while it is pending). A restarted
agent (`cornet agent --rejoin --checkpoint FILE`) restores it (agent/process.py: restore).

Format (msgpack array, version 2): ``[2, k, x, w, u, z, z_step]`` with x, w, u, z as
little-endian float64 bytes. `read`/`decode` treat the file as outside data: anything but a
checkpoint of this agent's dimensions is a `CheckpointError` saying why, never another
exception (the agent then starts afresh and says so in its rejoin line).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import msgpack
import numpy as np

VERSION = 2
MAX_BYTES = 16 * 1024 * 1024


class CheckpointError(ValueError):
    """The checkpoint cannot be used; the message says why."""


class Checkpoint(NamedTuple):
    step: int            # k: the last step whose plant update is in x, w
    x: np.ndarray        # plant state x[k+1]
    w: np.ndarray        # offset exosystem state w[k+1]
    u: np.ndarray        # input u[k], held while the process was down
    z: np.ndarray        # observer state of step z_step
    z_step: int


def encode(ck: Checkpoint) -> bytes:
    f8 = lambda a: np.ascontiguousarray(a, "<f8").tobytes()  # noqa: E731
    return msgpack.packb([VERSION, int(ck.step), f8(ck.x), f8(ck.w), f8(ck.u), f8(ck.z), int(ck.z_step)])


def write(path: str, ck: Checkpoint) -> None:
    """Write `ck` to `path` atomically (tmp file, then os.replace)."""
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(encode(ck))
    os.replace(tmp, path)


def decode(data: bytes, shapes: dict[str, tuple]) -> Checkpoint:
    """The checkpoint in `data`, its vectors checked against `shapes` (x, w, u, z: 1-d
    shapes), every value finite. Raises CheckpointError."""
    if len(data) > MAX_BYTES:
        raise CheckpointError(f"{len(data):,} bytes, more than {MAX_BYTES:,}")
    try:
        doc = msgpack.unpackb(data, raw=False)
    except Exception as exc:               # msgpack raises several types on arbitrary bytes
        raise CheckpointError(f"not msgpack ({type(exc).__name__})") from None
    if not isinstance(doc, list) or len(doc) != 7:
        raise CheckpointError(f"expected a list of 7 items, found {type(doc).__name__}")
    v, k, xb, wb, ub, zb, z_step = doc
    if isinstance(v, bool) or v != VERSION:
        raise CheckpointError(f"version {v!r}, expected {VERSION}")
    for name, val in (("step", k), ("z_step", z_step)):
        if isinstance(val, bool) or not isinstance(val, int) or not -1 <= val < 2 ** 62:
            raise CheckpointError(f"{name} = {val!r} is not a step number")
    arrays = []
    for name, b in (("x", xb), ("w", wb), ("u", ub), ("z", zb)):
        size = int(np.prod(shapes[name]))
        if not isinstance(b, bytes) or len(b) != 8 * size:
            got = f"{len(b) / 8:g} values" if isinstance(b, bytes) else type(b).__name__
            raise CheckpointError(f"{name}: {got}, expected {size} values")
        a = np.frombuffer(b, "<f8").reshape(shapes[name]).copy()
        if not np.isfinite(a).all():
            raise CheckpointError(f"{name} has non-finite values")
        arrays.append(a)
    x, w, u, z = arrays
    return Checkpoint(k, x, w, u, z, z_step)


def read(path: str, shapes: dict[str, tuple]) -> Checkpoint:
    """The checkpoint of `path` (see `decode`). Raises OSError when it cannot be read,
    CheckpointError when it cannot be used."""
    with open(Path(path), "rb") as fh:
        data = fh.read(MAX_BYTES + 1)
    return decode(data, shapes)
