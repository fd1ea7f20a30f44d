"""The controller boundary: what an agent needs from its plant, and how it gets one.

An agent talks to its plant through a `PlantAdapter` (docs/plants.md): four methods,
called from the agent's loop, once per step, in this order

    measure(k, y_s, y_d) -> bool   write y_s[k], y_d[k] into the arrays; False: no
                                   measurement for step k (the plant is lost or silent)
    actuate(k, u)                  apply u[k]; it is held until the next call
    truth() -> (x, w) | None       ground truth for telemetry only (None: not available)
    close()

and optionally `hold(k, u)`: period k passed without the agent executing it (an overrun, a
pause, a rejoin), u held; without it the agent calls actuate(k, u).

Adapters, chosen by `cornet agent --plant SPEC` or the scenario's `[agent.plant] adapter`:

    sim              `SimPlant`: the exact ZOH plant in the agent process (the default)
    zenoh            agent/plant_client.py: a plant process (`cornet plant --id I`) over Zenoh
    mujoco:FILE.xml  agent/mujoco_plant.py: a MuJoCo model stepped for one period per step
    MODULE:FACTORY   a user's adapter (a hardware driver): `FACTORY(bundle, options)` from an
                     importable module, with `options` an `AdapterOptions`

Every adapter but `zenoh` applies the scenario's plant effects itself (agent/plant.py
`PlantEffects`); a user's hardware has its own noise and limits. This module imports
numpy only: what an adapter imports is its own business.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from shared.bundle import AgentBundle
from shared.errors import ScenarioError

from .plant import SimulatedPlant


@runtime_checkable
class PlantAdapter(Protocol):
    def measure(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> bool: ...
    def actuate(self, k: int, u: np.ndarray) -> None: ...
    def truth(self) -> tuple[np.ndarray, np.ndarray] | None: ...
    def close(self) -> None: ...


@dataclass
class AdapterOptions:
    """What an adapter factory is given beside the bundle."""
    spec: str = "sim"                 # the adapter string as given
    run_mode: str = "lockstep"        # "lockstep" | "realtime"
    session: Any = None               # the agent's Zenoh session (None in the simulator)
    keys: Any = None                  # shared.keys.FleetKeys of the fleet
    meas_stale: int = 2               # realtime: oldest measurement used, in steps
    timeout: float = 1.0              # lockstep: s to wait for a measurement before the plant is lost
    startup: float = 30.0             # s to wait for a plant process to appear
    clock: Any = None                 # realtime: (t0 on time.monotonic(), dt)
    link_key: Any = None              # secure fleet: the plant link's key (shared/out_mac.py), `zenoh` only
    bad: Any = None                   # counts a refused sample at the agent (reason), `zenoh` only


class SimPlant:
    """The exact ZOH plant (agent/plant.py) behind the adapter protocol."""

    def __init__(self, bundle: AgentBundle, options: AdapterOptions | None = None):
        self.plant = SimulatedPlant(bundle)

    def measure(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> bool:
        self.plant.measure(y_s, y_d)
        return True

    def actuate(self, k: int, u: np.ndarray) -> None:
        self.plant.actuate(u)

    def truth(self):
        return self.plant.x, self.plant.w

    def close(self) -> None:
        return None


def split_spec(spec: str) -> tuple[str, str]:
    """'MODULE:FACTORY' -> (MODULE, FACTORY); a bad form raises ScenarioError."""
    mod, sep, fn = spec.partition(":")
    if not sep or not mod or not fn.isidentifier():
        raise ScenarioError(f"plant adapter {spec!r}: expected sim, zenoh, mujoco:FILE.xml or MODULE:FACTORY")
    return mod, fn


BUILTIN_ADAPTERS = ("sim", "zenoh")     # in this package: no code or file is named


def network_adapter_refusal(adapter: str | None, command_line: str | None, where: str) -> str | None:
    """Why a bundle received over the network may not be used as it is (None: it may). A
    plant adapter other than the built-in ones is code (MODULE:FACTORY, imported and called)
    or a file (mujoco:FILE); what the network serves never chooses either (docs/security.md).
    The node's own command line (--plant) decides instead, or a local --bundle FILE."""
    a = adapter or "sim"
    if a in BUILTIN_ADAPTERS or command_line is not None:
        return None
    return (f"{where} names plant adapter {a!r}: an adapter is code or a file, and a bundle received over the "
            f"network never chooses either; name it on this node's own command line (--plant {a}) or give a "
            f"local --bundle FILE")


def open_plant(spec: str | None, bundle: AgentBundle, options: AdapterOptions | None = None) -> PlantAdapter:
    """The adapter named by `spec` (None: the bundle's, i.e. the scenario's choice)."""
    spec = spec or bundle.adapter or "sim"
    options = options or AdapterOptions()
    options.spec = spec
    if spec == "sim":
        return SimPlant(bundle, options)
    if spec == "zenoh":
        from .plant_client import ZenohPlant
        return ZenohPlant(bundle, options)
    if spec.startswith("mujoco:"):
        from .mujoco_plant import MujocoPlant
        return MujocoPlant(bundle, options, spec[len("mujoco:"):])
    mod, fn = split_spec(spec)
    try:
        factory = getattr(importlib.import_module(mod), fn)
    except ImportError as exc:
        raise ScenarioError(f"plant adapter {spec!r}: cannot import module {mod!r}: {exc}") from None
    except AttributeError:
        raise ScenarioError(f"plant adapter {spec!r}: module {mod!r} has no {fn!r}") from None
    adapter = factory(bundle, options)
    missing = [name for name in ("measure", "actuate", "truth", "close") if not callable(getattr(adapter, name, None))]
    if missing:
        raise ScenarioError(f"plant adapter {spec!r}: {fn}() returned a {type(adapter).__name__} without "
                            f"{missing} (the protocol of agent/adapters.py)")
    return adapter
