"""Building C agents: the generated sources (shared/codegen.py) with the templates of agent/c/,
zenoh-pico built once from its tarball, the C agent program, the test-vector harness; and the
command line a fleet starts a C agent with (coordinator/launch/run_cmd.py calls `c_agent_argv`).

Caches, keyed by content so that repeated runs and tests reuse them:

    $CORNET_CACHE/zenoh-pico/<tarball sha256[:16]>/install   zenoh-pico, static, Release
    $CORNET_CACHE/c-agents/agent<I>-<hash>/                 one agent's sources and programs (the
                                                             hash: bundle, templates and flags)

($CORNET_CACHE defaults to ~/.cache/cornet.) The zenoh-pico tarball is $ZENOH_PICO_SRC (a
tarball or an unpacked source tree), else <repo>/../shared/vendor/zenoh-pico-1.9.0.tar.gz.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import tarfile
from pathlib import Path

import numpy as np

from coordinator.embedded.pico_patches import ZENOH_PICO_PATCHES   # applied before zenoh-pico is built
from shared.codegen import bundle_sha256, kernel_sources
from shared.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
TEMPLATES = ROOT / "agent" / "c"
ZENOH_PICO_TARBALL = "zenoh-pico-1.9.0.tar.gz"
TEMPLATE_FILES = ("cornet_wire.c", "cornet_wire.h", "cornet_sha256.c", "cornet_sha256.h", "cornet_agent.c",
                  "cornet_resolve.c",
                  "cornet_qemu_harness.c", "cornet_sizes.c",
                  "cornet_harness.c", "CMakeLists.txt")
# the flags of agent/c_kernel.py CFLAGS: the cffi kernel and the C agent compute the same bits
KERNEL_CFLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math")


def cache_root() -> Path:
    return Path(os.environ.get("CORNET_CACHE") or Path.home() / ".cache" / "cornet")


def c_compiler() -> str:
    """The C compiler of zenoh-pico and the C agent program: $CORNET_C_CC (e.g. musl-gcc: a
    static program on musl's C library, docs/embedded.md), else CMake's default (cc)."""
    return os.environ.get("CORNET_C_CC", "")


def _run(cmd: list[str], what: str, cwd: Path | None = None, log: Path | None = None) -> None:
    env = dict(os.environ, CC=c_compiler()) if c_compiler() else None
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env)
    if log is not None:
        log.write_text(p.stdout + p.stderr)
    if p.returncode != 0:
        tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-12:])
        raise ScenarioError(f"{what} failed (exit {p.returncode}): {' '.join(cmd)}\n{tail}")


class _Lock:
    """An exclusive file lock on DIR/.lock (several processes of a fleet or tests build at once)."""

    def __init__(self, d: Path):
        d.mkdir(parents=True, exist_ok=True)
        self.f = open(d / ".lock", "w")

    def __enter__(self):
        fcntl.flock(self.f, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc):
        self.f.close()


# --------------------------------------------------------------------------- sources
def write_sources(bundle, out: Path, templates=TEMPLATE_FILES) -> dict[str, Path]:
    """The generated kernel and plant hook plus the templates (codec, main, CMake) in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, text in kernel_sources(bundle).items():
        (out / name).write_text(text)
        written[name] = out / name
    for name in templates:
        shutil.copyfile(TEMPLATES / name, out / name)
        written[name] = out / name
    return written


# --------------------------------------------------------------------------- zenoh-pico
def zenoh_pico_source() -> Path:
    env = os.environ.get("ZENOH_PICO_SRC")
    cands = [Path(env)] if env else [ROOT.parent / "shared" / "vendor" / ZENOH_PICO_TARBALL,
                                      Path("/work/shared/vendor") / ZENOH_PICO_TARBALL]
    for c in cands:
        if c.exists():
            return c
    raise ScenarioError(f"zenoh-pico source not found (tried {', '.join(map(str, cands))}): set ZENOH_PICO_SRC "
                        f"to the tarball or a source tree")


def _tree_hash(p: Path) -> str:
    if p.is_file():
        return hashlib.sha256(p.read_bytes()).hexdigest()
    h = hashlib.sha256()
    for f in sorted(p.rglob("*")):
        if f.is_file() and "build" not in f.relative_to(p).parts[:1]:
            h.update(str(f.relative_to(p)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


# zenoh-pico's build options: Release, static; batches of 64 KiB instead of its 2 KiB default
# (a flood of large samples through a router - the fault plans' "oversized" kind at 600/s -
# otherwise backs the router's queue to this client up until the lockstep fleet stalls); for
# size (the C agent's binary and RSS, docs/embedded.md): -Os (a patch, pico_patches.py) with a
# section per function so that the program's --gc-sections drops what it does not call, and the
# features a TCP client of a router does not use left out (UDP links, scouting, queryables, the
# encoding table). Z_FEATURE_MATCHING and Z_FEATURE_MULTICAST_TRANSPORT stay: 1.9.0 does not link without.
ZENOH_PICO_OPTIONS = ("-DBUILD_SHARED_LIBS=OFF", "-DBUILD_EXAMPLES=OFF", "-DBUILD_TESTING=OFF",
                      "-DBUILD_INTEGRATION=OFF", "-DCMAKE_BUILD_TYPE=Release", "-DBATCH_UNICAST_SIZE=65535",
                      "-DCMAKE_C_FLAGS=-ffunction-sections -fdata-sections", "-DZ_FEATURE_SCOUTING=0",
                      "-DZ_FEATURE_LINK_UDP_MULTICAST=0", "-DZ_FEATURE_LINK_UDP_UNICAST=0",
                      "-DZ_FEATURE_QUERYABLE=0", "-DZ_FEATURE_ENCODING_VALUES=0")


def _patch(tree: Path, patches: tuple = ZENOH_PICO_PATCHES) -> None:
    for rel, old, new, why in patches:
        f = tree / rel
        text = f.read_text()
        if text.count(old) != 1:
            raise ScenarioError(f"zenoh-pico patch '{why}': {rel} does not hold the expected code once "
                                f"(another zenoh-pico version?); see coordinator/embedded/pico_patches.py")
        f.write_text(text.replace(old, new))


def zenoh_pico_options() -> tuple[str, ...]:
    """ZENOH_PICO_OPTIONS, and zenoh-pico's log level from $CORNET_ZENOH_PICO_LOG (error, warn,
    info, debug: its messages on the C agent's stdout; for diagnosis, off by default)."""
    level = os.environ.get("CORNET_ZENOH_PICO_LOG", "")
    if level and level.lower() not in ("error", "warn", "info", "debug"):
        raise ScenarioError(f"CORNET_ZENOH_PICO_LOG={level}: expected error, warn, info or debug")
    return ZENOH_PICO_OPTIONS + ((f"-DZENOH_LOG={level.upper()}",) if level else ())


def zenoh_pico(jobs: int = 2, patches: tuple = ZENOH_PICO_PATCHES) -> Path:
    """The install prefix of zenoh-pico built from its source (static library, Release),
    built once per source hash and cached. `patches`: ZENOH_PICO_PATCHES, or a subset of it
    for a before/after comparison (bench/zenoh_pico_router_rate.py --without-qos)."""
    src = zenoh_pico_source()
    key = hashlib.sha256((_tree_hash(src) + " ".join(zenoh_pico_options()) + repr(patches) + c_compiler()).encode()
                         ).hexdigest()[:16]
    d = cache_root() / "zenoh-pico" / key
    inst = d / "install"
    if (inst / "lib" / "libzenohpico.a").exists():
        return inst
    with _Lock(d):
        if (inst / "lib" / "libzenohpico.a").exists():
            return inst
        work = d / "src"
        if work.exists():
            shutil.rmtree(work)
        if src.is_file():
            with tarfile.open(src) as tf:
                tf.extractall(work, filter="data")
            tops = [p for p in work.iterdir() if p.is_dir()]
            tree = tops[0] if len(tops) == 1 else work
        else:                          # a source tree: patched in a copy, never in place
            tree = work / "zenoh-pico"
            shutil.copytree(src, tree, ignore=shutil.ignore_patterns("build"))
        _patch(tree, patches)
        build = d / "build"
        _run(["cmake", "-S", str(tree), "-B", str(build), *zenoh_pico_options(), f"-DCMAKE_INSTALL_PREFIX={inst}"],
             "configuring zenoh-pico", log=d / "configure.log")
        _run(["cmake", "--build", str(build), "-j", str(jobs)], "building zenoh-pico", log=d / "build.log")
        _run(["cmake", "--install", str(build)], "installing zenoh-pico", log=d / "install.log")
        shutil.rmtree(work, ignore_errors=True)
    return inst


# --------------------------------------------------------------------------- programs
def build_dir(bundle) -> Path:
    """$CORNET_CACHE/c-agents/<key>: the key hashes the bundle, every template and the generated
    sources, so an edited codec, main or code generator is rebuilt, not reused."""
    h = hashlib.sha256(bundle_sha256(bundle).encode())
    for name in TEMPLATE_FILES:
        h.update((TEMPLATES / name).read_bytes())
    for name, src in sorted(kernel_sources(bundle).items()):
        h.update(name.encode() + b"\0" + src.encode())
    h.update((" ".join(KERNEL_CFLAGS + zenoh_pico_options()) + repr(ZENOH_PICO_PATCHES) + c_compiler()).encode())
    return cache_root() / "c-agents" / f"agent{bundle.agent_id}-{h.hexdigest()[:16]}"


def harness(bundle, cc: str = "cc", extra=(), suffix: str = "host") -> Path:
    """The test-vector driver of this bundle's kernel (agent/c/cornet_harness.c), compiled with
    `cc` (cached per bundle hash and suffix)."""
    d = build_dir(bundle)
    exe = d / f"cornet_harness-{suffix}"
    if exe.exists():
        return exe
    with _Lock(d):
        if not exe.exists():
            write_sources(bundle, d / "src", ("cornet_harness.c",))
            s = d / "src"
            _run([cc, *KERNEL_CFLAGS, *extra, "-o", str(exe), str(s / "cornet_harness.c"), str(s / "cornet_kernel.c"),
                  str(s / "cornet_plant.c")], f"compiling the kernel harness with {cc}")
    return exe


def c_agent(bundle, jobs: int = 2) -> Path:
    """The C agent program of this bundle (agent/c/cornet_agent.c on zenoh-pico), built with
    CMake against the cached zenoh-pico; cached per bundle hash."""
    zp = zenoh_pico(jobs)
    d = build_dir(bundle)
    exe = d / "build" / "cornet_c_agent"
    if exe.exists():
        return exe
    with _Lock(d):
        if not exe.exists():
            write_sources(bundle, d / "src")
            _run(["cmake", "-S", str(d / "src"), "-B", str(d / "build"), f"-DZENOH_PICO_DIR={zp}",
                  "-DCMAKE_BUILD_TYPE=Release"], "configuring the C agent", log=d / "configure.log")
            _run(["cmake", "--build", str(d / "build"), "-j", str(jobs), "--target", "cornet_c_agent"],
                 "building the C agent", log=d / "build.log")
    return exe


# --------------------------------------------------------------------------- test vectors
def vectors(fd, res, agent_id: int, skip=()) -> tuple[bytes, list[tuple[int, list[tuple[float, np.ndarray]]]]]:
    """Agent `agent_id`'s neighbour inputs in the simulation `res` (the per-agent path of
    coordinator/analysis/simulate.py, keep_states): per step k the (weight, r_j[k - delay]) of its
    in-neighbours in the graph of step k - delay, as the harness's VECTORS bytes and as a
    list. Steps in `skip` are not executed (count -1: predict)."""
    sc = fd.scenario
    b = fd.agents[agent_id]
    delay = sc.delay
    r = {j: res.y_d[j] - res.yhat[j] for j in sc.agent_ids}
    r[0] = res.y0
    segs = fd.schedule.segments
    out, steps = bytearray(), []
    for k in range(res.steps):
        if k in skip:
            out += np.int32(-1).tobytes()
            steps.append((-1, []))
            continue
        m = k - delay
        nb = []
        if m >= 0:
            g = segs[fd.schedule.segment_index(m)].graph
            nb = [(float(w), r[j][m]) for j, w in fd.schedule.neighbours_in_graph(g, agent_id)]
        out += np.int32(len(nb)).tobytes()
        out += np.array([w for w, _ in nb], dtype="<f8").tobytes()
        out += np.array([v for _, v in nb], dtype="<f8").reshape(len(nb), b.p2).tobytes()
        steps.append((len(nb), nb))
    return bytes(out), steps


def drive(step, plant, b, steps) -> np.ndarray:
    """The harness's loop in Python on (step, plant): the same OUT rows the harness writes."""
    rows = []
    ys, yd = np.zeros(b.p1), np.zeros(b.p2)
    w = np.zeros(64)
    rn = np.zeros((64, b.p2))
    for k, (count, nb) in enumerate(steps):
        if count < 0:
            step.predict()
        else:
            plant.measure(k, ys, yd)
            step.observe(k, ys, yd)
        x, wv = plant.truth()
        rows.append(np.concatenate([step.z, step.u, step.yhat, step.r, x, wv]))
        if count >= 0:
            for c, (wt, v) in enumerate(nb):
                w[c] = wt
                rn[c] = v
            step.advance(count, w, rn)
        plant.actuate(k, step.u)
    return np.array(rows)


def run_harness(exe: Path, vec: bytes, b, workdir: Path, runner=()) -> np.ndarray:
    """Run a compiled harness (under `runner`, e.g. qemu-arm) on VECTORS; its rows."""
    vin, vout = workdir / "vectors.bin", workdir / "out.bin"
    vin.write_bytes(vec)
    _run([*runner, str(exe), str(vin), str(vout)], f"running {exe.name}")
    width = b.nz + b.m + 2 * b.p2 + b.n + b.q
    return np.frombuffer(vout.read_bytes(), dtype="<f8").reshape(-1, width)


def wire_codec():
    """agent/c/cornet_wire.c through cffi (the C agent's decoder, for tests against
    shared/wire.py): a module with lib.cw_decode_out; built once per source hash."""
    import importlib.util
    import sys
    import cffi
    src = (TEMPLATES / "cornet_wire.c").read_bytes() + (TEMPLATES / "cornet_wire.h").read_bytes()
    key = hashlib.sha256(src).hexdigest()[:16]
    name = f"_cornet_wire_{key}"
    d = cache_root() / "wire" / key
    with _Lock(d):
        built = sorted(d.glob(f"{name}*.so"))
        if not built:
            ffi = cffi.FFI()
            ffi.cdef("typedef struct { ...; } cw_doc; int cw_decode_out(cw_doc *d, const uint8_t *data, size_t len, "
                     "int64_t src, int p2, double *out, int64_t *k); extern const char *const CW_REASONS[13];")
            ffi.set_source(name, '#include "cornet_wire.h"', sources=[str(TEMPLATES / "cornet_wire.c")],
                           include_dirs=[str(TEMPLATES)], extra_compile_args=list(KERNEL_CFLAGS))
            built = [Path(ffi.compile(tmpdir=str(d)))]
    spec = importlib.util.spec_from_file_location(name, built[0])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod


# --------------------------------------------------------------------------- Cortex-M4
ARM_CC = "arm-none-eabi-gcc"
ARM_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")


def arm_toolchain_missing() -> str | None:
    """Why the Cortex-M4 build cannot run here (None: arm-none-eabi-gcc and qemu-arm exist)."""
    missing = [t for t in (ARM_CC, "arm-none-eabi-size", "qemu-arm") if shutil.which(t) is None]
    return (f"{', '.join(missing)} not installed (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
            f"qemu-user)") if missing else None


def cross_harness(bundle) -> Path:
    """The kernel and agent/c/cornet_qemu_harness.c for a Cortex-M4 (no C library; Linux
    system calls, so that qemu-arm user mode runs it on test vectors); cached."""
    d = build_dir(bundle)
    exe = d / "cornet_harness-cortex-m4.elf"
    if exe.exists():
        return exe
    with _Lock(d):
        if not exe.exists():
            s = d / "src-arm"
            write_sources(bundle, s, ("cornet_qemu_harness.c",))
            _run([ARM_CC, *ARM_FLAGS, *KERNEL_CFLAGS, "-ffreestanding", "-nostdlib", "-static", "-Wl,-Ttext=0x10000",
                  "-Wl,-e,_start", "-o", str(exe), str(s / "cornet_qemu_harness.c"), str(s / "cornet_kernel.c"),
                  str(s / "cornet_plant.c"), "-lgcc"], "cross-compiling the kernel harness for a Cortex-M4")
    return exe


def footprint(bundle) -> dict:
    """Flash and RAM of the step kernel, plant hook and wire codec compiled for a Cortex-M4
    (-O2, the kernel flags; arm-none-eabi-size of each object): flash = text + data, RAM =
    data + bss + the state a board allocates (cornet_step_t, cornet_plant_t, one cw_doc to
    decode into). The SHA-256 check and zenoh-pico are not counted (the network's part)."""
    import struct
    d = build_dir(bundle) / "footprint"
    write_sources(bundle, d, ("cornet_wire.c", "cornet_wire.h", "cornet_sizes.c"))
    out = {}
    for name in ("cornet_kernel", "cornet_plant", "cornet_wire", "cornet_sizes"):
        obj = d / f"{name}.o"
        _run([ARM_CC, *ARM_FLAGS, *KERNEL_CFLAGS, "-c", "-o", str(obj), str(d / f"{name}.c")],
             f"cross-compiling {name}.c")
        p = subprocess.run(["arm-none-eabi-size", "-B", str(obj)], capture_output=True, text=True, check=True)
        text, data, bss = (int(x) for x in p.stdout.splitlines()[1].split()[:3])
        out[name] = {"text": text, "data": data, "bss": bss}
    _run(["arm-none-eabi-objcopy", "-O", "binary", "-j", ".rodata", str(d / "cornet_sizes.o"), str(d / "sizes.bin")],
         "reading the state sizes")
    step, plant, doc = struct.unpack("<3I", (d / "sizes.bin").read_bytes()[:12])
    parts = ("cornet_kernel", "cornet_plant", "cornet_wire")
    # a whole linked program (the qemu harness: kernel, plant, its loop and libgcc's soft-float
    # double routines, no C library) for what the objects leave out
    p = subprocess.run(["arm-none-eabi-size", "-B", str(cross_harness(bundle))], capture_output=True, text=True,
                       check=True)
    ht, hd, hb = (int(x) for x in p.stdout.splitlines()[1].split()[:3])
    return {"agent": bundle.agent_id,
            "flash": sum(out[n]["text"] + out[n]["data"] for n in parts),
            "flash_kernel": out["cornet_kernel"]["text"] + out["cornet_kernel"]["data"],
            "flash_plant": out["cornet_plant"]["text"] + out["cornet_plant"]["data"],
            "flash_codec": out["cornet_wire"]["text"] + out["cornet_wire"]["data"],
            "ram": sum(out[n]["data"] + out[n]["bss"] for n in parts) + step + plant + doc,
            "ram_state": step + plant, "ram_decode": doc, "harness_flash": ht + hd, "harness_ram": hd + hb}
