"""The coordinator's journal: what a coordinator started with `--resume` needs of the one
before it (docs/faults.md, "The coordinator").

An append-only file of msgpack records, one `write` per record, so that a SIGKILLed
coordinator leaves every record it wrote (the kernel has it; a torn last record is
ignored on reading):

    ["start", {"t0": wall epoch or None, "mode": ..., "steps": K, "run_id": ...}]
    ["tel", node, bytes]          a telemetry batch as received (shared/wire.py)
    ["fault", bytes]              an injector report (cornet/<fleet>/faults)
    ["node", {"ev": "lost" | "back" | "rejoined", "node": n, "t": wall, "step": k}]

Telemetry published while no coordinator was listening is not here: the nodes keep their
last batches in a Zenoh advanced-publisher cache, which the resumed coordinator's
advanced subscriber fetches (history), so the recording has every step.
"""
from __future__ import annotations

import os
from pathlib import Path

import msgpack

from shared.errors import ScenarioError


class Journal:
    """Appends records to `path` (created; `resume=True` keeps what is there)."""

    def __init__(self, path: str, resume: bool = False):
        self.path = str(path)
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (0 if resume else os.O_TRUNC)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise ScenarioError(f"journal {self.path}: {exc.strerror}") from None
        self.failed: str | None = None

    def append(self, *record) -> None:
        if self._fd is None:
            return
        try:
            os.write(self._fd, msgpack.packb(list(record), use_bin_type=True))
        except OSError as exc:          # a full disk must not stop the fleet: say so once
            if self.failed is None:
                self.failed = exc.strerror
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_journal(path: str) -> list[list]:
    """Every complete record of the journal, in order. A torn last record (the writer was
    killed mid-write) is dropped; a record that is not a list is refused."""
    p = Path(path)
    if not p.exists():
        raise ScenarioError(f"--resume: journal {path} not found (the first coordinator writes it with --journal)")
    unp = msgpack.Unpacker(raw=False, strict_map_key=False)
    unp.feed(p.read_bytes())
    out = []
    try:
        for rec in unp:
            if not isinstance(rec, list) or not rec or not isinstance(rec[0], str):
                raise ScenarioError(f"--resume: journal {path}: record {len(out) + 1} is not a journal record")
            out.append(rec)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
        raise ScenarioError(f"--resume: journal {path}: corrupt after record {len(out)} ({exc})") from None
    return out
