"""Wire format of every cornet message: one msgpack array in the Zenoh payload.

    [version, kind, sender, step, ...body]

Everything travels in the payload (no attachment) so that one decode validates a whole
message: a sample whose header and body disagree cannot exist. Vectors are msgpack
``bin`` of little-endian float64 (bit exact: a lockstep run reproduces the simulation bit
for bit). The kinds and their bodies are listed in docs/runtime.md.

Decoding never raises anything but `Invalid`, whose `.reason` is one of `REASONS`; the
receivers count invalid samples by reason and drop them.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import msgpack
import numpy as np

WIRE_VERSION = 1

OUT = 1            # agent: y_d, yhat | leader: y_d0, b""
TELEM_AGENT = 2    # a batch of rows [x, w, u, z, y_s, y_d, yhat, exact] (ground truth for the recorder; agent_row_widths)
TELEM_LEADER = 3   # a batch of rows [x0]
ASSIGN = 4         # graph name, [[node, weight], ...] valid for steps m >= step
CLOCK = 5          # command ("grant" | "start" | "stop" | "rejoin" | "horizon"), argument
PROGRESS = 6       # counters dict; step = last completed step
EDGES = 7          # [dst, ...]: agents whose subscriber to the sender's output is confirmed
REPORT = 8         # final counters dict; step = last completed step
SIGNED = 9         # inner message (bin), seq, signature (bin): shared/signing.py; step = the inner step
PLANT_MEAS = 16    # plant process -> agent: y_s, y_d, truth (x then w; b"" when not reported)
PLANT_CMD = 17     # agent -> plant process: u of the step (step -1, b"": "send your measurement")
TELEM_MEASURED = 18  # like TELEM_AGENT without ground truth: rows [u, z, y_s, y_d, yhat, exact] (docs/plants.md)

KINDS = {OUT: 2, TELEM_AGENT: 2, TELEM_LEADER: 2, ASSIGN: 2, CLOCK: 2, PROGRESS: 1, EDGES: 1, REPORT: 1,
         SIGNED: 3, PLANT_MEAS: 3, PLANT_CMD: 1, TELEM_MEASURED: 2}

# "unsigned", "signature", "replay": a secure fleet's control messages (shared/signing.py); "bundle": a
# served bundle refused (unsigned or not signed by the coordinator for this node and run); "rate":
# a signed message beyond the receiver's verification rate limit, refused unverified; "mac": an
# OUT sample without a valid tag of its edge (shared/out_mac.py)
REASONS = ("decode", "version", "kind", "sender", "step", "dims", "nonfinite", "old_step", "ahead", "duplicate",
           "unsigned", "signature", "replay", "bundle", "rate", "mac")

_F8 = np.dtype("<f8")
_I8 = np.dtype("<i8")

# Telemetry is off the control path, so it travels in batches: one message per
# TELEMETRY_BATCH steps instead of one per step (a Zenoh put and a decode per step fewer on
# every process; measured on a 20-agent lockstep fleet: 434-497 -> 650-700 steps/s with no
# telemetry at all). Body: [steps as int64 bin, rows as float64 bin], header step = last step.
TELEMETRY_BATCH = 16


def agent_row_widths(n: int, q: int, m: int, nz: int, p1: int, p2: int, truth: bool = True) -> tuple[int, ...]:
    """The widths of an agent's telemetry row, the one definition agents and coordinator share:
    [x (n), w (q),] u (m), z (nz), y_s (p1), y_d (p2), yhat (p2), exact (1); x and w only with
    ground truth (TELEM_AGENT, else TELEM_MEASURED). `exact` is 1.0 when the row's z was reached
    by the lockstep computation: the advance of the step before with the value of exactly its
    step from every neighbour of the assignment in force (row 0: the initial state), and 0.0
    when it was reached otherwise (an absent or older neighbour value, a skipped period's or a
    lost plant's prediction, a rejoin); any other value is an invalid row."""
    tail = (m, nz, p1, p2, p2, 1)
    return ((n, q) if truth else ()) + tail
_pack = msgpack.Packer(use_bin_type=True).pack


class Invalid(Exception):
    """A received sample that must be dropped; `reason` is one of REASONS."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


# --------------------------------------------------------------------------- encode
def encode_out(sender: int, k: int, y_d: np.ndarray, yhat: np.ndarray | None) -> bytes:
    return _pack([WIRE_VERSION, OUT, sender, k, y_d.tobytes(), b"" if yhat is None else yhat.tobytes()])


class TelemetryBatch:
    """Telemetry rows of consecutive executed steps, sent as one message when `size` rows
    are in (and on flush). Preallocated; `add` copies the vectors into the next row."""

    def __init__(self, kind: int, sender: int, widths: tuple[int, ...], put, size: int = TELEMETRY_BATCH):
        self.kind, self.sender, self.put, self.size = kind, sender, put, size
        offs = np.cumsum((0,) + tuple(widths))
        self.slices = tuple(slice(int(a), int(b)) for a, b in zip(offs[:-1], offs[1:]))
        self.rows = np.zeros((size, int(offs[-1])))
        self.steps = np.zeros(size, dtype=_I8)
        self.n = 0

    def add(self, k: int, *vectors) -> None:
        row = self.rows[self.n]
        for sl, v in zip(self.slices, vectors):
            row[sl] = v
        self.steps[self.n] = k
        self.n += 1
        if self.n == self.size:
            self.flush()

    def flush(self) -> None:
        n = self.n
        if n:
            self.put(_pack([WIRE_VERSION, self.kind, self.sender, int(self.steps[n - 1]),
                            self.steps[:n].tobytes(), self.rows[:n].tobytes()]))
            self.n = 0


def encode(kind: int, sender: int, k: int, *body) -> bytes:
    return _pack([WIRE_VERSION, kind, sender, k, *body])


# --------------------------------------------------------------------------- decode
def _header(data: bytes) -> list:
    try:
        msg = msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=False)
    except Exception as exc:  # msgpack raises several types (ExtraData, ValueError, ...)
        raise Invalid("decode", type(exc).__name__) from None
    if not isinstance(msg, list) or len(msg) < 4:
        raise Invalid("decode", "not a cornet message array")
    v, kind, sender, k = msg[0], msg[1], msg[2], msg[3]
    if v != WIRE_VERSION or type(v) is not int:
        raise Invalid("version", f"{v!r} (expected {WIRE_VERSION})")
    if type(kind) is not int or kind not in KINDS or len(msg) != 4 + KINDS[kind]:
        raise Invalid("kind", f"{kind!r} with {len(msg) - 4} body fields")
    if type(sender) is not int:
        raise Invalid("sender", repr(sender))
    if type(k) is not int or k < -1 or k > 2**62:
        raise Invalid("step", repr(k))
    return msg


def vector(b, n: int, what: str = "vector") -> np.ndarray:
    """bin -> float64 vector of length n, finite (raises Invalid)."""
    if not isinstance(b, bytes) or len(b) != 8 * n:
        raise Invalid("dims", f"{what}: {len(b) if isinstance(b, bytes) else type(b).__name__} bytes, expected {8 * n}")
    a = np.frombuffer(b, dtype=_F8)
    if n and not np.isfinite(a).all():
        raise Invalid("nonfinite", what)
    return a


def decode_out(data: bytes, sender: int, p2: int, out: np.ndarray) -> int:
    """Validate an OUT sample from `sender` and write r = y_d - yhat (leader: y_d0) into
    `out` (p2,). Returns the step index. Raises Invalid."""
    msg = _header(data)
    if msg[1] != OUT:
        raise Invalid("kind", f"{msg[1]} on an output key")
    if msg[2] != sender:
        raise Invalid("sender", f"{msg[2]} on the key of node {sender}")
    k = msg[3]
    if k < 0:
        raise Invalid("step", repr(k))
    y = vector(msg[4], p2, "y_d")
    if sender == 0:
        if msg[5] != b"":
            raise Invalid("dims", "leader output carries a yhat")
        out[:] = y
    else:
        np.subtract(y, vector(msg[5], p2, "yhat"), out=out)
    return k


def decode(data: bytes, kind: int | None = None, sender: int | None = None) -> list:
    """Validate the header (and the kind / sender when given); return the message list.
    Bodies other than OUT are checked by their consumer (shapes known only there)."""
    msg = _header(data)
    if kind is not None and msg[1] != kind:
        raise Invalid("kind", f"{msg[1]} (expected {kind})")
    if sender is not None and msg[2] != sender:
        raise Invalid("sender", f"{msg[2]} (expected {sender})")
    return msg


def decode_telemetry(data: bytes, kind: int, sender: int, row_len: int) -> tuple[np.ndarray, np.ndarray]:
    """A telemetry batch from `sender`: (steps, rows) with rows of `row_len` finite values
    and steps non-negative and increasing. Raises Invalid."""
    msg = decode(data, kind, sender)
    sb, rb = msg[4], msg[5]
    if not isinstance(sb, bytes) or not sb or len(sb) % 8:
        raise Invalid("dims", "telemetry steps")
    steps = np.frombuffer(sb, dtype=_I8)
    rows = vector(rb, steps.size * row_len, "telemetry rows").reshape(steps.size, row_len)
    if steps[0] < 0 or (steps.size > 1 and np.any(np.diff(steps) <= 0)) or steps[-1] != msg[3]:
        raise Invalid("step", "telemetry steps not increasing")
    return steps, rows


def decode_assign(data: bytes) -> tuple[int, str, tuple[tuple[int, float], ...]]:
    msg = decode(data, ASSIGN, -1)
    graph, nbrs = msg[4], msg[5]
    if not isinstance(graph, str) or not isinstance(nbrs, list):
        raise Invalid("decode", "assignment body")
    out = []
    for e in nbrs:
        if (not isinstance(e, list) or len(e) != 2 or type(e[0]) is not int
                or not isinstance(e[1], (int, float)) or isinstance(e[1], bool)
                or not math.isfinite(e[1]) or not e[1] > 0):
            raise Invalid("decode", f"assignment entry {e!r}")
        out.append((e[0], float(e[1])))
    return msg[3], graph, tuple(out)


def encode_plant_meas(sender: int, k: int, y_s: np.ndarray, y_d: np.ndarray, truth: np.ndarray | None) -> bytes:
    return _pack([WIRE_VERSION, PLANT_MEAS, sender, k, y_s.tobytes(), y_d.tobytes(),
                  b"" if truth is None else truth.tobytes()])


def encode_plant_cmd(sender: int, k: int, u: np.ndarray | None) -> bytes:
    return _pack([WIRE_VERSION, PLANT_CMD, sender, k, b"" if u is None else u.tobytes()])


def decode_plant_meas(data: bytes, sender: int, p1: int, p2: int, nt: int,
                      y_s: np.ndarray, y_d: np.ndarray, truth: np.ndarray) -> tuple[int, bool]:
    """Validate a plant measurement of agent `sender`'s plant; write y_s (p1,), y_d (p2,)
    and, when present, the truth (nt,) = [x, w]. Returns (step, truth present). Raises Invalid;
    nothing is written unless the whole message is valid."""
    msg = decode(data, PLANT_MEAS, sender)
    k = msg[3]
    if k < 0:
        raise Invalid("step", repr(k))
    ys = vector(msg[4], p1, "y_s")
    yd = vector(msg[5], p2, "y_d")
    has_truth = msg[6] != b""
    tr = vector(msg[6], nt, "truth") if has_truth else None
    y_s[:] = ys
    y_d[:] = yd
    if has_truth:
        truth[:] = tr
    return k, has_truth


def decode_plant_cmd(data: bytes, sender: int, m: int, u: np.ndarray) -> int:
    """Validate a command to agent `sender`'s plant; write u (m,) unless it is the request
    (step -1, empty body). Returns the step. Raises Invalid."""
    msg = decode(data, PLANT_CMD, sender)
    k = msg[3]
    if k == -1:
        if msg[4] != b"":
            raise Invalid("dims", "a measurement request carries no u")
        return k
    u[:] = vector(msg[4], m, "u")
    return k


class Clock(NamedTuple):
    """A CLOCK message from the coordinator: `cmd` ("grant" | "start" | "stop" | "rejoin" |
    "horizon") at step `step` (a grant: the last step granted; a horizon: the realtime
    schedule is announced through this step), with its argument `arg`."""
    step: int
    cmd: Any
    arg: Any


class Progress(NamedTuple):
    """A PROGRESS or REPORT message: `sender`'s last completed `step` and its counters."""
    sender: int
    step: int
    counters: dict


def decode_clock(data: bytes) -> Clock:
    """A CLOCK sample (sender: the coordinator). Raises Invalid."""
    msg = decode(data, CLOCK, -1)
    return Clock(msg[3], msg[4], msg[5])


def decode_progress(data: bytes, sender: int | None = None, kind: int = PROGRESS) -> Progress:
    """A PROGRESS (or, with kind=REPORT, a REPORT) sample; the counters must be a dict
    with str keys. Raises Invalid."""
    msg = decode(data, kind, sender)
    return Progress(msg[2], msg[3], counters_dict(msg[4]))


def unsigned_inner(data: bytes) -> bytes:
    """The inner message of a SIGNED envelope, NOT verified (shared/signing.py verifies);
    any other message unchanged. Only for readers that act on nothing (the fault injector
    reading the epoch). Raises Invalid."""
    msg = _header(data)
    if msg[1] != SIGNED:
        return data
    if not isinstance(msg[4], bytes):
        raise Invalid("decode", "signed envelope")
    return msg[4]


def counters_dict(obj) -> dict:
    if not isinstance(obj, dict) or not all(isinstance(k, str) for k in obj):
        raise Invalid("decode", "counters")
    return obj
