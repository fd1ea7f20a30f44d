"""Resource bounds, checked before any work starts (docs/scenario.md, "Limits").

Sizes are bounded when a scenario is read (`check_sizes`): the design solves Riccati and
regulator equations of the agent's dimensions, the certificate works with matrices of the
whole network's dimension, so those are what is bounded. Memory that grows with the run
length (the trajectories `cornet simulate` keeps, and those the coordinator of
`cornet run` gathers) is estimated by `trajectory_bytes` and refused by `check_memory`
with what would fit; the recording itself is streamed to disk and does not count.

The memory limit is ``CORNET_MAX_MEMORY_MB`` (environment) or `DEFAULT_MEMORY_MB`.
"""
from __future__ import annotations

import os

from .errors import ScenarioError

# no count of agents is a limit: a fleet is refused when its fixed memory would not fit
# (`check_fleet`, estimated from the number of agents and graphs before anything is parsed)
MAX_NAME_CHARS = 1000       # a scenario's name (printable characters only)
MAX_DIM = 64                 # n, m, q, p1, p2, r and the leader's n0, each
MAX_GRAPHS = 1024
MAX_SEQUENCE = 100_000       # entries of [switching] sequence
MAX_PERIOD_STEPS = 10_000_000  # steps in one switching period (the schedule keeps one int per step)
MAX_STEPS = 10 ** 15         # steps of one run (exact as a float; check_memory bounds what is kept)
MAX_NETWORK_DIM = 3000       # states of the whole closed loop the certificate's dense matrices hold
MAX_FAULTS = 10_000
# outside files are counted and bounded before they are parsed (parsing is what costs: a
# 59 MB trace took 1.7 GB and 52 s, a 53 MB fault plan 701 MB and 23 s, a 4,000 x 4,000
# matrix 25 s before these bounds)
MAX_TRACE_BYTES = 8 * 2 ** 20          # ~400,000 rows of "123.45,g1"
MAX_TRACE_ROWS = 200_000               # a switch every 10 ms for 2,000 s
MAX_FAULT_PLAN_BYTES = 2 * 2 ** 20     # MAX_FAULTS faults of ~200 bytes
# numbers in a scenario's arrays: 8 full MAX_DIM x MAX_DIM matrices per agent for 256 agents
# (or ~400,000 agents of Example 1's sizes; a dense adjacency of 1,000 agents is 1e6)
MAX_SCENARIO_NUMBERS = 8 * MAX_DIM ** 2 * 256
DEFAULT_MEMORY_MB = 2048


def memory_limit_bytes() -> int:
    """CORNET_MAX_MEMORY_MB (a positive number), else DEFAULT_MEMORY_MB."""
    raw = os.environ.get("CORNET_MAX_MEMORY_MB")
    if raw is None:
        return DEFAULT_MEMORY_MB * 2 ** 20
    try:
        mb = float(raw)
        if not mb > 0 or mb != mb or mb == float("inf"):
            raise ValueError
    except ValueError:
        raise ScenarioError(f"CORNET_MAX_MEMORY_MB = {raw!r}: expected a positive number of MiB") from None
    return int(mb * 2 ** 20)


def floats_per_step(sc) -> int:
    """Floats kept per step of a run: per agent x, w, u, z (z estimated as n + q + n0, the
    full observer of the unified design), y_s, y_d, yhat, e; and x0, y_d0."""
    n0, p2 = sc.leader.A.shape[0], sc.leader.C.shape[0]
    total = n0 + p2
    for a in sc.agents:
        n, q, m, p1, r = a.n, a.q, a.m, a.Cs.shape[0], a.Ds.shape[0]
        total += n + q + m + (n + q + n0) + p1 + 2 * p2 + r
    return total


BYTES_PER_SWITCH = 200       # per node: an announced assignment, a recorder topology entry


