"""Scenario files: TOML read with the standard library, checked once at the boundary.

Every key is documented in docs/scenario.md. Loading checks shapes, types and
references (graph names, agent ids); whether the stated problem is *solvable* is the
design layer's business (`shared.design`). Both raise `ScenarioError` with a message
that names the agent, the matrix and what was found.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError
from .limits import (MAX_DIM, MAX_GRAPHS, MAX_NAME_CHARS, MAX_PERIOD_STEPS, MAX_SCENARIO_NUMBERS, MAX_SEQUENCE, check_dim,
                     check_fleet,
                     run_steps)
from .plant_options import PlantOptions, parse_plant, resolve_adapter
from .reader import describe, finite_number, is_finite_number, read_toml, typed
from .tables import refuse_unknown_keys

MAX_AGENT_ID = 2 ** 31 - 1

DESIGNS = ("auto", "unified", "case1", "case2")
DISCRETIZATIONS = ("exact", "emulate")


@dataclass(frozen=True)
class LeaderSpec:
    """Group exosystem nu_0: x0' = A x0, y_d0 = C x0; D is D_0 of e_i."""
    A: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x_init: np.ndarray


@dataclass(frozen=True)
class AgentSpec:
    """Agent i: plant (A, B), outputs y_s = Cs x + Cw w, y_d = Cd x, error e = Ds x + Dw w + D0 x0,
    and an optional individual exosystem w' = S w (q = 0 when absent)."""
    id: int
    A: np.ndarray
    B: np.ndarray
    Cs: np.ndarray
    Cd: np.ndarray
    Ds: np.ndarray
    S: np.ndarray
    Cw: np.ndarray
    Dw: np.ndarray
    w_init: np.ndarray
    x_init: np.ndarray
    F: np.ndarray | None = None
    Ka: np.ndarray | None = None
    Ks: np.ndarray | None = None
    plant: PlantOptions = PlantOptions()     # [plant] merged with [agent.plant] (shared/plant_options.py)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def q(self) -> int:
        return self.S.shape[0]


@dataclass(frozen=True)
class GraphSpec:
    """A leader-follower graph. `adjacency[i, j]` (0 = leader, then agents in file order)
    is a_ij > 0 when node i hears node j."""
    name: str
    adjacency: np.ndarray


KINDS = ("periodic", "random", "markov", "trace", "live")


@dataclass(frozen=True)
class Switching:
    """The switching signal sigma, one of five kinds (docs/scenario.md):

    - ``periodic``: `sequence` of (graph name, duration) repeated (or played once, `repeat`);
    - ``random``: each interval a graph drawn from `graphs` (probabilities `weights`) with a
      dwell drawn uniformly on the dt grid from `dwell` = (min, max) seconds, generator `seed`;
    - ``markov``: the graph follows the row-stochastic `P` over `graphs` from `initial`,
      dwell as for random;
    - ``trace``: the recorded signal `trace` = ((start time, graph), ...), read from `file`;
    - ``live``: `initial` until an operator switches, never sooner than `dwell_min` after
      the previous switch.
    """
    sequence: tuple[tuple[str, float], ...] = ()
    repeat: bool = True          # False: play the sequence once, then keep its last graph
    kind: str = "periodic"
    graphs: tuple[str, ...] = ()
    dwell: tuple[float, float] = (0.0, 0.0)
    weights: tuple[float, ...] = ()
    P: tuple[tuple[float, ...], ...] = ()
    initial: str = ""
    seed: int = 0
    trace: tuple[tuple[float, str], ...] = ()
    file: str = ""
    dwell_min: float = 0.0

    @property
    def periodic(self) -> bool:
        return self.kind == "periodic" and self.repeat

    @property
    def period(self) -> float:
        """Length of one period of a periodic sequence (0 for the other kinds)."""
        return float(sum(d for _, d in self.sequence))


