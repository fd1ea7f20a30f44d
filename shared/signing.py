"""Control messages signed end to end: ASSIGN and CLOCK carry the coordinator's Ed25519
signature, verified by every receiver against the coordinator's CA-issued certificate,
so that neither a router nor a compromised member can rewire the graph or move the clock
(docs/security.md). Pure functions and two small stateful holders; no I/O.

Envelope (shared/wire.py kind SIGNED):

    [version, SIGNED, sender, step, inner, seq, signature]

`inner` is the unchanged message (an ASSIGN or CLOCK as the plain fleet sends it, so the
existing decoders read it), `step` repeats the inner step (for logs), and the signature
covers

    b"cornet-sig/2\\0" || run id || b"\\0" || key expression || b"\\0" || seq (8 bytes, big endian) || inner

The run id (`cornet run` passes its own to every child as --run-id; a deployment names it
the same way on every process, "" when none) makes a previous run's envelope useless in the
next one, even where the coordinator's certificate is the same.

Binding the key expression stops a signed assignment for agent 2 from being replayed on
agent 1's key (the ASSIGN body does not name its receiver), and the fleet name is in the
key. `seq` is strictly increasing per signer (`Signer`: the wall clock in ns, or one more
than the last): a receiver keeps the last `seq` it accepted per key and rejects anything not
newer, so a replayed message is refused; a coordinator restarted later signs with larger
numbers and is accepted. Rejections are `wire.Invalid` with reason "unsigned" (a plain
message where a signed one is required), "signature" (bad signature, wrong signer, or an
envelope that does not decode) or "replay" (not newer than the last accepted).
"""
from __future__ import annotations

import hashlib
import time

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from . import wire
from .peek import peek_seq

_DOMAIN = b"cornet-sig/2\0"
SIG_LEN = 64


def signed_bytes(key: str, seq: int, inner: bytes, run: str = "") -> bytes:
    """The bytes a signature covers (module doc)."""
    if "\0" in run:
        raise ValueError("a run id has no NUL")
    return b"".join((_DOMAIN, run.encode(), b"\0", key.encode(), b"\0", int(seq).to_bytes(8, "big"), inner))


def seal(private_key: Ed25519PrivateKey, key: str, seq: int, inner: bytes, sender: int, step: int,
         run: str = "") -> bytes:
    """The SIGNED envelope of `inner`, to be put on `key` in run `run`."""
    sig = private_key.sign(signed_bytes(key, seq, inner, run))
    return wire.encode(wire.SIGNED, sender, step, inner, int(seq), sig)


def envelope_fields(data: bytes, key: str, sender: int) -> tuple[bytes, int, bytes]:
    """The (inner, seq, signature) of a SIGNED envelope from `sender`, decoded and shaped,
    not verified. Raises wire.Invalid ("unsigned", "signature")."""
    msg = wire.decode(data)
    if msg[1] != wire.SIGNED:
        raise wire.Invalid("unsigned", f"kind {msg[1]} on {key}")
    if msg[2] != sender:
        raise wire.Invalid("signature", f"signer {msg[2]} (expected {sender})")
    inner, seq, sig = msg[4], msg[5], msg[6]
    if (not isinstance(inner, bytes) or type(seq) is not int or not 0 <= seq < 2**63
            or not isinstance(sig, bytes) or len(sig) != SIG_LEN):
        raise wire.Invalid("signature", "envelope fields")
    return inner, seq, sig


def verify_envelope(public_key: Ed25519PublicKey, key: str, inner: bytes, seq: int, sig: bytes,
                    run: str = "") -> None:
    """The signature check (the expensive part, ~100 us). Raises wire.Invalid ("signature")."""
    try:
        public_key.verify(sig, signed_bytes(key, seq, inner, run))
    except InvalidSignature:
        raise wire.Invalid("signature", f"does not verify for {key}") from None


def open_envelope(data: bytes, key: str, public_key: Ed25519PublicKey, sender: int,
                  run: str = "") -> tuple[bytes, int]:
    """Verify a SIGNED envelope received on `key` from `sender` in run `run`: (inner bytes, seq).
    Raises wire.Invalid ("unsigned", "signature"); replay is the caller's (`Verifier`)."""
    inner, seq, sig = envelope_fields(data, key, sender)
    verify_envelope(public_key, key, inner, seq, sig, run)
    return inner, seq


# --------------------------------------------------------------------------- bundles
# A served bundle (the queryable cornet/<fleet>/bundle/<node>) is a SIGNED envelope with
# seq 0 whose signature covers
#     b"cornet-bundle/1\0" || run id || b"\0" || key expression || b"\0" || SHA-256(bundle)
# (its own domain tag: a bundle signature never verifies as an ASSIGN or CLOCK one). The key
# names the fleet and the node, so a bundle of agent 2 is refused by agent 3 and a bundle of
# another run or fleet by everyone. Replaying the genuine bundle of the same run is harmless.
_BUNDLE_DOMAIN = b"cornet-bundle/1\0"


def bundle_signed_bytes(key: str, bundle: bytes, run: str = "") -> bytes:
    if "\0" in run:
        raise ValueError("a run id has no NUL")
    return b"".join((_BUNDLE_DOMAIN, run.encode(), b"\0", key.encode(), b"\0", hashlib.sha256(bundle).digest()))


