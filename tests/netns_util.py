"""A small network-namespace harness for tests that run cornet processes on separate
"hosts" of one machine.

    with Testbed(["a", "b", "c"]) as net:
        p = net.run_in("a", ["cornet", "coordinator", ...], log="coordinator")
        net.link_down("c"); ...; net.link_up("c")

Layout: one namespace per host and a dedicated "switch" namespace holding a Linux
bridge; each host is joined to the bridge by a veth pair (``eth0`` in the host, a bridge
port in the switch). Addresses are link-local IPv4 (169.254.<subnet>.<10 + index>/24) on
those veths only: nothing is routed to or from the machine's real interfaces, and the
switch namespace is the only place the hosts meet. Every name starts with a prefix
unique to this process (``cnt<pid><letter>``), so concurrent test runs do not collide.

Cleanup (``close``, also on exceptions and from the context manager): every process
started with ``run_in`` is killed (its whole process group), every namespace deleted
(which removes the veths and the bridge inside), and any veth still in the root
namespace (a half-finished set-up) deleted. ``sweep_stale`` removes what a killed test
run left behind (namespaces of this harness whose pid no longer exists).

Needs root and iproute2 (``ip netns``); ``unavailable()`` says why not, for a skip.
"""
from __future__ import annotations

import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_counter = itertools.count()
_NS_RE = re.compile(r"^cnt(\d+)[a-z]")


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


def unavailable() -> str | None:
    """None if namespaces can be made here; else the reason (for pytest.skip)."""
    if os.name != "posix" or not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) is not installed"
    name = f"cnt{os.getpid()}probe"
    try:
        r = _ip("netns", "add", name, check=False)
        if r.returncode != 0:
            return f"`ip netns add` fails: {r.stderr.strip()}"
    finally:
        _ip("netns", "del", name, check=False)
    return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale() -> list[str]:
    """Delete namespaces of this harness left by a test process that no longer exists."""
    r = _ip("netns", "list", check=False)
    gone = []
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        m = _NS_RE.match(name)
        if m and not _pid_alive(int(m.group(1))):
            _ip("netns", "del", name, check=False)
            gone.append(name)
    return gone