@dataclass(frozen=True)
class Scenario:
    name: str
    design: str
    eps: float | None            # None: chosen by the design (absent or "auto" in [observer])
    theta: float | None
    dt: float
    duration: float
    discretization: str
    delay: int
    leader: LeaderSpec
    agents: tuple[AgentSpec, ...]
    graphs: dict[str, GraphSpec]
    switching: Switching
    faults: tuple[dict, ...] = ()
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def agent_ids(self) -> list[int]:
        return [a.id for a in self.agents]

    @property
    def node_index(self) -> dict[int, int]:
        """Node id -> its row / column of every adjacency matrix (`node_index`)."""
        return node_index(self.agent_ids)

    @property
    def p1(self) -> int:
        return self.agents[0].Cs.shape[0]

    @property
    def steps(self) -> int:
        """Steps of a run, round(duration / dt): at least one (checked when loaded)."""
        return run_steps(self.duration, self.dt)

    @property
    def p2(self) -> int:
        return self.leader.C.shape[0]

    def with_overrides(self, **kw) -> "Scenario":
        """A copy with some top-level values replaced (dt, duration, eps, delay, ...),
        re-checked like the file itself."""
        new = replace(self, **kw)
        _check_time(new)
        _check_observer(new.eps, new.theta)
        return new


