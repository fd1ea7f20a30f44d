"""Plant options: what makes the plant that is run differ from the model the design used.

A ``[plant]`` table applies to every agent; a ``[agent.plant]`` table after an ``[[agent]]``
overrides it key by key for that agent (docs/scenario.md, docs/plants.md):

    noise_std          Gaussian measurement noise (std) added to every entry of y_s and y_d
    seed               integer seed of the noise and of the mismatch
    u_max              actuator saturation |u_j| <= u_max_j (a number for every input, or a list)
    mismatch           relative random perturbation of A and B (0.05 = 5 %)
    input_disturbance  constant vector d added to the saturated input
    adapter            what the agent runs as its plant: "sim" (the exact ZOH model, default),
                       "mujoco:FILE.xml" (agent/mujoco_plant.py) or "MODULE:FACTORY"
    integrator         MuJoCo adapter: "Euler", "RK4", "implicit", "implicitfast" (default: the MJCF's)
    on_plant_loss      the agent's safe action when no measurement is fresh enough: "hold" (keep
                       the last u) or "zero" (u = 0); docs/plants.md

One definition of each effect, used by the simulator, the in-agent plant and the plant
process alike (agent/plant.py `PlantEffects`):

    u_applied = clip(u, -u_max, u_max) + d
    y_s_meas  = y_s + noise_std * n_s[k],   y_d_meas = y_d + noise_std * n_d[k]
    A_true    = A * (1 + mismatch * U_A),   B_true = B * (1 + mismatch * U_B)   (elementwise)

n_s, n_d standard normal, U_A, U_B uniform in [-1, 1], all drawn from `stream(seed, agent, ...)`:
the same seed gives the same numbers wherever the plant runs. Structural zeros of A and B
stay zero (the parameters of a known structure are uncertain, not the structure). The
controller never sees any of this: it is designed for (A, B) and computes u unsaturated.

numpy only (the agent and plant processes import it; they never import scipy).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import ScenarioError

KEYS = ("noise_std", "seed", "u_max", "mismatch", "input_disturbance", "adapter", "integrator", "on_plant_loss")
ON_PLANT_LOSS = ("hold", "zero")
MUJOCO_INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")
NOISE_STREAM, MISMATCH_STREAM = 0, 1


@dataclass(frozen=True)
class PlantOptions:
    noise_std: float = 0.0
    seed: int = 0
    u_max: tuple[float, ...] | float | None = None        # None: no saturation
    mismatch: float = 0.0
    input_disturbance: tuple[float, ...] | None = None
    adapter: str = "sim"
    integrator: str = ""          # MuJoCo adapter: overrides the MJCF's <option integrator> ("" keeps it)
    on_plant_loss: str = "hold"   # the agent's safe action for a step without a measurement

    def u_max_vector(self, m: int) -> np.ndarray | None:
        if self.u_max is None:
            return None
        return np.full(m, float(self.u_max)) if isinstance(self.u_max, float) else np.array(self.u_max, dtype=float)

    def disturbance_vector(self) -> np.ndarray | None:
        return None if self.input_disturbance is None else np.array(self.input_disturbance, dtype=float)

def stream(seed: int, agent_id: int, which: int) -> np.random.Generator:
    """The random stream `which` (NOISE_STREAM, MISMATCH_STREAM) of one agent's plant."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed) & (2**63 - 1), agent_id, which])))