class Testbed:
    """N host namespaces on one bridge. ``hosts``: short names (letters/digits)."""

    def __init__(self, hosts: list[str], subnet: int = 77, logdir: str | Path | None = None):
        if not hosts or len(hosts) > 200:
            raise ValueError("between 1 and 200 hosts")
        self.prefix = f"cnt{os.getpid()}{chr(97 + next(_counter) % 26)}"
        self.hosts = list(hosts)
        self.subnet = subnet
        self.switch = f"{self.prefix}-sw"
        self.ns = {h: f"{self.prefix}-{h}" for h in hosts}
        self.addr = {h: f"169.254.{subnet}.{10 + i}" for i, h in enumerate(hosts)}
        self._port = {h: f"{self.prefix}s{i}" for i, h in enumerate(hosts)}    # bridge side
        self._tmp_host = {h: f"{self.prefix}h{i}" for i, h in enumerate(hosts)}  # before the move
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self._own_logdir = logdir is None
        self.logdir = Path(logdir) if logdir else Path(tempfile.mkdtemp(prefix=f"{self.prefix}-"))
        self.logdir.mkdir(parents=True, exist_ok=True)
        self._made: list[str] = []
        self._files = []

    # ------------------------------------------------------------------ set-up
    def __enter__(self) -> "Testbed":
        try:
            self.up()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def up(self) -> None:
        for name in [self.switch, *self.ns.values()]:
            if len(self._port[self.hosts[0]]) > 15:
                raise RuntimeError("interface names too long")
            _ip("netns", "add", name)
            self._made.append(name)
            _ip("-n", name, "link", "set", "lo", "up")
        sw = self.switch
        _ip("-n", sw, "link", "add", "br0", "type", "bridge")
        _ip("-n", sw, "link", "set", "br0", "up")
        for h in self.hosts:
            hn, port, tmp = self.ns[h], self._port[h], self._tmp_host[h]
            _ip("link", "add", tmp, "type", "veth", "peer", "name", port)
            _ip("link", "set", port, "netns", sw)
            _ip("link", "set", tmp, "netns", hn)
            _ip("-n", hn, "link", "set", tmp, "name", "eth0")
            _ip("-n", hn, "addr", "add", f"{self.addr[h]}/24", "dev", "eth0")
            _ip("-n", hn, "link", "set", "eth0", "up")
            _ip("-n", sw, "link", "set", port, "master", "br0")
            _ip("-n", sw, "link", "set", port, "up")
        self.wait_reachable()

    def wait_reachable(self, timeout: float = 10.0) -> None:
        """Every bridge port forwards and every host's eth0 is up (no STP: at once)."""
        import json
        deadline = time.monotonic() + timeout
        while True:
            r = _ip("-n", self.switch, "-j", "link", "show", "master", "br0", check=False)
            ports = {d["ifname"]: d for d in json.loads(r.stdout or "[]")}
            ok = all(self._port[h] in ports and "LOWER_UP" in ports[self._port[h]].get("flags", [])
                     for h in self.hosts)
            if ok:
                r = subprocess.run(["bridge", "-n", self.switch, "-j", "link", "show"], capture_output=True,
                                   text=True, timeout=5)
                states = {d["ifname"]: d.get("state") for d in json.loads(r.stdout or "[]")}
                if all(states.get(self._port[h]) == "forwarding" for h in self.hosts):
                    return
            if time.monotonic() > deadline:
                raise RuntimeError(f"bridge ports of {self.switch} not forwarding after {timeout} s")
            time.sleep(0.05)

    # ------------------------------------------------------------------ processes
    def run_in(self, host: str, argv: list[str], log: str | None = None, env: dict | None = None,
               cwd: str | Path | None = None) -> subprocess.Popen:
        """Start argv in the host's namespace (``ip netns exec``; ip execs argv, so the pid
        is argv's own). stdout/stderr go to logdir/<log>.out/.err. Own process group."""
        log = log or f"{host}-{len(self.procs)}"
        out = open(self.logdir / f"{log}.out", "wb")
        err = open(self.logdir / f"{log}.err", "wb")
        self._files += [out, err]
        p = subprocess.Popen(["ip", "netns", "exec", self.ns[host], *map(str, argv)], stdout=out, stderr=err,
                             stdin=subprocess.DEVNULL, env=env, cwd=cwd, start_new_session=True)
        p.log = log   # type: ignore[attr-defined]
        self.procs.append((log, p))
        return p

    def log(self, name: str, stream: str = "err") -> str:
        for f in self._files:
            f.flush()
        try:
            return (self.logdir / f"{name}.{stream}").read_text(errors="replace")
        except OSError:
            return ""

    def logs(self, tail: int = 20) -> str:
        """The last lines of every process's stderr (for assertion messages)."""
        parts = []
        for name, p in self.procs:
            lines = self.log(name).strip().splitlines()[-tail:]
            parts.append(f"--- {name} (rc {p.poll()}):\n" + "\n".join(lines))
        return "\n".join(parts)

    def wait_all(self, timeout: float) -> dict[str, int | None]:
        """Wait until every process has exited or `timeout` s pass; {log: returncode or None}."""
        deadline = time.monotonic() + timeout
        for _, p in self.procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        return {name: p.poll() for name, p in self.procs}

    def kill_all(self, grace: float = 1.0) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except (ProcessLookupError, PermissionError):
                    pass
        deadline = time.monotonic() + grace
        for _, p in self.procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
                p.wait(timeout=5)

    # ------------------------------------------------------------------ faults
    def link_down(self, *hosts: str) -> None:
        """Pull the host's cable: its bridge port goes down (the host keeps its address,
        loses carrier; nothing reaches or leaves it until link_up)."""
        for h in hosts:
            _ip("-n", self.switch, "link", "set", self._port[h], "down")

    def link_up(self, *hosts: str) -> None:
        for h in hosts:
            _ip("-n", self.switch, "link", "set", self._port[h], "up")

    # ------------------------------------------------------------------ cleanup
    def close(self) -> None:
        try:
            self.kill_all()
        finally:
            for f in self._files:
                try:
                    f.close()
                except OSError:
                    pass
            for name in reversed(self._made):
                _ip("netns", "del", name, check=False)
            self._made.clear()
            for h in self.hosts:      # a veth not yet moved into a namespace
                for dev in (self._tmp_host[h], self._port[h]):
                    if Path(f"/sys/class/net/{dev}").exists():
                        _ip("link", "del", dev, check=False)
            if self._own_logdir and not os.environ.get("CORNET_KEEP_NETNS_LOGS"):
                shutil.rmtree(self.logdir, ignore_errors=True)