def switch_count(sc, steps: int) -> int:
    """Switches of the signal within `steps` steps (every one is announced ahead)."""
    period = max(1, int(round(sc.switching.period / sc.dt)))
    if not sc.switching.repeat:
        return len(sc.switching.sequence)
    return -(-int(steps) // period) * len(sc.switching.sequence)


def trajectory_bytes(sc, steps: int, stride: int = 1) -> int:
    """Bytes a run of `steps` steps keeps in memory: the float64 trajectories of every
    `stride`-th step, plus the switches announced ahead (BYTES_PER_SWITCH per node)."""
    kept = -(-int(steps) // int(stride))
    return kept * floats_per_step(sc) * 8 + switch_count(sc, steps) * BYTES_PER_SWITCH * (len(sc.agents) + 1)


def _fmt_bytes(b: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if b < 1024 or unit == "PiB":
            return f"{b:.3g} {unit}" if unit != "B" else f"{int(b)} B"
        b /= 1024
    return f"{b:.3g} PiB"


def fitting_stride(sc, steps: int) -> int | None:
    """The smallest N (--record-every N) whose trajectories fit the memory limit, or None."""
    limit = memory_limit_bytes()
    fixed = switch_count(sc, steps) * BYTES_PER_SWITCH * (len(sc.agents) + 1)
    if fixed >= limit:
        return None
    per = floats_per_step(sc) * 8
    n = max(1, -(-(int(steps) * per) // (limit - fixed)))
    while trajectory_bytes(sc, steps, n) > limit:
        n += 1
    return n


def check_memory(sc, steps: int, what: str = "", stride: int = 1, hint: str = "", suggest_stride: bool = False) -> int:
    """Refuse (ScenarioError) when the trajectories of a run of `steps` steps would exceed
    the memory limit; the message says how many steps (seconds) would fit. Returns the
    estimate in bytes."""
    need = trajectory_bytes(sc, steps, stride)
    limit = memory_limit_bytes()
    if need > limit:
        per = floats_per_step(sc) * 8
        per_step = per / stride + switch_count(sc, 10 ** 6) * BYTES_PER_SWITCH * (len(sc.agents) + 1) / 10 ** 6
        fit = int(limit // per_step)
        raise ScenarioError(
            f"{what}{steps:,} steps of {sc.dt:g} s ({steps * sc.dt:.6g} s) keep ~{_fmt_bytes(need)} of "
            f"trajectories ({per} bytes per {'kept ' if stride > 1 else ''}step); the limit is {_fmt_bytes(limit)} "
            f"(CORNET_MAX_MEMORY_MB): at most {fit:,} steps ({fit * sc.dt:.6g} s) fit{hint}"
            + (f" (--record-every {n} fits)" if suggest_stride and (n := fitting_stride(sc, steps)) else ""))
    return need


# the fleet's fixed memory (`fleet_bytes`), measured on generated fleets of Example 1's plant
# types (bench/bench_simulate_scale.py): per agent its spec, continuous and executed design,
# bundle, certificate blocks and sparse step maps; per graph the dense (N+1) x (N+1)
# adjacency and the N x N Laplacian work of Lemma 3's quantities (a Lyapunov solve: ~12
# N x N arrays at its peak, time ~N^3)
FLEET_BYTES_PER_AGENT = 150 * 1024
FLEET_SQUARES_PER_GRAPH = 16
LYAPUNOV_FLOPS_PER_S = 2e9          # N^3 flops of a dense Lyapunov solve on one core (~25 N^3 flops)


def fleet_bytes(n_agents: int, n_graphs: int) -> int:
    """Estimated bytes a fleet of `n_agents` agents and `n_graphs` graphs holds whatever the
    run length (the trajectories are `trajectory_bytes`)."""
    return n_agents * FLEET_BYTES_PER_AGENT + n_graphs * FLEET_SQUARES_PER_GRAPH * 8 * (n_agents + 1) ** 2


def check_fleet(n_agents: int, n_graphs: int) -> int:
    """Refuse (ScenarioError) a fleet whose fixed memory (`fleet_bytes`) exceeds the memory
    limit, with the estimate, the limit and the largest fleet that fits; the estimated time
    of the O(N^3) part of the design is said too. Returns the estimate in bytes."""
    need = fleet_bytes(n_agents, n_graphs)
    limit = memory_limit_bytes()
    if need > limit:
        fit = n_agents
        while fit > 1 and fleet_bytes(fit, n_graphs) > limit:
            fit = int(fit * 0.9)
        secs = n_graphs * 25 * float(n_agents) ** 3 / LYAPUNOV_FLOPS_PER_S
        raise ScenarioError(
            f"{n_agents:,} agents with {n_graphs} graph(s) need ~{_fmt_bytes(need)} before any run "
            f"({_fmt_bytes(FLEET_BYTES_PER_AGENT)} per agent, {FLEET_SQUARES_PER_GRAPH} dense {n_agents + 1}x"
            f"{n_agents + 1} arrays per graph; the design's Lemma 3 quantities ~{secs:.3g} s); the limit is "
            f"{_fmt_bytes(limit)} (CORNET_MAX_MEMORY_MB): at most ~{fit:,} agents fit")
    return need


def run_steps(duration: float, dt: float, where: str = "[time]") -> int:
    """The number of steps of a run, round(duration / dt), checked: at least one step, at most
    MAX_STEPS (no float overflow on the way)."""
    ratio = duration / dt
    if not ratio < MAX_STEPS + 0.5:
        raise ScenarioError(f"{where} duration = {duration:g} s at dt = {dt:g} s is {ratio:.3g} steps; "
                            f"the limit is {MAX_STEPS:.0e} steps: at most {MAX_STEPS * dt:.3g} s fit at this dt")
    steps = int(round(ratio))
    if steps < 1:
        raise ScenarioError(f"{where} duration = {duration:g} s is shorter than one step (dt = {dt:g} s): "
                            f"a run needs at least one step")
    return steps


def check_dim(value: int, name: str, where: str, limit: int = MAX_DIM) -> None:
    if value > limit:
        raise ScenarioError(f"{where}: {name} is {value}; cornet's limit is {limit} (docs/scenario.md, Limits)")


def network_dim(sc) -> int:
    """States of the closed loop the certificate builds (shared/certificate.py `_layout`):
    per agent the plant n and the observer (estimated n + q + n0), and 2 p2 of history
    with one step of delay."""
    n0, p2 = sc.leader.A.shape[0], sc.leader.C.shape[0]
    return sum(2 * a.n + a.q + n0 + (2 * p2 if sc.delay else 0) for a in sc.agents)


def check_certificate_size(sc, what: str = "") -> int:
    """Refuse a certificate whose dense matrices would not fit (memory O(D^2), time O(D^3))."""
    D = network_dim(sc)
    if D > MAX_NETWORK_DIM:
        raise ScenarioError(f"{what}the closed loop of {len(sc.agents)} agents has ~{D} states; the certificate "
                            f"works with dense {D}x{D} matrices (~{_fmt_bytes(8 * D * D)} each, time ~D^3) and "
                            f"cornet's limit is {MAX_NETWORK_DIM} states: certify a smaller fleet")
    return D
