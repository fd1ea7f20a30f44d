"""The plant as it is run, put into an agent's bundle at design time.

The design sees the scenario's (A, B); the plant that is run may differ (`mismatch`) and
be corrupted (noise, saturation, disturbance): shared/plant_options.py defines each effect.
`with_plant` writes into the bundle everything a plant needs without scipy: the exact ZOH
of the true (A, B) over dt, and over dt / SUBSTEPS for a realtime plant process (u takes
effect at the sub-step it arrives in, so the hold is exact to within dt / SUBSTEPS).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.linalg as sla

from .bundle import AgentBundle
from .linalg import zoh
from .plant_options import perturbed
from .scenario import AgentSpec

SUBSTEPS = 20     # a 100 Hz plant process places u within 0.5 ms


def with_plant(b: AgentBundle, a: AgentSpec, dt: float) -> AgentBundle:
    """`b` with the plant fields of agent `a` filled in (plant_Ad/Bd only under mismatch)."""
    o = a.plant
    A, B = perturbed(a.A, a.B, o, a.id)
    kw = {}
    if o.mismatch:
        kw["plant_Ad"], kw["plant_Bd"] = zoh(A, B, dt)
    h = dt / SUBSTEPS
    sub_Ad, sub_Bd = zoh(A, B, h)
    sub_Sd = sla.expm(a.S * h) if a.q else np.zeros((0, 0))
    return replace(b, noise_std=o.noise_std, noise_seed=o.seed, u_max=o.u_max_vector(a.m),
                   u_dist=o.disturbance_vector(), adapter=o.adapter, integrator=o.integrator, on_plant_loss=o.on_plant_loss, substeps=SUBSTEPS,
                   sub_Ad=sub_Ad, sub_Bd=sub_Bd, sub_Sd=sub_Sd, **kw)