def seal_bundle(private_key: Ed25519PrivateKey, key: str, bundle: bytes, sender: int, run: str = "") -> bytes:
    """The signed reply of the bundle queryable `key` (bytes of shared/bundle.py to_bytes)."""
    return wire.encode(wire.SIGNED, sender, 0, bundle, 0, private_key.sign(bundle_signed_bytes(key, bundle, run)))


def open_bundle(public_key: Ed25519PublicKey, key: str, data: bytes, sender: int, run: str = "") -> bytes:
    """The bundle bytes of a signed reply received for `key`; raises wire.Invalid
    ("unsigned": a plain bundle, "signature": anything else that does not verify)."""
    try:
        inner, _seq, sig = envelope_fields(data, key, sender)
    except wire.Invalid as exc:
        if exc.reason == "signature":
            raise
        raise wire.Invalid("unsigned", f"the bundle served at {key} is not a signed envelope") from None
    try:
        public_key.verify(sig, bundle_signed_bytes(key, inner, run))
    except InvalidSignature:
        raise wire.Invalid("signature", f"the bundle served at {key} does not verify") from None
    return inner


def fresh(seq: int, last: int) -> bool:
    """Replay rule: a sequence number is accepted only if newer than the last accepted."""
    return seq > last


class Signer:
    """The coordinator's side: seals messages with strictly increasing sequence numbers
    (`clock` in ns; one more than the last when the clock has not moved)."""

    def __init__(self, private_key: Ed25519PrivateKey, sender: int, clock=time.time_ns, run: str = ""):
        self.key, self.sender, self.clock, self.run = private_key, sender, clock, run
        self.last = 0
        self.sealed = 0          # messages signed (reported in the run's result)

    def next_seq(self) -> int:
        self.last = max(self.last + 1, int(self.clock()))
        return self.last

    def seal_bundle(self, key: str, bundle: bytes) -> bytes:
        return seal_bundle(self.key, key, bundle, self.sender, self.run)

    def seal(self, key: str, inner: bytes) -> bytes:
        step = wire.decode(inner)[3]
        self.sealed += 1
        return seal(self.key, key, self.next_seq(), inner, self.sender, step, self.run)


# Verifications per key expression and second a receiver spends at most (a token bucket of
# VERIFY_BURST): the coordinator seals a grant per quantum of window/2 steps, ~130 signed
# messages/s over all keys in a lockstep Example 1 at ~1,900 steps/s, so the limit is far
# above its rate, and bounds what forged envelopes with fresh numbers cost a receiver to
# VERIFY_RATE x ~130 us = 6.5 % of a core per key. Envelopes beyond it are refused ("rate")
# unverified.
VERIFY_RATE = 500.0
VERIFY_BURST = 500.0


class Verifier:
    """A receiver's side: the last accepted sequence number per key expression, and a rate
    limit on verifications per key (`VERIFY_RATE`)."""

    def __init__(self, public_key: Ed25519PublicKey, sender: int, run: str = "", rate: float = VERIFY_RATE,
                 burst: float = VERIFY_BURST, clock=time.monotonic):
        self.public_key, self.sender, self.run = public_key, sender, run
        self.last: dict[str, int] = {}
        self.rate, self.burst, self.clock = rate, burst, clock
        self._bucket: dict[str, tuple[float, float]] = {}     # key -> (tokens, time)

    def _spend(self, key: str) -> None:
        now = self.clock()
        tokens, t = self._bucket.get(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - t) * self.rate)
        if tokens < 1.0:
            self._bucket[key] = (tokens, now)
            raise wire.Invalid("rate", f"more than {self.rate:g} verifications/s on {key}")
        self._bucket[key] = (tokens - 1.0, now)

    def stale(self, key: str, data: bytes) -> bool:
        """Cheapest rejection, for the subscriber callback: True if `data` is an envelope
        whose sequence number (read at its fixed place, shared/peek.py) is not newer than
        the last accepted on `key`: a replay, refused with no decode and no verification.
        False means only "take the full path" (`open`), which judges everything else."""
        seq = peek_seq(data)
        return seq is not None and seq <= self.last.get(key, 0)

    def open(self, key: str, data: bytes) -> bytes:
        """The inner message of a valid, fresh envelope on `key`; raises wire.Invalid.
        Cheap rejection first: an envelope whose sequence number is not newer than the last
        accepted on `key` is refused ("replay") before its signature is checked, so a replay
        flood costs a decode per sample, not a verification (the bound moves only after a
        signature verifies, so a forged number can never move it); then the rate limit."""
        inner, seq, sig = envelope_fields(data, key, self.sender)
        last = self.last.get(key, 0)
        if not fresh(seq, last):
            raise wire.Invalid("replay", f"seq {seq} <= last accepted {last} on {key}")
        self._spend(key)
        verify_envelope(self.public_key, key, inner, seq, sig, self.run)
        self.last[key] = seq
        return inner

    def open_bundle(self, key: str, data: bytes) -> bytes:
        return open_bundle(self.public_key, key, data, self.sender, self.run)
