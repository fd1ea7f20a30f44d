"""OUT samples authenticated end to end (docs/security.md, "routers"): a router relays every
sample and Zenoh's access control names the router, not the origin, so TLS and the ACL do
not bind an OUT sample to its sender once a router is in the path. Each edge j -> i of the
scenario (i hears j in some graph; 0 is the leader) has its own 32-byte key, derived from a
secret of the launcher's and handed to j and i only, in a file of their own private
directories (never over the network); the sender attaches to every OUT one 16-byte keyed
BLAKE2b tag per receiver, and a receiver accepts a sample only if its own tag verifies
(1.3 us a tag on this machine, against 39 + 117 us for an Ed25519 signature and its check;
bench/bench_secure.py). A key of edge j -> i is known to j and i only, so neither a router
nor another receiver of j can forge j's output to i. Pure functions, standard library only.

    attachment = (receiver id: 4 bytes big endian || tag: 16 bytes) per receiver
    tag        = BLAKE2b-128(key = K[j->i], person = "cornet-out/1", payload)

The key file (JSON, 0600): {"send": {"<j>": {"<i>": hex}}, "recv": {"<i>": {"<j>": hex}}}
for the nodes j (sending) and i (receiving) that the process runs.

The same scheme, one definition, tags every other link a router relays and a node acts on
(docs/security.md), each under its own person string so that a tag of one kind never
verifies as another:

    plant link of agent i   key P[i], held by agent i's process and plant/<i>:
                            measurements (person "cornet-meas/1", receiver i) and
                            commands (person "cornet-cmd/1", receiver i)
    node n -> coordinator   key R[n], held by n's process and the coordinator: PROGRESS
                            and REPORT (person "cornet-prog/1", receiver COORDINATOR),
                            the tag over seq || payload and seq after it (report_attachment);
                            telemetry batches (person "cornet-tel/1", receiver COORDINATOR,
                            the tag over the batch, unnumbered: a batch repeats only steps
                            the coordinator stored already, refused by its step)

in the key file's parts "plant": {"<i>": hex} and "progress": {"<n>": hex}.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import os
from pathlib import Path

TAG = 16
_ENTRY = 4 + TAG
_PERSON = b"cornet-out/1"
MEAS = b"cornet-meas/1"             # plant -> agent measurements
CMD = b"cornet-cmd/1"               # agent -> plant commands
PROGRESS = b"cornet-prog/1"         # node -> coordinator PROGRESS and REPORT
TELEMETRY = b"cornet-tel/1"         # node -> coordinator telemetry batches (same key as PROGRESS)
COORDINATOR = 0xFFFFFFFF            # the receiver id of a tag for the coordinator
LINK_KINDS = ("plant", "progress")
KEY_FILE = "out-macs.key"          # in a node's pki directory (shared/node_pki.py: removed at the end)


def edge_key(secret: bytes, src: int, dst: int) -> bytes:
    """The key of edge src -> dst, derived from the launcher's secret."""
    return hashlib.blake2b(f"{int(src)}>{int(dst)}".encode(), key=secret, digest_size=32, person=b"cornet-edge").digest()


def link_key(secret: bytes, kind: str, n: int) -> bytes:
    """The key of agent n's plant link (kind "plant") or of node n's reports to the
    coordinator (kind "progress"), derived from the launcher's secret."""
    if kind not in LINK_KINDS:
        raise ValueError(f"link kind {kind!r} is not one of {LINK_KINDS}")
    return hashlib.blake2b(f"{kind} {int(n)}".encode(), key=secret, digest_size=32, person=b"cornet-link").digest()



def tag(key: bytes, payload: bytes, person: bytes = _PERSON) -> bytes:
    return hashlib.blake2b(payload, key=key, digest_size=TAG, person=person).digest()


def attach(send_keys: dict[int, bytes], payload: bytes, person: bytes = _PERSON) -> bytes:
    """The attachment of a sample: one tag per receiver (OUT: the default person)."""
    return b"".join(int(d).to_bytes(4, "big") + tag(k, payload, person) for d, k in send_keys.items())


def put_tagged(pub, payload: bytes, send_keys: dict[int, bytes] | None, person: bytes = _PERSON) -> None:
    """Put `payload` on a Zenoh publisher, with its tags (`attach`) in a secure fleet
    (`send_keys` given), bare otherwise."""
    if send_keys is None:
        pub.put(payload)
    else:
        pub.put(payload, attachment=attach(send_keys, payload, person))


