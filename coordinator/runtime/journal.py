"""The coordinator's journal: what a coordinator started with `--resume` needs of the one
before it (docs/faults.md, "The coordinator").

An append-only file of framed records, one `write` per record, so that a SIGKILLed
coordinator leaves every record it wrote (the kernel has it). A frame is
`b"CJ"`, the payload's length, its CRC-32 and the CRC-32 of those first ten bytes
(little-endian uint32s), then the payload, a msgpack list. On reading, a torn last frame
(shorter than its checked header says, or a header cut short: the writer was killed
mid-write) is dropped; any other damage (a wrong magic, a checksum that does
not match, a payload that is not a record) refuses the resume, naming the record and its
byte offset, so a corrupted journal is never trusted. The records:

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
import struct
import zlib
from pathlib import Path

import msgpack

from shared.errors import ScenarioError


MAGIC = b"CJ"
_HEAD = struct.Struct("<2sII")          # magic, payload length, CRC-32 of the payload
_HEADER = struct.Struct("<2sIII")       # ... and the CRC-32 of the above: a garbled length is
                                        # refused, not taken for a torn tail
MAX_RECORD = 64 * 1024 * 1024           # a telemetry batch is a few KB; bounds a garbled length


def frame(record) -> bytes:
    """One journal record as written: header (magic, length, CRC-32) and msgpack payload."""
    payload = msgpack.packb(record, use_bin_type=True)
    head = _HEAD.pack(MAGIC, len(payload), zlib.crc32(payload))
    return head + struct.pack("<I", zlib.crc32(head)) + payload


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
            os.write(self._fd, frame(list(record)))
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
    """Every complete record of the journal, in order. A torn last frame (the writer was
    killed mid-write) is dropped; a damaged record anywhere refuses the resume."""
    p = Path(path)
    if not p.exists():
        raise ScenarioError(f"--resume: journal {path} not found (the first coordinator writes it with --journal)")
    from shared.reader import read_bytes
    data = read_bytes(p, "--resume: journal", allow_empty=True)
    out: list[list] = []
    pos = 0
    while pos < len(data):
        where = f"--resume: journal {path}: record {len(out) + 1} at byte {pos}"
        if len(data) - pos < _HEADER.size:
            break                                           # torn header: the last write
        magic, n, crc, head_crc = _HEADER.unpack_from(data, pos)
        if magic != MAGIC or zlib.crc32(data[pos: pos + _HEAD.size]) != head_crc or n > MAX_RECORD:
            raise ScenarioError(f"{where} is corrupt (its header does not check); refusing to resume from it")
        body = data[pos + _HEADER.size: pos + _HEADER.size + n]
        if len(body) < n:
            break                                           # torn payload: the last write
        if zlib.crc32(body) != crc:
            raise ScenarioError(f"{where} is corrupt (checksum {zlib.crc32(body):08x}, written {crc:08x}); "
                                "refusing to resume from it")
        try:
            rec = msgpack.unpackb(body, raw=False, strict_map_key=False)
        except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
            raise ScenarioError(f"{where} does not decode ({exc})") from None
        if not isinstance(rec, list) or not rec or not isinstance(rec[0], str):
            raise ScenarioError(f"{where} is not a journal record")
        out.append(rec)
        pos += _HEADER.size + n
    return out
