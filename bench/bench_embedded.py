"""Figures of the C agent (docs/embedded.md), measured, not asserted:

  kernel      us per step of agent 2's step + plant: numpy, cffi, x86-64 and Cortex-M4 (qemu) builds
  footprint   the step kernel + plant hook + wire codec built for a Cortex-M4 (flash, RAM), per
              agent of the paper's examples (coordinator/embedded/c_build.py footprint)
  x86-64      the C agent program's size, and its peak RSS (VmHWM) in a lockstep run of
              Example 1 beside a Python agent's; the C agent's resident kB per kind of mapping
  lockstep    steps/s of Example 1 with agent 2 in C against the all-Python fleet
  realtime    Example 1 at --dt DT with agent 2 in C, then all Python (--repeat N pairs, order
              alternating): every agent's overruns and final |e|, agent 2's side by side

    python bench/bench_embedded.py [--only footprint kernel x86 lockstep realtime] [--dt 0.001] [--duration 10]
                                   [--repeat N] [--cc musl-gcc]

Prints `uptime` beside the figures: the machine is shared.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from coordinator.embedded import c_build  # noqa: E402
from shared.design import design_fleet  # noqa: E402
from shared.scenario import load_scenario  # noqa: E402


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def footprint() -> None:
    why = c_build.arm_toolchain_missing()
    if why:
        print(f"footprint: skipped: {why}")
        return
    print("| example | agent | flash: kernel + plant + codec (B) | RAM: data/bss + state + decode buffer (B) | linked harness flash / RAM (B) |")
    print("|---|---|---|---|---|")
    for n in (1, 2, 3):
        fd = design_fleet(load_scenario(ROOT / "scenarios" / f"paper-example-{n}.toml"))
        for i in fd.scenario.agent_ids:
            f = c_build.footprint(fd.agents[i])
            print(f"| {n} | {i} | {f['flash']:,} = {f['flash_kernel']:,} + {f['flash_plant']:,} + {f['flash_codec']:,} "
                  f"| {f['ram']:,} (state {f['ram_state']:,}, decode {f['ram_decode']:,}) "
                  f"| {f['harness_flash']:,} / {f['harness_ram']:,} |")


def kernel(duration: float) -> None:
    """Per-step cost of agent 2's step + plant (Example 1) on the same test vectors: numpy
    (agent/step.py), the C kernel through cffi, the compiled harness (x86-64), the Cortex-M4
    build under qemu-arm (an emulator: not the board's speed). The harness figures include
    reading the vectors and writing every state (file I/O) and the process start."""
    import tempfile
    import time as _t
    from agent.c_kernel import step_and_plant
    from coordinator.analysis.simulate import simulate
    sc = load_scenario(ROOT / "scenarios" / "paper-example-1.toml").with_overrides(duration=duration)
    fd = design_fleet(sc)
    res = simulate(fd)
    b = fd.agents[2]
    vec, steps = c_build.vectors(fd, res, 2)
    n = len(steps)
    for kern in ("numpy", "c"):
        st, pl = step_and_plant(b, kern)
        t = _t.perf_counter()
        c_build.drive(st, pl, b, steps)
        print(f"kernel {kern:5s} from Python: {1e6 * (_t.perf_counter() - t) / n:.2f} us/step ({n} steps; load: {load()})")
    w = Path(tempfile.mkdtemp())
    runs = [("x86-64 harness", c_build.harness(b), ())]
    if not c_build.arm_toolchain_missing():
        runs.append(("Cortex-M4 build under qemu-arm", c_build.cross_harness(b), ("qemu-arm",)))
    for what, exe, runner in runs:
        t = _t.perf_counter()
        c_build.run_harness(exe, vec, b, w, runner)
        print(f"kernel {what}: {1e6 * (_t.perf_counter() - t) / n:.2f} us/step with its I/O ({n} steps; load: {load()})")


def rss_parts(smaps: str, exe: str) -> dict:
    """kB resident per kind of mapping in a /proc/PID/smaps text: the program's own file,
    shared libraries (libc.so, ld.so), anonymous memory (heap, bss, stacks), the kernel's."""
    parts, kind = {"program": 0, "libraries": 0, "anonymous": 0, "kernel": 0}, None
    for line in smaps.splitlines():
        f = line.split()
        if f and "-" in f[0] and len(f) >= 5 and ":" not in f[0]:
            name = f[5] if len(f) > 5 else ""
            kind = ("program" if name.endswith(exe) else "kernel" if name in ("[vdso]", "[vvar]", "[vsyscall]")
                    else "anonymous" if name in ("", "[heap]", "[stack]") or name.startswith("[anon")
                    else "libraries")
        elif f and f[0] == "Rss:":
            parts[kind] += int(f[1])
    return parts


def _peak_rss(pattern: str, stop: threading.Event, out: dict, exe: str = "cornet_c_agent") -> None:
    while not stop.is_set():
        pids = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout.split()
        for pid in pids:
            try:
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    if line.startswith("VmHWM:"):
                        out[pid] = max(out.get(pid, 0), int(line.split()[1]))
                    if line.startswith("VmRSS:") and int(line.split()[1]) >= out.get("parts-rss", 0):
                        out["parts-rss"] = int(line.split()[1])
                        out["parts"] = rss_parts(Path(f"/proc/{pid}/smaps").read_text(), str(exe))
                priv = 0
                for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
                    if line.startswith(("Private_Clean:", "Private_Dirty:")):
                        priv += int(line.split()[1])
                out[f"private-{pid}"] = max(out.get(f"private-{pid}", 0), priv)
            except OSError:
                pass
        stop.wait(0.2)


def _run(extra: list[str], timeout: float = 600) -> dict:
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", str(ROOT / "scenarios" / "paper-example-1.toml"),
                        "--json", *extra], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise SystemExit(f"cornet run {' '.join(extra)} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout)


def x86(duration: float) -> None:
    fd = design_fleet(load_scenario(ROOT / "scenarios" / "paper-example-1.toml"))
    exe = c_build.c_agent(fd.agents[2])
    stripped = exe.parent / "cornet_c_agent.stripped"
    subprocess.run(["strip", "-o", str(stripped), str(exe)], check=True)
    size = subprocess.run(["size", "-B", str(exe)], capture_output=True, text=True).stdout.splitlines()[1].split()
    cc = c_build.c_compiler() or "cc"
    print(f"C agent program (x86-64, built with {cc}, static unless -DCORNET_STATIC=OFF): {exe.stat().st_size:,} B on disk, "
          f"{stripped.stat().st_size:,} B stripped; text {int(size[0]):,} data {int(size[1]):,} bss {int(size[2]):,}")
    import uuid
    fleet = f"bench-x86-{uuid.uuid4().hex[:8]}"      # this run's processes only (the machine is shared)
    for pattern, what in ((f"{exe} --id 2 .*--fleet {fleet}", "C agent 2"),
                          (f"coordinator.cli agent --id 1 .*{fleet}", "Python agent 1")):
        stop, peaks = threading.Event(), {}
        th = threading.Thread(target=_peak_rss, args=(pattern, stop, peaks, str(exe)), daemon=True)
        th.start()
        _run(["--c-agents", "2", "--duration", str(duration), "--fleet", fleet])
        stop.set()
        th.join()
        rss = [v for k, v in peaks.items() if not str(k).startswith(("private-", "parts"))]
        priv = [v for k, v in peaks.items() if str(k).startswith("private-")]
        print(f"{what}: peak RSS (VmHWM) {max(rss, default=0) / 1024:.2f} MB, of which private (not shared with other "
              f"processes: smaps_rollup Private_*) {max(priv, default=0) / 1024:.2f} MB, over a {duration:g} s lockstep run "
              f"of Example 1 ({len(rss)} process(es) seen); load: {load()}")
        if "parts" in peaks:
            print(f"  {what} at its largest RSS ({peaks['parts-rss']:,} kB), resident kB per mapping: "
                  + ", ".join(f"{k} {v:,}" for k, v in peaks["parts"].items()))


def lockstep(duration: float) -> None:
    for extra, what in (([], "all Python"), (["--c-agents", "2"], "agent 2 in C")):
        rates = [_run(extra + ["--duration", str(duration)])["steps_per_s"] for _ in range(2)]
        print(f"lockstep Example 1, {what}: {', '.join(f'{r:,.0f}' for r in rates)} steps/s; load: {load()}")


# a realtime run of Example 1 "converged": every agent's final |e| at most this (at 1 kHz for
# 10 s the all-Python fleet at load 2-4 ends at 0.0003-0.018; a fleet that lost its inputs, at 0.1-15)
CONVERGED = 0.05


def realtime(dt: float, duration: float, repeat: int = 1) -> None:
    """Example 1 in realtime at `dt`, agent 2 in C and the all-Python fleet back to back (the
    order alternating between repeats, so that a change of load favours neither), each line
    with the load it ran at; then agent 2's overrun fraction side by side per pair."""
    pairs, conv = [], {"agent 2 in C": 0, "all Python": 0}
    for r in range(repeat):
        runs = [(["--c-agents", "2"], "agent 2 in C"), ([], "all Python")]
        got = {}
        for extra, what in (runs if r % 2 == 0 else runs[::-1]):
            before = load()
            doc = _run(["--run-mode", "realtime", "--dt", str(dt), "--duration", str(duration), *extra])
            a = doc["agents"]
            steps = doc["steps"]
            got[what] = 100 * a["2"]["overruns"] / steps
            conv[what] += max(v["final_abs_e"] for v in a.values()) <= CONVERGED
            print(f"realtime Example 1 at dt {dt:g} s for {duration:g} s, {what}: overruns "
                  + ", ".join(f"agent {i} {v['overruns']} ({100 * v['overruns'] / steps:.2f} %)" for i, v in a.items())
                  + "; final |e| " + ", ".join(f"{v['final_abs_e']:.2g}" for v in a.values())
                  + f"; agent 2 received {a['2']['received']:,}, stale {a['2']['stale']:,}, held {a['2']['held']:,}"
                  + f"; load before: {before}; after: {load()}", flush=True)
        pairs.append((got["agent 2 in C"], got["all Python"]))
    print(f"agent 2 overruns at dt {dt:g} s, C against Python, per pair: "
          + "; ".join(f"{c:.2f} % / {py:.2f} %" for c, py in pairs)
          + f"; converged (every agent's final |e| <= {CONVERGED:g}): agent 2 in C {conv['agent 2 in C']} of {repeat}, "
          f"all Python {conv['all Python']} of {repeat}")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--only", nargs="*", default=["footprint", "kernel", "x86", "lockstep", "realtime"])
    p.add_argument("--dt", type=float, default=0.001)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=1, help="realtime: pairs of runs (C, Python), order alternating")
    p.add_argument("--cc", help="the C compiler of zenoh-pico and the C agent (CORNET_C_CC), e.g. musl-gcc")
    args = p.parse_args()
    if args.cc:
        os.environ["CORNET_C_CC"] = args.cc
    os.chdir(ROOT)
    if "footprint" in args.only:
        footprint()
    if "kernel" in args.only:
        kernel(100.0)
    if "x86" in args.only:
        x86(args.duration)
    if "lockstep" in args.only:
        lockstep(args.duration)
    if "realtime" in args.only:
        realtime(args.dt, args.duration, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
