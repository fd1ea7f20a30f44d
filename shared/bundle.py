"""What an agent process is handed: its matrices, designed beforehand.

numpy and msgpack only, so an agent (possibly on another host) can load a bundle without
scipy. A bundle is produced by `shared.design.design_fleet` and serialised with
`to_bytes`/`from_bytes` (msgpack, arrays as {shape, little-endian float64 bytes}).

The observer of every design and both discretisations is written in one form
(see agent/step.py and docs/design.md):

    z[k+1] = Phi[d] z[k] + Gamma[d] u[k] + Gs[d] y_s[k] + Gd[d] nu[m]
    u[k]   = Ku z[k],   yhat[k] = Hd z[k],   r[k] = y_d[k] - yhat[k]
    nu[m]  = sum_j a_ij(m) (own[m] - r_j[m]),   m = k - delay

where `own` is r_i (``own_ref = "residual"``, exact discrete design: the innovation is the
paper's zeta_i - zetahat_i) or y_di (``own_ref = "output"``, emulation of the continuous
design: the agent's own -d*Kd*Hd z self-term is integrated exactly inside Phi[d], so Phi
depends on the agent's in-degree d; `degrees` lists the in-degrees prepared).

``innovation = "normalised"`` (the exact design): the gain applied to nu is Gd / d, d the
in-degree of step m (the sum of the weights of the neighbours actually heard), so the agent
corrects towards the weighted *average* of its neighbours and the gain designed for one
unit-weight neighbour holds for any weights and for every in-degree faults can leave
(docs/design.md, "Edge weights"). ``"raw"`` (emulation of the paper's design): Gd itself.
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, fields

import msgpack
import numpy as np

BUNDLE_VERSION = 2
INNOVATIONS = ("raw", "normalised")


@dataclass
class AgentBundle:
    agent_id: int
    dt: float
    delay: int
    discretization: str          # "exact" | "emulate"
    own_ref: str                 # "residual" | "output"
    # ground truth plant and individual exosystem, sampled exactly (ZOH on u)
    Ad: np.ndarray
    Bd: np.ndarray
    Sd: np.ndarray
    Cs: np.ndarray
    Cw: np.ndarray
    Cd: np.ndarray
    Ds: np.ndarray
    Dw: np.ndarray
    D0: np.ndarray
    x_init: np.ndarray
    w_init: np.ndarray
    # observer and controller
    degrees: np.ndarray          # (K,) in-degrees for which Phi.. are prepared
    Phi: np.ndarray              # (K, nz, nz)
    Gamma: np.ndarray            # (K, nz, m)
    Gs: np.ndarray               # (K, nz, p1)
    Gd: np.ndarray               # (K, nz, p2)
    Ku: np.ndarray               # (m, nz)
    Hd: np.ndarray               # (p2, nz)
    # telemetry only (never on the control path): xbar = W [x; w; x0], xbar_hat = E z
    W: np.ndarray
    E: np.ndarray
    # the observer's model alone, z+ = Phi_open z + Gamma_open u: used for steps the agent
    # could not execute (realtime overruns, a pause), with u held as the plant has it
    Phi_open: np.ndarray | None = None
    Gamma_open: np.ndarray | None = None
    innovation: str = "raw"      # "raw": Gd nu | "normalised": (Gd / d) nu, d = in-degree
    # the plant as it is run (shared/plant_options.py, agent/plant.py `PlantEffects`); the
    # defaults are the model itself. plant_Ad/Bd: the ZOH of the mismatched (A, B), if any
    plant_Ad: np.ndarray | None = None
    plant_Bd: np.ndarray | None = None
    noise_std: float = 0.0
    noise_seed: int = 0
    u_max: np.ndarray | None = None
    u_dist: np.ndarray | None = None
    adapter: str = "sim"
    integrator: str = ""
    on_plant_loss: str = "hold"
    # the same plant sampled at dt / substeps (a realtime plant process: u takes effect
    # within the period, at the sub-step it arrives in; shared/plant_model.py)
    substeps: int = 0
    sub_Ad: np.ndarray | None = None
    sub_Bd: np.ndarray | None = None
    sub_Sd: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.Ad.shape[0]

    @property
    def m(self) -> int:
        return self.Bd.shape[1]

    @property
    def q(self) -> int:
        return self.Sd.shape[0]

    @property
    def p1(self) -> int:
        return self.Cs.shape[0]

    @property
    def p2(self) -> int:
        return self.Cd.shape[0]

    @property
    def nz(self) -> int:
        return self.Phi.shape[1]

    def _matching(self, degree: float) -> np.ndarray:
        return np.flatnonzero(np.abs(self.degrees - degree) <= 1e-12 * max(1.0, abs(degree)))

    def prepared(self, degree: float) -> bool:
        """Whether observer matrices exist for this in-degree (the exact design's one set
        serves every degree; an emulated design has one set per prepared degree)."""
        return (len(self.degrees) == 1 and self.own_ref == "residual") or self._matching(degree).size > 0

    def mode_of(self, degree: float) -> int:
        """Index of the prepared matrices for an in-degree (exact design: always 0)."""
        if len(self.degrees) == 1 and self.own_ref == "residual":
            return 0
        hit = self._matching(degree)
        if hit.size == 0:
            raise KeyError(f"agent {self.agent_id}: no observer matrices prepared for in-degree {degree:g}; "
                           f"prepared: {self.degrees.tolist()}")
        return int(hit[0])

    def network_gain(self, degree: float) -> np.ndarray:
        """The matrix applied to the raw innovation nu = sum_j a_ij (own - r_j) at in-degree
        `degree`: Gd[mode] (raw) or Gd[mode] / degree (normalised; degree 0 has no nu)."""
        G = self.Gd[self.mode_of(degree)]
        if self.innovation == "normalised" and degree > 0:
            return G / degree
        return G


@dataclass
class LeaderBundle:
    dt: float
    A0d: np.ndarray
    C0: np.ndarray
    x_init: np.ndarray


def _pack_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a, dtype="<f8")
    return {"__nd__": True, "shape": list(a.shape), "data": a.tobytes()}


def to_bytes(bundle: AgentBundle | LeaderBundle) -> bytes:
    kind = "agent" if isinstance(bundle, AgentBundle) else "leader"
    body = {}
    for f in fields(bundle):
        v = getattr(bundle, f.name)
        body[f.name] = _pack_array(v) if isinstance(v, np.ndarray) else v
    return msgpack.packb({"v": BUNDLE_VERSION, "kind": kind, "body": body}, use_bin_type=True)


class BundleError(ValueError):
    """Bytes that are not a usable bundle; the message says what was expected and found."""


MAX_BUNDLE_BYTES = 256 * 1024 * 1024


def _unpack_checked(name: str, obj):
    """An array field: {__nd__, shape, data} with non-negative integer dims whose product
    matches the data, every value finite."""
    if not (isinstance(obj, dict) and obj.get("__nd__") is True):
        raise BundleError(f"field {name}: expected an array, found {type(obj).__name__}")
    shape, data = obj.get("shape"), obj.get("data")
    if (not isinstance(shape, list) or len(shape) > 4
            or not all(isinstance(d, int) and not isinstance(d, bool) and 0 <= d <= 2 ** 31 for d in shape)):
        raise BundleError(f"field {name}: shape {shape!r} is not a list of up to 4 non-negative integers")
    if not isinstance(data, bytes):
        raise BundleError(f"field {name}: data is {type(data).__name__}, expected bytes")
    count = 1
    for d in shape:
        count *= d
    if count * 8 != len(data):
        raise BundleError(f"field {name}: shape {shape} needs {count * 8} bytes, found {len(data)}")
    a = np.frombuffer(data, dtype="<f8").reshape(shape).copy()
    if not np.isfinite(a).all():
        raise BundleError(f"field {name}: non-finite values")
    return a


def _shapes(b) -> None:
    """Dimensions of every matrix consistent with each other (raises BundleError)."""
    def want(name, shape):
        v = getattr(b, name)
        if not isinstance(v, np.ndarray) or v.shape != tuple(shape):
            got = v.shape if isinstance(v, np.ndarray) else type(v).__name__
            raise BundleError(f"field {name}: shape {got}, expected {tuple(shape)}")
    if not (isinstance(b.dt, (int, float)) and not isinstance(b.dt, bool) and np.isfinite(b.dt) and b.dt > 0):
        raise BundleError(f"dt = {b.dt!r} is not a positive finite number")
    if isinstance(b, LeaderBundle):
        if not isinstance(b.A0d, np.ndarray) or b.A0d.ndim != 2:
            raise BundleError("field A0d: expected a matrix")
        n0 = b.A0d.shape[0]
        want("A0d", (n0, n0))
        if not isinstance(b.C0, np.ndarray) or b.C0.ndim != 2:
            raise BundleError("field C0: expected a matrix")
        want("C0", (b.C0.shape[0], n0))
        want("x_init", (n0,))
        return
    if isinstance(b.agent_id, bool) or not isinstance(b.agent_id, int) or b.agent_id < 1:
        raise BundleError(f"agent_id = {b.agent_id!r} is not a positive integer")
    if b.delay not in (0, 1) or isinstance(b.delay, bool):
        raise BundleError(f"delay = {b.delay!r} is not 0 or 1")
    if b.discretization not in ("exact", "emulate") or b.own_ref not in ("residual", "output"):
        raise BundleError(f"discretization {b.discretization!r} / own_ref {b.own_ref!r} unknown")
    for name, nd in (("Ad", 2), ("Bd", 2), ("Sd", 2), ("Cs", 2), ("Cd", 2), ("Ds", 2), ("D0", 2),
                     ("Phi", 3), ("W", 2), ("degrees", 1)):
        v = getattr(b, name)
        if not isinstance(v, np.ndarray) or v.ndim != nd:
            raise BundleError(f"field {name}: expected an array of {nd} dimension(s)")
    n, m, q = b.Ad.shape[0], b.Bd.shape[1], b.Sd.shape[0]
    p1, p2, r = b.Cs.shape[0], b.Cd.shape[0], b.Ds.shape[0]
    K, nz, n0, nx = b.degrees.shape[0], b.Phi.shape[1], b.D0.shape[1], b.W.shape[0]
    if K < 1:
        raise BundleError("field degrees: no in-degree prepared")
    for name, shape in (("Ad", (n, n)), ("Bd", (n, m)), ("Sd", (q, q)), ("Cs", (p1, n)), ("Cw", (p1, q)),
                        ("Cd", (p2, n)), ("Ds", (r, n)), ("Dw", (r, q)), ("D0", (r, n0)), ("x_init", (n,)),
                        ("w_init", (q,)), ("Phi", (K, nz, nz)), ("Gamma", (K, nz, m)), ("Gs", (K, nz, p1)),
                        ("Gd", (K, nz, p2)), ("Ku", (m, nz)), ("Hd", (p2, nz)), ("W", (nx, n + q + n0)),
                        ("E", (nx, nz))):
        want(name, shape)
    if b.Phi_open is not None or b.Gamma_open is not None:
        want("Phi_open", (nz, nz))
        want("Gamma_open", (nz, m))


def from_bytes(data: bytes) -> AgentBundle | LeaderBundle:
    """Decode and check a bundle (a file or a queryable reply: outside data). Raises
    BundleError naming the field and what was expected and found; never another exception."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise BundleError(f"expected bytes, found {type(data).__name__}")
    if len(data) > MAX_BUNDLE_BYTES:
        raise BundleError(f"{len(data):,} bytes, more than the limit of {MAX_BUNDLE_BYTES:,}")
    try:
        doc = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception as exc:          # msgpack raises several types on arbitrary bytes
        raise BundleError(f"not msgpack ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not isinstance(doc, dict) or doc.get("v") not in (1, BUNDLE_VERSION):
        raise BundleError(f"not a cornet bundle of version 1 or {BUNDLE_VERSION}")
    kind = doc.get("kind")
    if kind not in ("agent", "leader"):
        raise BundleError(f"kind = {kind!r} is neither 'agent' nor 'leader'")
    cls = AgentBundle if kind == "agent" else LeaderBundle
    body = doc.get("body")
    if not isinstance(body, dict):
        raise BundleError("no body")
    known = {f.name for f in fields(cls)}
    unknown = sorted(str(k) for k in set(body) - known)
    if unknown:
        raise BundleError(f"unknown field(s) {unknown[:5]} for a {kind} bundle")
    required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}
    missing = sorted(required - set(body))
    if missing:
        raise BundleError(f"missing field(s) {missing[:5]}")
    out = {}
    for k, v in body.items():
        out[k] = _unpack_checked(k, v) if isinstance(v, dict) else v
    if out.get("innovation", "raw") not in INNOVATIONS:       # version 1 has no such field: raw
        raise BundleError(f"innovation = {out['innovation']!r} is not one of {list(INNOVATIONS)}")
    b = cls(**out)
    _shapes(b)
    return b