# --------------------------------------------------------------------------- parsing
def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file. Raises ScenarioError naming what is wrong."""
    p = Path(path)
    doc = read_toml(p, "scenario file",      # size, UTF-8 and TOML syntax (with the line), shared/reader.py
                    max_numbers=MAX_SCENARIO_NUMBERS)
    try:
        return parse_scenario(doc, source=str(p))
    except ScenarioError as exc:             # every message names the file it is about
        msg = str(exc)
        raise type(exc)(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


def parse_scenario(doc: dict[str, Any], source: str = "<scenario>") -> Scenario:
    known = {"name", "design", "observer", "time", "leader", "agent", "graph", "switching", "fault", "plant"}
    refuse_unknown_keys(doc, known, f"{source}: top level")
    name = _get(doc, "name", str, "the scenario")
    if len(name) > MAX_NAME_CHARS:
        raise ScenarioError(f"{source}: name is {len(name)} characters long; at most {MAX_NAME_CHARS}")
    if not name.isprintable():      # it is printed in summaries and logs: no control characters
        bad = next(c for c in name if not c.isprintable())
        raise ScenarioError(f"{source}: name {name[:40]!r} holds the unprintable character {bad!r} "
                            f"at position {name.index(bad)}")
    design = doc.get("design", "auto")
    if not isinstance(design, str) or design not in DESIGNS:
        raise ScenarioError(f"design = {describe(design)} is not one of {list(DESIGNS)}")

    obs = _table(doc, "observer") if "observer" in doc else {}
    refuse_unknown_keys(obs, {"eps", "theta"}, "[observer]")
    eps = _number_or_auto(obs, "eps", "[observer]")
    theta = _number_or_auto(obs, "theta", "[observer]")
    _check_observer(eps, theta)

    tim = _table(doc, "time")
    refuse_unknown_keys(tim, {"dt", "duration", "discretization", "delay"}, "[time]")
    dt = _number(tim, "dt", "[time]")
    duration = _number(tim, "duration", "[time]")
    discretization = tim.get("discretization", "exact")
    if not isinstance(discretization, str) or discretization not in DISCRETIZATIONS:
        raise ScenarioError(f"[time] discretization = {describe(discretization)} is not one of {list(DISCRETIZATIONS)}")
    delay = tim.get("delay", 0)
    if not isinstance(delay, int) or isinstance(delay, bool) or delay not in (0, 1):
        raise ScenarioError(f"[time] delay = {describe(delay)}: must be 0 (same-step exchange) or 1 (one step of message delay)")

    leader = _parse_leader(_table(doc, "leader"))
    agent_docs = doc.get("agent")
    if not isinstance(agent_docs, list) or not agent_docs:
        raise ScenarioError("missing [[agent]] tables: a scenario needs at least one agent")
    graph_docs = doc.get("graph")
    check_fleet(len(agent_docs), len(graph_docs) if isinstance(graph_docs, list) else 1)
    fleet_plant = parse_plant(doc.get("plant", {}), "[plant]")
    agents = tuple(_parse_agent(a, k, leader, fleet_plant, source) for k, a in enumerate(agent_docs))
    ids = [a.id for a in agents]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ScenarioError(f"agent id(s) {dup} appear more than once")
    p1 = {a.id: a.Cs.shape[0] for a in agents}
    if len(set(p1.values())) > 1:
        raise ScenarioError(f"all agents must have the same number of rows in Cs (p1); found {p1}")

    graph_docs = doc.get("graph")
    if not isinstance(graph_docs, list) or not graph_docs:
        raise ScenarioError("missing [[graph]] tables: a scenario needs at least one graph")
    if len(graph_docs) > MAX_GRAPHS:
        raise ScenarioError(f"{len(graph_docs)} [[graph]] tables; cornet's limit is {MAX_GRAPHS}")
    graphs: dict[str, GraphSpec] = {}
    for k, g in enumerate(graph_docs):
        spec = _parse_graph(g, k, ids)
        if spec.name in graphs:
            raise ScenarioError(f"graph name {spec.name!r} appears more than once")
        graphs[spec.name] = spec

    switching = _parse_switching(_table(doc, "switching"), graphs, source)
    faults = tuple(typed(doc, "fault", list, f"{source}: [[fault]]", default=[]))
    sc = Scenario(name=name, design=design, eps=eps, theta=theta, dt=dt, duration=duration,
                  discretization=discretization, delay=delay, leader=leader, agents=agents,
                  graphs=graphs, switching=switching, faults=faults, source=source, raw=doc)
    _check_time(sc)
    return sc


def _check_observer(eps: float | None, theta: float | None) -> None:
    if eps is not None and not (0.0 < eps <= 1.0):
        raise ScenarioError(f"[observer] eps = {eps:g} is outside (0, 1]")
    if theta is not None and not theta > 0.0:
        raise ScenarioError(f"[observer] theta = {theta:g} must be positive")


def _number_or_auto(doc: dict, key: str, where: str) -> float | None:
    """A number, or None when the key is absent or "auto" (the design chooses it)."""
    if key not in doc or doc[key] == "auto":
        return None
    v = doc[key]
    if not is_finite_number(v):       # also an integer too large for a float (shared/reader.py)
        raise ScenarioError(f'{where}: {key} = {describe(v)} must be a finite number or "auto"')
    return float(v)


def _check_time(sc: Scenario) -> None:
    if not is_finite_number(sc.dt) or not sc.dt > 0:
        raise ScenarioError(f"[time] dt = {describe(sc.dt)} must be a positive finite number")
    if not is_finite_number(sc.duration) or not sc.duration > 0:
        raise ScenarioError(f"[time] duration = {describe(sc.duration)} must be a positive finite number")
    run_steps(sc.duration, sc.dt)        # at least one step, no overflow
    period_steps = sc.switching.period / sc.dt
    if not period_steps <= MAX_PERIOD_STEPS:
        raise ScenarioError(f"[switching] one period of {sc.switching.period:g} s is {period_steps:.3g} steps of "
                            f"dt = {sc.dt:g} s; the limit is {MAX_PERIOD_STEPS:,} steps per period")
    _check_switching_grid(sc.switching, sc.dt)


def _check_switching_grid(sw: Switching, dt: float) -> None:
    """Every duration, dwell bound and trace time of the switching signal on the dt grid."""
    def on_grid(x: float, what: str, tail: str = "", zero_ok: bool = False) -> None:
        steps = x / dt
        if zero_ok and x == 0:
            return
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            raise ScenarioError(f"dt = {dt:g} s does not divide the {what} {x:g} s{tail} ({steps:.6g} steps); "
                                f"choose a dt that divides every duration")
    for gname, d in sw.sequence:
        on_grid(d, "switching duration", f" of graph {gname!r}")
    if sw.kind in ("random", "markov"):
        on_grid(sw.dwell[0], "[switching] dwell minimum")
        on_grid(sw.dwell[1], "[switching] dwell maximum")
    if sw.kind == "live":
        on_grid(sw.dwell_min, "[switching] dwell_min", zero_ok=True)     # 0 (the default): no dwell time
    if sw.kind == "trace":
        from .trace import check_on_grid
        check_on_grid(sw.trace, dt, f"[switching] trace {sw.file}")


def _get(doc: dict, key: str, typ, where: str):
    if key not in doc:
        raise ScenarioError(f"{where}: missing key {key!r}")
    return typed(doc, key, typ, where)


def _table(doc: dict, key: str) -> dict:
    if key not in doc:
        raise ScenarioError(f"missing table [{key}]")
    if not isinstance(doc[key], dict):
        raise ScenarioError(f"[{key}] must be a table; found {describe(doc[key])}")
    return doc[key]


def _number(doc: dict, key: str, where: str) -> float:
    return finite_number(doc, key, where)


def _matrix(doc: dict, key: str, where: str, rows: int | None = None, cols: int | None = None,
            required: bool = True, limit: int = MAX_DIM) -> np.ndarray | None:
    if key not in doc:
        if required:
            raise ScenarioError(f"{where}: missing matrix {key}")
        return None
    v = doc[key]
    if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
        raise ScenarioError(f"{where}: {key} must be a non-empty list of rows, e.g. [[1, 0], [0, 1]]; got {describe(v)}")
    check_dim(len(v), f"the number of rows of {key}", where, limit)
    widths = {len(r) for r in v}
    check_dim(max(widths), f"the number of columns of {key}", where, limit)
    if len(widths) != 1 or 0 in widths:
        raise ScenarioError(f"{where}: rows of {key} have different or zero lengths {sorted(widths)}")
    for r_i, r in enumerate(v):
        for c_i, x in enumerate(r):
            if not is_finite_number(x):
                raise ScenarioError(f"{where}: {key}[{r_i}][{c_i}] = {describe(x)} is not a finite number")
    M = np.array(v, dtype=float)
    if rows is not None and M.shape[0] != rows:
        raise ScenarioError(f"{where}: {key} has {M.shape[0]} rows, expected {rows} (it is {M.shape[0]}x{M.shape[1]})")
    if cols is not None and M.shape[1] != cols:
        raise ScenarioError(f"{where}: {key} has {M.shape[1]} columns, expected {cols} (it is {M.shape[0]}x{M.shape[1]})")
    return M


def _vector(doc: dict, key: str, where: str, length: int, default: float | None = None) -> np.ndarray:
    if key not in doc:
        if default is None:
            raise ScenarioError(f"{where}: missing vector {key}")
        return np.full(length, default, dtype=float)
    v = doc[key]
    if not isinstance(v, list):
        raise ScenarioError(f"{where}: {key} must be a list of {length} numbers; got {describe(v)}")
    if len(v) != length:
        raise ScenarioError(f"{where}: {key} has {len(v)} entries, expected {length}")
    for c_i, x in enumerate(v):
        if not is_finite_number(x):
            raise ScenarioError(f"{where}: {key}[{c_i}] = {describe(x)} is not a finite number")
    return np.array(v, dtype=float)


def _square(M: np.ndarray, name: str, where: str) -> int:
    if M.shape[0] != M.shape[1]:
        raise ScenarioError(f"{where}: {name} must be square; it is {M.shape[0]}x{M.shape[1]}")
    return M.shape[0]


def _parse_leader(doc: dict) -> LeaderSpec:
    w = "[leader]"
    refuse_unknown_keys(doc, {"A", "C", "D", "x_init"}, w)
    A = _matrix(doc, "A", w)
    n0 = _square(A, "A", w)
    C = _matrix(doc, "C", w, cols=n0)
    D = _matrix(doc, "D", w, cols=n0)
    x = _vector(doc, "x_init", w, n0)
    return LeaderSpec(A=A, C=C, D=D, x_init=x)


def _parse_agent(doc: dict, k: int, leader: LeaderSpec, fleet_plant: PlantOptions = PlantOptions(),
                 source: str = "") -> AgentSpec:
    if not isinstance(doc, dict):
        raise ScenarioError(f"[[agent]] number {k + 1} must be a table")
    if "id" not in doc:
        raise ScenarioError(f"[[agent]] number {k + 1}: missing key 'id'")
    aid = doc["id"]
    if isinstance(aid, bool) or not isinstance(aid, int) or not 1 <= aid <= MAX_AGENT_ID:
        raise ScenarioError(f"[[agent]] number {k + 1}: id = {describe(aid)} must be an integer from 1 to "
                            f"{MAX_AGENT_ID} (0 is the leader)")
    w = f"agent {aid}"
    A = _matrix(doc, "A", w)
    n = _square(A, "A", w)
    B = _matrix(doc, "B", w, rows=n)
    Cs = _matrix(doc, "Cs", w, cols=n)
    p2, n0 = leader.C.shape
    Cd = _matrix(doc, "Cd", w, rows=p2, cols=n)
    r = leader.D.shape[0]
    Ds = _matrix(doc, "Ds", w, rows=r, cols=n)
    exo_keys = [kk for kk in ("S", "Cw", "Dw", "w_init") if kk in doc]
    if exo_keys and len(exo_keys) != 4:
        missing = [kk for kk in ("S", "Cw", "Dw", "w_init") if kk not in doc]
        raise ScenarioError(f"{w}: the individual exosystem needs S, Cw, Dw and w_init together; missing {missing}")
    if exo_keys:
        S = _matrix(doc, "S", w)
        q = _square(S, "S", w)
        Cw = _matrix(doc, "Cw", w, rows=Cs.shape[0], cols=q)
        Dw = _matrix(doc, "Dw", w, rows=r, cols=q)
        w0 = _vector(doc, "w_init", w, q)
    else:
        S = np.zeros((0, 0)); Cw = np.zeros((Cs.shape[0], 0)); Dw = np.zeros((r, 0)); w0 = np.zeros(0)
    x0 = _vector(doc, "x_init", w, n, default=0.0)
    m = B.shape[1]
    F = _matrix(doc, "F", w, rows=m, cols=n, required=False)
    Ka = _matrix(doc, "Ka", w, rows=n + S.shape[0], cols=Cs.shape[0], required=False)
    Ks = _matrix(doc, "Ks", w, rows=S.shape[0], cols=Cs.shape[0], required=False) if S.shape[0] else None
    refuse_unknown_keys(doc, {"id", "A", "B", "Cs", "Cd", "Ds", "S", "Cw", "Dw", "w_init", "x_init", "F", "Ka", "Ks",
                              "plant"}, w)
    plant = parse_plant(doc.get("plant", {}), f"{w}: [agent.plant]", fleet_plant, m=m)
    plant = resolve_adapter(plant, source, f"{w}: [agent.plant]")
    return AgentSpec(id=aid, A=A, B=B, Cs=Cs, Cd=Cd, Ds=Ds, S=S, Cw=Cw, Dw=Dw, w_init=w0, x_init=x0,
                     F=F, Ka=Ka, Ks=Ks, plant=plant)


def node_index(ids: list[int]) -> dict[int, int]:
    """Node id -> row / column of an adjacency matrix: the leader (id 0) is 0, the agents
    follow in scenario order (1..N). The one definition of the node order."""
    return {0: 0, **{aid: j + 1 for j, aid in enumerate(ids)}}


def _parse_graph(doc: dict, k: int, ids: list[int]) -> GraphSpec:
    if not isinstance(doc, dict) or "name" not in doc or not isinstance(doc["name"], str):
        raise ScenarioError(f"[[graph]] number {k + 1}: missing string key 'name'")
    name = doc["name"]
    w = f"graph {name!r}"
    refuse_unknown_keys(doc, {"name", "edges", "adjacency"}, f"[[graph]] {name!r}", "",
                        " (edge weights go in the edges, [parent, child, weight], or in adjacency)")
    N = len(ids) + 1
    index = node_index(ids)
    has_e, has_a = "edges" in doc, "adjacency" in doc
    if has_e == has_a:
        raise ScenarioError(f"{w}: give exactly one of 'edges' or 'adjacency'")
    if has_a:
        Adj = _matrix(doc, "adjacency", w, rows=N, cols=N, limit=N)
        if np.any(Adj < 0):
            raise ScenarioError(f"{w}: adjacency has negative entries")
        if np.any(np.diag(Adj) != 0):
            raise ScenarioError(f"{w}: adjacency must have a zero diagonal (a_ii = 0)")
        if np.any(Adj[0] != 0):
            raise ScenarioError(f"{w}: the leader (row 0 of adjacency) has no parent; row 0 must be zero")
    else:
        edges = doc["edges"]
        if not isinstance(edges, list):
            raise ScenarioError(f"{w}: edges must be a list of [parent, child] or [parent, child, weight]")
        if len(edges) > N * N:
            raise ScenarioError(f"{w}: {len(edges)} edges, more than the {N * N} pairs of its {N} nodes")
        Adj = np.zeros((N, N))
        for e in edges:
            if (not isinstance(e, list) or len(e) not in (2, 3)
                    or not all(isinstance(v, int) and not isinstance(v, bool) for v in e[:2])):
                raise ScenarioError(f"{w}: edge {e!r} must be [parent, child] or [parent, child, weight] with integer ids")
            parent, child = e[0], e[1]
            weight = e[2] if len(e) == 3 else 1.0
            if not is_finite_number(weight) or not weight > 0:
                raise ScenarioError(f"{w}: edge {e!r} has weight {describe(weight)}; weights must be positive finite numbers")
            for v in (parent, child):
                if v not in index:
                    raise ScenarioError(f"{w}: edge {e!r} names node {v}, which is neither the leader 0 nor an agent id {ids}")
            if child == 0:
                raise ScenarioError(f"{w}: edge {e!r} points into the leader; the leader has no parent")
            if parent == child:
                raise ScenarioError(f"{w}: edge {e!r} is a self-loop")
            Adj[index[child], index[parent]] = float(weight)
    return GraphSpec(name=name, adjacency=Adj)


def _parse_switching(doc: dict, graphs: dict[str, GraphSpec], source: str = "<scenario>") -> Switching:
    w = "[switching]"
    kind = doc.get("kind", "periodic")
    if kind not in KINDS:
        raise ScenarioError(f"{w}: kind = {kind!r} is not one of {list(KINDS)}")
    allowed = {"periodic": {"sequence", "period", "repeat"},
               "random": {"graphs", "dwell", "weights", "seed"},
               "markov": {"graphs", "P", "dwell", "initial", "seed"},
               "trace": {"file"},
               "live": {"initial", "dwell_min"}}[kind]
    refuse_unknown_keys(doc, allowed | {"kind"}, w, f" for kind = {kind!r}")
    if kind == "periodic":
        return _parse_periodic(doc, graphs)
    if kind == "trace":
        from .trace import read_trace
        f = doc.get("file")
        if not isinstance(f, str) or not f:
            raise ScenarioError(f"{w}: kind = \"trace\" needs file = \"PATH.csv\" (rows time,graph)")
        path = Path(f)
        if not path.is_absolute() and source not in ("", "<scenario>"):
            path = Path(source).parent / path
        return Switching(kind="trace", trace=read_trace(path, graphs), file=str(path))
    if kind == "live":
        initial = _graph_name(doc, "initial", graphs, w)
        dmin = _number(doc, "dwell_min", w) if "dwell_min" in doc else 0.0
        if dmin < 0:
            raise ScenarioError(f"{w}: dwell_min = {dmin:g} must be >= 0")
        return Switching(kind="live", initial=initial, dwell_min=dmin)
    names = doc.get("graphs")
    if not isinstance(names, list) or not names or not all(isinstance(g, str) for g in names):
        raise ScenarioError(f"{w}: kind = {kind!r} needs graphs = [\"name\", ...]; got {names!r}")
    for g in names:
        if g not in graphs:
            raise ScenarioError(f"{w}: graphs names unknown graph {g!r}; graphs are {sorted(graphs)}")
    if len(set(names)) != len(names):
        raise ScenarioError(f"{w}: graphs = {names} names a graph more than once")
    dwell = _dwell(doc.get("dwell"), w)
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{w}: seed = {seed!r} must be a non-negative integer")
    if kind == "random":
        if "weights" in doc:
            wts = _vector(doc, "weights", w, len(names))
            if np.any(wts < 0) or not wts.sum() > 0:
                raise ScenarioError(f"{w}: weights = {wts.tolist()} must be >= 0 and not all zero")
            wts = wts / wts.sum()
        else:
            wts = np.full(len(names), 1.0 / len(names))
        return Switching(kind="random", graphs=tuple(names), dwell=dwell, weights=tuple(float(x) for x in wts),
                         seed=seed)
    P = _matrix(doc, "P", w, rows=len(names), cols=len(names))
    if np.any(P < 0):
        bad = np.argwhere(P < 0)[0]
        raise ScenarioError(f"{w}: P[{bad[0]}][{bad[1]}] = {P[tuple(bad)]:g} is negative; P must be row-stochastic")
    sums = P.sum(axis=1)
    for r, sr in enumerate(sums):
        if abs(sr - 1.0) > 1e-9:
            raise ScenarioError(f"{w}: row {r} of P (graph {names[r]!r}) sums to {sr:.12g}, not 1; "
                                f"P must be row-stochastic (rows: the current graph, columns: the next)")
    initial = _graph_name(doc, "initial", graphs, w) if "initial" in doc else names[0]
    if initial not in names:
        raise ScenarioError(f"{w}: initial = {initial!r} is not one of graphs = {names}")
    return Switching(kind="markov", graphs=tuple(names), dwell=dwell, P=tuple(tuple(float(x) for x in r) for r in P),
                     initial=initial, seed=seed)


def _graph_name(doc: dict, key: str, graphs: dict, where: str) -> str:
    g = doc.get(key)
    if not isinstance(g, str):
        raise ScenarioError(f"{where}: missing or non-string {key} = {g!r}; it names a graph")
    if g not in graphs:
        raise ScenarioError(f"{where}: {key} = {g!r} is an unknown graph; graphs are {sorted(graphs)}")
    return g


def _dwell(v, where: str) -> tuple[float, float]:
    """dwell = seconds or [min, max] seconds."""
    if v is None:
        raise ScenarioError(f"{where}: missing dwell = [min, max] (seconds)")
    vals = v if isinstance(v, list) else [v, v]
    if len(vals) != 2 or not all(is_finite_number(x) for x in vals):
        raise ScenarioError(f"{where}: dwell = {describe(v)} must be a number of seconds or [min, max]")
    lo, hi = float(vals[0]), float(vals[1])
    if not lo > 0:
        raise ScenarioError(f"{where}: dwell minimum {lo:g} s must be positive")
    if lo > hi:
        raise ScenarioError(f"{where}: dwell = [{lo:g}, {hi:g}]: the minimum exceeds the maximum")
    return (lo, hi)


def _parse_periodic(doc: dict, graphs: dict[str, GraphSpec]) -> Switching:
    w = "[switching]"
    seq = doc.get("sequence")
    if not isinstance(seq, list) or not seq:
        raise ScenarioError(f"{w}: missing sequence = [[graph, duration], ...]")
    if len(seq) > MAX_SEQUENCE:
        raise ScenarioError(f"{w}: sequence has {len(seq)} entries; cornet's limit is {MAX_SEQUENCE}")
    out = []
    for item in seq:
        if (not isinstance(item, list) or len(item) != 2 or not isinstance(item[0], str)
                or isinstance(item[1], bool) or not isinstance(item[1], (int, float))):
            raise ScenarioError(f"{w}: sequence entry {describe(item)} must be [graph name, duration]")
        gname, d = item
        if gname not in graphs:
            raise ScenarioError(f"{w}: sequence names unknown graph {gname!r}; graphs are {sorted(graphs)}")
        if not (is_finite_number(d) and d > 0):
            raise ScenarioError(f"{w}: duration {d!r} of graph {gname!r} must be positive")
        out.append((gname, float(d)))
    repeat = doc.get("repeat", True)
    if not isinstance(repeat, bool):
        raise ScenarioError(f"{w}: repeat = {repeat!r} must be true or false")
    sw = Switching(sequence=tuple(out), repeat=repeat)
    if "period" in doc:
        period = doc["period"]
        if not is_finite_number(period):
            raise ScenarioError(f"{w}: period = {describe(period)} must be a finite number")
        if abs(period - sw.period) > 1e-9 * max(1.0, sw.period):
            raise ScenarioError(f"{w}: period = {period:g} but the durations of sequence add up to {sw.period:g}")
    return sw