def cornet_argv() -> list[str]:
    """How to start `cornet` from inside a namespace: the venv's script next to this
    interpreter, else `python -m coordinator.cli`."""
    script = Path(sys.executable).with_name("cornet")
    return [str(script)] if script.exists() else [sys.executable, "-m", "coordinator.cli"]


def full_mesh(endpoints: dict[str, str], me: str) -> list[str]:
    """Every endpoint except my own (Zenoh 1.x peers do not relay)."""
    return [e for k, e in endpoints.items() if k != me]


# --------------------------------------------------------------------------- a cornet fleet
# The ports of deploy/zenoh/*.json5: coordinator 7447, leader 7448, agent i 7450 + i.
def port_of(node: str) -> int:
    if node == "coordinator":
        return 7447
    if node == "leader":
        return 7448
    return 7450 + int(node.split("-")[1])


def fleet_endpoints(net: Testbed, placement: dict[str, str]) -> dict[str, str]:
    """{node: tcp/<its host's address>:<its port>} for placement {node: host}."""
    return {n: f"tcp/{net.addr[h]}:{port_of(n)}" for n, h in placement.items()}


def mesh_flags(eps: dict[str, str], node: str, connect: list[str] | None = None) -> list[str]:
    """-l my endpoint, -e every other one (or `connect`), multicast scouting off."""
    out = ["-l", eps[node], "--no-multicast-scouting"]
    for e in (full_mesh(eps, node) if connect is None else connect):
        out += ["-e", e]
    return out


def render_deploy_config(src: Path, dst: Path, hosts: dict[str, str]) -> Path:
    """A shipped deploy/zenoh config with its documentation addresses (host A 192.0.2.1,
    B .2, C .3) replaced by `hosts` {"A": addr, ...}."""
    text = src.read_text()
    for letter, doc in (("A", "192.0.2.1"), ("B", "192.0.2.2"), ("C", "192.0.2.3")):
        if letter in hosts:
            text = text.replace(doc, hosts[letter])
    dst.write_text(text)
    return dst


ORDER = ("coordinator", "leader")   # then agent-1, agent-2, ...: the dial order of deploy/zenoh


def dial_earlier(eps: dict[str, str], node: str) -> list[str]:
    """One dialer per pair (deploy/zenoh/*.json5): connect to the nodes before me in the
    order coordinator, leader, agent 1, 2, ... Every pair still gets its own link."""
    rank = lambda n: ORDER.index(n) if n in ORDER else 1 + int(n.split("-")[1])
    return [e for n, e in eps.items() if rank(n) < rank(node)]


def start_fleet(net: Testbed, scenario: str | Path, placement: dict[str, str], zflags: dict[str, list[str]],
                fleet: str, run_mode: str = "lockstep", coordinator_args: list[str] = (),
                node_args: dict[str, list[str]] | None = None, env: dict[str, dict] | None = None,
                cwd: str | Path | None = None) -> dict[str, subprocess.Popen]:
    """Start `cornet coordinator|leader|agent --id I` on their hosts: placement {node: host}
    with nodes "coordinator", "leader", "agent-<id>"; zflags {node: zenoh flags}."""
    base = cornet_argv()
    node_args, env = node_args or {}, env or {}
    procs = {}
    for node, host in placement.items():
        common = [*zflags.get(node, []), "--fleet", fleet, "--run-mode", run_mode, *node_args.get(node, [])]
        if node == "coordinator":
            argv = [*base, "coordinator", str(scenario), *common, *coordinator_args]
        elif node == "leader":
            argv = [*base, "leader", *common]
        else:
            argv = [*base, "agent", "--id", node.split("-")[1], *common]
        e = {k: v for k, v in os.environ.items() if k != "ZENOH_CONFIG"}   # only where asked
        e.update(env.get(node, {}))
        procs[node] = net.run_in(host, argv, log=node, env=e, cwd=cwd)
    return procs
