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
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import msgpack
import numpy as np

BUNDLE_VERSION = 1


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

@dataclass
class LeaderBundle:
    dt: float
    A0d: np.ndarray
    C0: np.ndarray
    x_init: np.ndarray


def _pack_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a, dtype="<f8")
    return {"__nd__": True, "shape": list(a.shape), "data": a.tobytes()}


def _unpack(obj):
    if isinstance(obj, dict) and obj.get("__nd__"):
        return np.frombuffer(obj["data"], dtype="<f8").reshape(obj["shape"]).copy()
    return obj


def to_bytes(bundle: AgentBundle | LeaderBundle) -> bytes:
    kind = "agent" if isinstance(bundle, AgentBundle) else "leader"
    body = {}
    for f in fields(bundle):
        v = getattr(bundle, f.name)
        body[f.name] = _pack_array(v) if isinstance(v, np.ndarray) else v
    return msgpack.packb({"v": BUNDLE_VERSION, "kind": kind, "body": body}, use_bin_type=True)


def from_bytes(data: bytes) -> AgentBundle | LeaderBundle:
    doc = msgpack.unpackb(data, raw=False)
    if not isinstance(doc, dict) or doc.get("v") != BUNDLE_VERSION:
        raise ValueError(f"not a cornet bundle of version {BUNDLE_VERSION}")
    cls = AgentBundle if doc["kind"] == "agent" else LeaderBundle
    body = {k: _unpack(v) for k, v in doc["body"].items()}
    return cls(**body)
