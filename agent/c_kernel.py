"""The generated C step (shared/codegen.py) run from Python through cffi: "one kernel, two
languages".

`CStep` has the interface of agent/step.py `AgentStep` (observe, advance, predict, estimate;
z, u, yhat, r as numpy arrays, here views onto the C state), and `CSimPlant` that of the
in-agent plant (agent/adapters.py `SimPlant`), both backed by the one kernel compiled for the
bundle. The compiled C agent (agent/c/) links the same sources built with the same flags, so
a Python fleet or `cornet simulate --agent-path --c-agents I` using this kernel for agent I
computes what the C agent computes, bit for bit; the numpy step stays the default and the
reference (the two agree to rounding: shared/codegen.py).

Needs cffi and a C compiler (the optional `c` extra); nothing is imported until used.
Kernels are built once per bundle hash into $CORNET_CACHE (default ~/.cache/cornet)/kernels/.
"""
from __future__ import annotations

import fcntl
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

from agent.adapters import SimPlant
from shared.bundle import AgentBundle
from shared.codegen import kernel_sources
from shared.errors import ScenarioError

# the flags of the C agent's build too (agent/c/CMakeLists.txt): same code, same bits
CFLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math"]

_CDEF = """
typedef struct { double z[...]; double u[...]; double yhat[...]; double r[...]; ...; } cornet_step_t;
typedef struct { double x[...]; double w[...]; int64_t saturated; ...; } cornet_plant_t;
void cornet_step_init(cornet_step_t *st);
int cornet_prepared(double degree);
void cornet_observe(cornet_step_t *st, int64_t k, const double *y_s, const double *y_d);
int cornet_advance(cornet_step_t *st, int32_t count, const double *weights, const double *r_nb);
void cornet_predict(cornet_step_t *st);
void cornet_estimate(const cornet_step_t *st, double *xbar_hat);
void cornet_plant_init(cornet_plant_t *pl);
void cornet_plant_measure(cornet_plant_t *pl, double *y_s, double *y_d);
void cornet_plant_actuate(cornet_plant_t *pl, const double *u);
"""

_loaded: dict[str, object] = {}


def cache_root() -> Path:
    return Path(os.environ.get("CORNET_CACHE") or Path.home() / ".cache" / "cornet")


def load_kernel(bundle: AgentBundle):
    """The compiled cffi module of this bundle's kernel (built on first use, then reused)."""
    try:
        import cffi
    except ImportError:
        raise ScenarioError("the C kernel needs cffi: pip install 'cornet[c]'") from None
    src = kernel_sources(bundle)
    from shared.codegen import bundle_sha256
    sha = bundle_sha256(bundle)
    if sha in _loaded:
        return _loaded[sha]
    name = f"_cornet_kernel_{sha[:20]}"
    d = cache_root() / "kernels" / sha[:20]
    d.mkdir(parents=True, exist_ok=True)
    with open(d / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)          # fleets start many agents at once
        built = sorted(d.glob(f"{name}*.so"))
        if not built:
            for fname, text in src.items():
                (d / fname).write_text(text)
            ffi = cffi.FFI()
            ffi.cdef(_CDEF)
            ffi.set_source(name, '#include "cornet_kernel.h"',
                           sources=[str(d / "cornet_kernel.c"), str(d / "cornet_plant.c")],
                           include_dirs=[str(d)], extra_compile_args=CFLAGS)
            try:
                out = ffi.compile(tmpdir=str(d), verbose=False)
            except Exception as exc:        # a compiler error: say which, not a traceback
                raise ScenarioError(f"agent {bundle.agent_id}: building the C kernel in {d} failed: {exc}") from None
            built = [Path(out)]
    spec = importlib.util.spec_from_file_location(name, built[0])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    _loaded[sha] = mod
    return mod


def _view(ffi, arr, n: int) -> np.ndarray:
    return np.frombuffer(ffi.buffer(arr), dtype=np.float64)[:n]