def perturbed(A: np.ndarray, B: np.ndarray, opts: PlantOptions, agent_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(A_true, B_true): the elementwise relative perturbation of the module docstring."""
    if opts.mismatch == 0.0:
        return A, B
    g = stream(opts.seed, agent_id, MISMATCH_STREAM)
    UA = g.uniform(-1.0, 1.0, A.shape)
    UB = g.uniform(-1.0, 1.0, B.shape)
    return A * (1.0 + opts.mismatch * UA), B * (1.0 + opts.mismatch * UB)


# --------------------------------------------------------------------------- parsing
def parse_plant(doc, where: str, base: PlantOptions = PlantOptions(), m: int | None = None) -> PlantOptions:
    """Check a ``[plant]`` / ``[agent.plant]`` table and merge it over `base`. A string is
    short for ``{adapter = STRING}``. With `m` (the agent's number of inputs), lengths are
    checked too. Raises ScenarioError naming the table and the key."""
    if isinstance(doc, str):
        doc = {"adapter": doc}
    if not isinstance(doc, dict):
        raise ScenarioError(f"{where} must be a table (or an adapter string); got {doc!r}")
    unknown = sorted(set(doc) - set(KEYS))
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}; known keys are {sorted(KEYS)}")
    kw = {}
    if "noise_std" in doc:
        kw["noise_std"] = _nonneg(doc["noise_std"], f"{where}: noise_std")
    if "mismatch" in doc:
        kw["mismatch"] = _nonneg(doc["mismatch"], f"{where}: mismatch")
        if kw["mismatch"] >= 1.0:
            raise ScenarioError(f"{where}: mismatch = {kw['mismatch']:g} must be below 1 (a relative perturbation; "
                                f"1 could flip the sign of an entry)")
    if "seed" in doc:
        s = doc["seed"]
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ScenarioError(f"{where}: seed = {s!r} must be a non-negative integer")
        kw["seed"] = s
    if "u_max" in doc:
        v = doc["u_max"]
        if isinstance(v, list):
            kw["u_max"] = tuple(_positive(x, f"{where}: u_max[{j}]") for j, x in enumerate(v))
            if not kw["u_max"]:
                raise ScenarioError(f"{where}: u_max = [] must name a bound for every input")
        else:
            kw["u_max"] = _positive(v, f"{where}: u_max")
    if "input_disturbance" in doc:
        v = doc["input_disturbance"]
        if not isinstance(v, list) or not v:
            raise ScenarioError(f"{where}: input_disturbance = {v!r} must be a list of numbers, one per input")
        kw["input_disturbance"] = tuple(_finite(x, f"{where}: input_disturbance[{j}]") for j, x in enumerate(v))
    if "adapter" in doc:
        a = doc["adapter"]
        if not isinstance(a, str) or not a or (a != "sim" and ":" not in a):
            raise ScenarioError(f"{where}: adapter = {a!r} must be \"sim\", \"mujoco:FILE.xml\" or \"MODULE:FACTORY\"")
        kw["adapter"] = a
    if "integrator" in doc:
        v = doc["integrator"]
        if v not in MUJOCO_INTEGRATORS:
            raise ScenarioError(f"{where}: integrator = {v!r} is not one of {list(MUJOCO_INTEGRATORS)} (MuJoCo adapter)")
        kw["integrator"] = v
    if "on_plant_loss" in doc:
        v = doc["on_plant_loss"]
        if v not in ON_PLANT_LOSS:
            raise ScenarioError(f"{where}: on_plant_loss = {v!r} is not one of {list(ON_PLANT_LOSS)}")
        kw["on_plant_loss"] = v
    out = replace(base, **kw)
    if m is not None:
        check_inputs(out, m, where)
    return out


def check_inputs(opts: PlantOptions, m: int, where: str) -> None:
    """Lengths of u_max and input_disturbance against the agent's m inputs."""
    if isinstance(opts.u_max, tuple) and len(opts.u_max) != m:
        raise ScenarioError(f"{where}: u_max has {len(opts.u_max)} entries, but the agent has {m} input(s)")
    if opts.input_disturbance is not None and len(opts.input_disturbance) != m:
        raise ScenarioError(f"{where}: input_disturbance has {len(opts.input_disturbance)} entries, "
                            f"but the agent has {m} input(s)")


def _finite(v, what: str) -> float:
    from .reader import describe, is_finite_number
    if not is_finite_number(v):          # also an integer too large for a float
        shown = describe(v) if isinstance(v, int) else repr(v)      # a 400-digit integer, shortened
        raise ScenarioError(f"{what} = {shown} must be a finite number")
    return float(v)


def _nonneg(v, what: str) -> float:
    x = _finite(v, what)
    if x < 0:
        raise ScenarioError(f"{what} = {x:g} must not be negative")
    return x


def _positive(v, what: str) -> float:
    x = _finite(v, what)
    if not x > 0:
        raise ScenarioError(f"{what} = {x:g} must be positive (a saturation bound |u| <= u_max)")
    return x


MUJOCO_PREFIX = "mujoco:"


def resolve_adapter(opts: PlantOptions, source: str, where: str) -> PlantOptions:
    """``mujoco:FILE`` with a relative FILE is relative to the scenario file's directory;
    the model file must exist (checked here, once, not in the agent)."""
    a = opts.adapter
    if not a.startswith(MUJOCO_PREFIX):
        return opts
    from pathlib import Path
    f = Path(a[len(MUJOCO_PREFIX):])
    if not f.is_absolute() and source and not source.startswith("<"):
        f = Path(source).resolve().parent / f
    if not f.is_file():
        raise ScenarioError(f"{where}: adapter {a!r}: MJCF model file not found ({f})")
    return replace(opts, adapter=MUJOCO_PREFIX + str(f))
