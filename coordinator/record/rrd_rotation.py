"""Rotation of a recording into several .rrd files, each complete on its own (docs/rerun.md,
long runs): when the next file is due (`Rotation`), and the recorder's calls sent to every
stream at once (`Fanout`: the rotated file's and the live sinks'). Used by
coordinator/record/recorder.py; no Rerun import here."""
from __future__ import annotations

import math
import os


class Fanout:
    """The RecordingStream calls the recorder makes, sent to each of several streams (the
    rotated file's and the live sinks')."""

    def __init__(self, streams: list):
        self.streams = list(streams)

    def __getattr__(self, name):
        def call(*args, **kw):
            for st in self.streams:
                getattr(st, name)(*args, **kw)
        return call


class Rotation:
    """When the recorder's .rrd file is due to be replaced by the next one: by size or by the
    run's time (the first sample of a step k with k * dt at or past the next multiple of
    `seconds`).

    By size, as Python's RotatingFileHandler does: the file is replaced *before* the next
    batch would take it past `max_bytes`. The size on disk is checked after each batch (the
    sink flushed), and the next batch is assumed to be as large as the largest batch written
    so far; so a file stays within `max_bytes` unless one batch alone is larger (then each
    file holds one batch)."""

    def __init__(self, rrd: str, max_bytes: int | None, seconds: float | None, dt: float):
        self.rrd = str(rrd)
        self.max_bytes, self.seconds, self.dt = max_bytes, seconds, dt
        self.index = 0
        self.k_next = self._boundary(0) if seconds else None
        self.on = bool(max_bytes or seconds)
        self._size = 0                # the current file's size after the last batch
        self._batch = 0               # the largest growth of a file by one batch

    def _boundary(self, k: int) -> int:
        """First step of the time slot after the one step k is in."""
        slot = int((k * self.dt + 1e-9 * self.seconds) // self.seconds) + 1
        return int(math.ceil(slot * self.seconds / self.dt - 1e-9))

    def path(self) -> str:
        if not self.on:
            return self.rrd
        stem, ext = os.path.splitext(self.rrd)
        return f"{stem}-{self.index:04d}{ext or '.rrd'}"

    def due_by_time(self, k: int) -> bool:
        return self.k_next is not None and k >= self.k_next

    def due_by_size(self, current: str) -> bool:
        """After a batch was written to `current` (flushed): would the next one take it past
        `max_bytes`?"""
        if not self.max_bytes:
            return False
        size = os.path.getsize(current)
        self._batch = max(self._batch, size - self._size)
        self._size = size
        return size + self._batch > self.max_bytes

    def advance(self, k: int) -> None:
        """The next file starts at step k."""
        self.index += 1
        self._size = 0
        if self.seconds:
            self.k_next = self._boundary(k)
