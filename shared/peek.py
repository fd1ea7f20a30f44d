"""Cheap rejection (docs/security.md): the step of a sample and the sequence number of a
signed envelope read from a few bytes at fixed places, without decoding the message, so
that a receiver drops a replayed or duplicate sample in its subscriber callback before any
tag or signature check, before msgpack decodes the body and before it is queued.

Every cornet message is a msgpack array [version, kind, sender, step, ...] (shared/wire.py);
a SIGNED envelope ends with [..., seq, signature] where the signature is 64 bytes (bin 8:
c4 40) and seq an unsigned 64-bit integer (cf + 8 bytes; shared/signing.py Signer numbers
envelopes by the wall clock in ns). A peek that does not find that shape returns None: the
caller then takes the full path (decode, verify), which judges the sample; a peek never
accepts anything, it can only refuse early what the full path would refuse too.
Pure functions, standard library only.
"""
from __future__ import annotations

_SIG_TAIL = b"\xc4\x40"      # bin 8, 64 bytes: the Ed25519 signature
_U64 = 0xCF


def _int_at(data: bytes, i: int) -> tuple[int, int] | None:
    """The msgpack integer at data[i]: (value, index after it), or None."""
    if i >= len(data):
        return None
    b = data[i]
    if b <= 0x7F:
        return b, i + 1
    if b >= 0xE0:
        return b - 0x100, i + 1
    size = {0xCC: 1, 0xCD: 2, 0xCE: 4, 0xCF: 8, 0xD0: 1, 0xD1: 2, 0xD2: 4, 0xD3: 8}.get(b)
    if size is None or i + 1 + size > len(data):
        return None
    return int.from_bytes(data[i + 1:i + 1 + size], "big", signed=b >= 0xD0), i + 1 + size


def peek_step(data: bytes) -> int | None:
    """The step of a cornet message (its 4th element), or None if the header is not a
    fixarray of small ints as shared/wire.py writes it."""
    if len(data) < 5 or not 0x94 <= data[0] <= 0x9F or data[1] > 0x7F or data[2] > 0x7F:
        return None
    s = _int_at(data, 3)              # the sender
    if s is None:
        return None
    k = _int_at(data, s[1])
    return None if k is None else k[0]


def peek_seq(data: bytes) -> int | None:
    """The sequence number of a SIGNED envelope (shared/signing.py), or None."""
    if len(data) < 80 or data[-66:-64] != _SIG_TAIL or data[-75] != _U64:
        return None
    return int.from_bytes(data[-74:-66], "big")
