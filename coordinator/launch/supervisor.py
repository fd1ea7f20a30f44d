"""The supervisor of a launch plan's processes: start each child (its stdout and stderr in
the log directory, tied to its parent's life), look up a node's current process for the
fault injector, stop them all (SIGCONT then SIGINT, then SIGKILL after their grace)."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def _die_with_parent():
    # the fleet is stopped with SIGINT: a child must not inherit an ignored SIGINT (a shell
    # without job control starts background commands so: `cornet run ... &` in a script)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:   # Linux: the child gets SIGTERM if cornet run dies (no orphans)
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except Exception as exc:   # not Linux, or no prctl: children may outlive a killed parent
        print(f"cornet run: cannot tie the child to its parent ({exc}); kill it by hand if cornet run dies",
              file=sys.stderr)


class Child:
    def __init__(self, name: str, argv: list[str], logdir: Path):
        self.name = name
        self.out_path = logdir / f"{name}.out"
        self.out = open(self.out_path, "wb")
        self.err_path = logdir / f"{name}.err"
        self.err = open(self.err_path, "wb")
        # a cornet command, or a program by its absolute path (a C agent, docs/embedded.md)
        cmd = list(argv) if Path(argv[0]).is_absolute() else [sys.executable, "-m", "coordinator.cli", *argv]
        self.p = subprocess.Popen(cmd, stdout=self.out,
                                  stderr=self.err, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)

    def tail(self, n: int = 15) -> str:
        self.err.flush()
        try:
            lines = self.err_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join("    " + s for s in lines[-n:])

    def close(self):
        self.out.close()
        self.err.close()


class SharedProcs(dict):
    """node name -> its current process, for the fault injector. The agents of a host share
    one: setting it for one of them (a restarted host) sets it for all of them."""

    def __init__(self, process_of: dict[str, str]):
        super().__init__()
        self._process_of = process_of           # "agent/<i>" -> "agent/<first agent of its process>"

    def __setitem__(self, name, child) -> None:
        key = self._process_of.get(name)
        if key is None:
            super().__setitem__(name, child)
            return
        for other, k in self._process_of.items():
            if k == key:
                super().__setitem__(other, child)


def stop_all(children: list[Child], grace: float = 1.5) -> None:
    for c in children:
        if c.p.poll() is None:
            try:
                c.p.send_signal(signal.SIGCONT)      # a child paused by a fault plan
                c.p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    t = time.monotonic()
    for c in children:
        try:
            c.p.wait(timeout=max(0.0, t + getattr(c, "grace", grace) - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.p.kill()
            c.p.wait()


def plant_stats(c: Child) -> dict:
    """A plant process's final JSON line (counters, latency; agent/plant_process.py), or
    {"lost": True} when it ended without one (killed, crashed)."""
    c.out.flush()
    try:
        lines = (c.out_path.read_text(errors="replace").strip().splitlines())
        doc = json.loads(lines[-1]) if lines else None
    except (OSError, ValueError):
        doc = None
    if not isinstance(doc, dict):
        return {"lost": True, "exit_status": c.p.returncode}
    doc["lost"] = False
    return doc