class CStep:
    """agent/step.py `AgentStep` on the generated C kernel (same interface, same attributes)."""

    def __init__(self, bundle: AgentBundle, max_neighbours: int = 16):
        b = bundle
        self.bundle = b
        self.delay = int(b.delay)
        self._mod = load_kernel(b)
        ffi, lib = self._mod.ffi, self._mod.lib
        self._lib, self._ffi = lib, ffi
        self._st = ffi.new("cornet_step_t *")
        lib.cornet_step_init(self._st)
        self.z = _view(ffi, self._st.z, b.nz)
        self.u = _view(ffi, self._st.u, b.m)
        self.yhat = _view(ffi, self._st.yhat, b.p2)
        self.r = _view(ffi, self._st.r, b.p2)
        self.max_neighbours = max_neighbours
        self._ys = np.zeros(b.p1)
        self._yd = np.zeros(b.p2)
        self._xhat = np.zeros(b.E.shape[0])
        self._p2 = b.p2
        self._dp = ffi.cast("double *", 0)

    @property
    def k(self) -> int:
        return int(self._st.k)

    def _ptr(self, a: np.ndarray):
        return self._ffi.from_buffer("double[]", a)

    def observe(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> None:
        ys = np.ascontiguousarray(y_s, dtype=np.float64)
        yd = np.ascontiguousarray(y_d, dtype=np.float64)
        self._lib.cornet_observe(self._st, k, self._ptr(ys) if ys.size else self._dp,
                                 self._ptr(yd) if yd.size else self._dp)

    def advance(self, count: int, weights: np.ndarray, r_nb: np.ndarray) -> None:
        w = np.ascontiguousarray(weights[:count], dtype=np.float64)
        r = np.ascontiguousarray(r_nb[:count, :self._p2], dtype=np.float64)
        rc = self._lib.cornet_advance(self._st, count, self._ptr(w) if count else self._dp,
                                      self._ptr(r) if r.size else self._dp)
        if rc != 0:
            degree = float(sum(float(x) for x in w))
            raise KeyError(f"agent {self.bundle.agent_id}: no observer matrices prepared for in-degree "
                           f"{degree:g}; prepared: {self.bundle.degrees.tolist()}")

    def predict(self) -> None:
        self._lib.cornet_predict(self._st)

    def estimate(self) -> np.ndarray:
        self._lib.cornet_estimate(self._st, self._ptr(self._xhat))
        return self._xhat.copy()


class CSimulatedPlant:
    """agent/plant.py `SimulatedPlant` on the generated C plant (x, w: views on the C state)."""

    def __init__(self, bundle: AgentBundle):
        self.b = bundle
        self._mod = load_kernel(bundle)
        ffi, lib = self._mod.ffi, self._mod.lib
        self._ffi, self._lib = ffi, lib
        self._pl = ffi.new("cornet_plant_t *")
        lib.cornet_plant_init(self._pl)
        self.x = _view(ffi, self._pl.x, bundle.n)
        self.w = _view(ffi, self._pl.w, bundle.q)
        self._dp = ffi.cast("double *", 0)

    @property
    def saturated(self) -> int:
        return int(self._pl.saturated)

    def _ptr(self, a):
        return self._ffi.from_buffer("double[]", a) if a.size else self._dp

    def measure(self, y_s: np.ndarray, y_d: np.ndarray) -> None:
        self._lib.cornet_plant_measure(self._pl, self._ptr(y_s), self._ptr(y_d))

    def actuate(self, u: np.ndarray) -> None:
        self._lib.cornet_plant_actuate(self._pl, self._ptr(np.ascontiguousarray(u, dtype=np.float64)))


class CSimPlant(SimPlant):
    """The in-agent plant adapter (agent/adapters.py `SimPlant`) on the C plant: a SimPlant
    whose `plant` is the C one (checkpoints and restores read and write its x, w)."""

    def __init__(self, bundle: AgentBundle, options=None):
        self.plant = CSimulatedPlant(bundle)


def step_and_plant(bundle: AgentBundle, kernel: str = "numpy", plant_spec: str | None = None, options=None):
    """(step, plant adapter) of an agent for `kernel` "numpy" (agent/step.py, the default and
    the reference) or "c" (this module; the in-agent plant too, unless another adapter is named)."""
    from agent.adapters import open_plant
    from agent.step import AgentStep
    if kernel == "numpy":
        return AgentStep(bundle), open_plant(plant_spec, bundle, options)
    if kernel != "c":
        raise ScenarioError(f"kernel {kernel!r} is neither 'numpy' nor 'c'")
    spec = plant_spec or getattr(bundle, "adapter", "sim") or "sim"
    plant = CSimPlant(bundle) if spec == "sim" else open_plant(plant_spec, bundle, options)
    return CStep(bundle), plant