def verify(attachment: bytes | None, me: int, key: bytes, payload: bytes, person: bytes = _PERSON) -> bool:
    """Whether `attachment` carries a valid tag of `payload` for receiver `me` under `key`."""
    if not attachment or len(attachment) % _ENTRY:
        return False
    want = int(me).to_bytes(4, "big")
    for a in range(0, len(attachment), _ENTRY):
        if attachment[a:a + 4] == want:
            return hmac.compare_digest(attachment[a + 4:a + _ENTRY], tag(key, payload, person))
    return False


def report_attachment(key: bytes, payload: bytes, seq: int) -> bytes:
    """A PROGRESS / REPORT's attachment: the tag for the coordinator over seq || payload,
    then seq (8 bytes, big endian; strictly increasing per node and key expression), so that
    a replayed report, byte for byte a genuine one, is refused by its number."""
    s8 = int(seq).to_bytes(8, "big")
    return attach({COORDINATOR: key}, s8 + payload, PROGRESS) + s8


def report_seq(attachment: bytes | None) -> int | None:
    """The sequence number of a report's attachment (not verified), or None."""
    if not attachment or len(attachment) != _ENTRY + 8:
        return None
    return int.from_bytes(attachment[_ENTRY:], "big")


def verify_report(attachment: bytes | None, key: bytes, payload: bytes) -> bool:
    """Whether a report's attachment carries a valid tag of its number and `payload`."""
    seq = report_seq(attachment)
    return seq is not None and verify(attachment[:_ENTRY], COORDINATOR, key,
                                      attachment[_ENTRY:] + payload, PROGRESS)


def verify_telemetry(attachment: bytes | None, key: bytes, payload: bytes) -> bool:
    """Whether a telemetry batch's attachment carries a valid tag of it for the coordinator."""
    return verify(attachment, COORDINATOR, key, payload, TELEMETRY)


def attachment_of(smp) -> bytes | None:
    """A Zenoh sample's attachment as bytes (None without one)."""
    att = smp.attachment
    return att.to_bytes() if att is not None else None


def edges(hears: dict[int, tuple[int, ...]]) -> list[tuple[int, int]]:
    """Every edge (src, dst) of a fleet from who hears whom (shared/policy.py hears)."""
    return sorted((j, i) for i, js in hears.items() for j in js)


def keys_for(secret: bytes, hears: dict[int, tuple[int, ...]], nodes) -> dict:
    """The key-file document of a process running `nodes` (agent ids; 0 the leader)."""
    nodes = set(nodes)
    send: dict[str, dict[str, str]] = {}
    recv: dict[str, dict[str, str]] = {}
    for j, i in edges(hears):
        if j in nodes:
            send.setdefault(str(j), {})[str(i)] = edge_key(secret, j, i).hex()
        if i in nodes:
            recv.setdefault(str(i), {})[str(j)] = edge_key(secret, j, i).hex()
    return {"send": send, "recv": recv}


def link_keys_for(secret: bytes, kind: str, ids) -> dict[str, str]:
    """The key-file part `kind` ("plant", "progress") for the agents / nodes `ids`."""
    return {str(int(n)): link_key(secret, kind, n).hex() for n in sorted(set(ids))}


def write_keys(path: str | Path, doc: dict) -> Path:
    """Write a key file, mode 0600 from its first byte."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(doc, f)
    return p


def load_link_keys(path: str | Path, kind: str) -> dict[int, bytes]:
    """Part `kind` of a key file: agent / node id -> key ({} when the file has none).
    Raises ValueError naming what is wrong."""
    try:
        part = json.loads(Path(path).read_text()).get(kind, {})
        keys = {int(n): bytes.fromhex(h) for n, h in part.items()}
    except (OSError, ValueError, AttributeError, TypeError) as exc:
        raise ValueError(f"{path}: not a cornet link key file ({exc})") from None
    if any(len(k) != 32 for k in keys.values()):
        raise ValueError(f"{path}: keys must be 32 bytes")
    return keys


def load_keys(path: str | Path) -> tuple[dict[int, dict[int, bytes]], dict[int, dict[int, bytes]]]:
    """(send, recv) of a key file: node -> peer -> key. Raises ValueError naming what is wrong."""
    try:
        doc = json.loads(Path(path).read_text())
        out = []
        for part in ("send", "recv"):
            out.append({int(n): {int(m): bytes.fromhex(h) for m, h in peers.items()}
                        for n, peers in doc.get(part, {}).items()})
    except (OSError, ValueError, AttributeError, TypeError) as exc:
        raise ValueError(f"{path}: not a cornet OUT key file ({exc})") from None
    if any(len(k) != 32 for part in out for peers in part.values() for k in peers.values()):
        raise ValueError(f"{path}: keys must be 32 bytes")
    return out[0], out[1]
