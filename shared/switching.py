"""The switching signal sigma on the step grid, and each agent's in-neighbours under it.

Step k covers [k dt, (k+1) dt); the graph of step k is the graph active at t = k dt
(the paper's sigma is right-continuous). Neighbour lists are ordered by node id with the
leader (0) first: every consumer sums neighbour terms in this order, which is what makes
the distributed run equal the simulation bit for bit.

Every kind of `[switching]` (shared.scenario.Switching) becomes one list of segments
(graph, first step, steps):

- periodic: one period of segments, repeated (or played once and the last graph kept);
- random / markov: segments drawn on demand from numpy's PCG64 seeded with `seed`, in one
  fixed order of draws (graph, then dwell, per interval), so the signal is a pure function
  of the scenario: `cornet simulate`, `cornet run` and `cornet certify` see the same one;
- trace: the recorded segments, the last graph kept after the end;
- live: the initial graph until `add_switch` (the coordinator) says otherwise.

The live protocol rules (`live_switch_step`) are pure functions with their own tests.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError
from .keys import node_ids
from .scenario import Scenario, Switching

FOREVER = 1 << 62           # "steps" of a last segment that never ends


@dataclass(frozen=True)
class Segment:
    graph: str
    start: int      # first step (within one period for a periodic signal)
    steps: int


def dwell_steps(dwell: tuple[float, float], dt: float) -> tuple[int, int]:
    """[min, max] seconds as whole steps (the scenario checked they are on the grid)."""
    return int(round(dwell[0] / dt)), int(round(dwell[1] / dt))


def draw_segments(sw: Switching, dt: float):
    """Endless (graph, steps) intervals of a random or markov signal, deterministic given
    sw.seed. Per interval the draws are: the graph (random; markov draws the *next* graph
    after the dwell), then the dwell, uniform over the whole steps in [min, max]."""
    rng = np.random.Generator(np.random.PCG64(sw.seed))
    kmin, kmax = dwell_steps(sw.dwell, dt)
    names = sw.graphs
    if sw.kind == "random":
        p = np.asarray(sw.weights, dtype=float)
        while True:
            g = names[int(rng.choice(len(names), p=p))]
            yield g, int(rng.integers(kmin, kmax + 1))
    else:
        P = np.asarray(sw.P, dtype=float)
        cur = names.index(sw.initial)
        while True:
            yield names[cur], int(rng.integers(kmin, kmax + 1))
            cur = int(rng.choice(len(names), p=P[cur]))


def live_switch_step(requested: int, last_switch: int, dwell_min_steps: int) -> int:
    """The step at which a live switch asked for at step `requested` takes effect: never
    sooner than dwell_min after the previous switch (a command that comes early is deferred
    to the dwell time, not dropped)."""
    return max(int(requested), int(last_switch) + int(dwell_min_steps))


def check_live_graph(graph: str, graphs) -> str | None:
    """None when a live switch may name `graph`, else the refusal message."""
    if graph in graphs:
        return None
    return f"unknown graph {graph!r}; graphs are {sorted(graphs)}"


MAX_COMMAND_BYTES = 1024


class CommandRefused(ValueError):
    """A live switch command that is refused; `cid` is its id where it could be read (the
    coordinator answers the sender with the reason), else None."""

    def __init__(self, message: str, cid=None):
        super().__init__(message)
        self.cid = cid


MAX_GRAPH_NAME = 200


def check_graph_name(graph: str) -> str | None:
    """Why `graph` cannot name a graph in a switch command (None if it can): the rule both
    `cornet switch` (before sending) and the coordinator (on receiving) apply."""
    if not graph:
        return "the graph name is empty"
    if len(graph) > MAX_GRAPH_NAME:
        return f"the graph name has {len(graph)} characters (at most {MAX_GRAPH_NAME})"
    if any(c.isspace() for c in graph) or not graph.isprintable():
        return f"the graph name {graph[:40]!r} holds white space or unprintable characters"
    return None


def _command_id(doc: dict):
    """The id of a JSON switch command, if it is one a decision can carry back (a string of
    at most 128 characters or an integer of at most 18 digits); else CommandRefused."""
    cid = doc.get("id")
    if cid is None or (isinstance(cid, str) and len(cid) <= 128) or \
            (isinstance(cid, int) and not isinstance(cid, bool) and abs(cid) < 10 ** 18):
        return cid
    raise CommandRefused('switch command "id" must be a string of at most 128 characters or an integer')


def parse_switch_command(data: bytes) -> tuple[str, object]:
    """(graph, id) of a live switch command: the graph name as UTF-8 text, or a JSON object
    {"graph": NAME, "id": ANY}. Raises CommandRefused naming what is wrong (the caller
    counts it, and answers it when the id could be read)."""
    import json
    if len(data) > MAX_COMMAND_BYTES:
        raise CommandRefused(f"switch command of {len(data)} bytes (at most {MAX_COMMAND_BYTES})")
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise CommandRefused("switch command is not UTF-8 text") from None
    cid = None
    if text.startswith("{"):
        try:
            doc = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise CommandRefused(f"switch command is not valid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise CommandRefused('switch command JSON needs "graph": NAME')
        cid = _command_id(doc)
        if not isinstance(doc.get("graph"), str):
            raise CommandRefused(f'switch command JSON needs "graph": NAME, got {str(doc.get("graph"))[:40]!r}', cid)
        graph = doc["graph"].strip()
    else:
        graph = text
    why = check_graph_name(graph)
    if why is not None:
        raise CommandRefused(f"switch command names no graph: {why}", cid)
    return graph, cid


def decide_live_switch(graph: str, graphs, asked_at: int, earliest: int, last_switch: int, dwell_min_steps: int,
                       total_steps: int) -> dict:
    """What the coordinator does with a live switch command (a pure rule): refuse an
    unknown graph or one past the end of the run; else switch at
    live_switch_step(earliest, last_switch, dwell_min_steps), `earliest` being the first step
    that can still be announced ahead (so the readiness barrier holds)."""
    msg = check_live_graph(graph, graphs)
    if msg:
        return {"graph": graph, "accepted": False, "step": None, "deferred": False, "asked_at": asked_at,
                "message": f"refused: {msg}"}
    s = live_switch_step(earliest, last_switch, dwell_min_steps)
    if s >= total_steps:
        return {"graph": graph, "accepted": False, "step": None, "deferred": False, "asked_at": asked_at,
                "message": f"refused: the dwell time or announcement puts it at step {s}, after the run's "
                           f"last step {total_steps - 1}"}
    deferred = s > earliest
    return {"graph": graph, "accepted": True, "step": s, "deferred": deferred, "asked_at": asked_at,
            "message": (f"switch to {graph!r} at step {s}" +
                        (f", deferred to the dwell time ({dwell_min_steps} steps after the switch at step "
                         f"{last_switch})" if deferred else ""))}


class SwitchSchedule:
    def __init__(self, sc: Scenario):
        sw = sc.switching
        self.dt = sc.dt
        self.kind = sw.kind
        self.switching = sw
        self.ids = sc.agent_ids
        self.index = sc.node_index
        self.graphs = sc.graphs
        self.repeat = sw.periodic
        self._draw = None
        segs: list[Segment] = []
        if sw.kind == "periodic":
            start = 0
            for name, d in sw.sequence:
                n = int(round(d / sc.dt))
                segs.append(Segment(name, start, n))
                start += n
            self.period_steps = start
            self._seg_of = np.repeat(np.arange(len(segs)), [s.steps for s in segs])
        elif sw.kind == "trace":
            starts = [int(round(t / sc.dt)) for t, _ in sw.trace]
            ends = starts[1:] + [FOREVER]
            segs = [Segment(g, a, b - a) for (_, g), a, b in zip(sw.trace, starts, ends)]
            self.period_steps = 0
        elif sw.kind == "live":
            segs = [Segment(sw.initial, 0, FOREVER)]
            self.period_steps = 0
            self.dwell_min_steps = int(round(sw.dwell_min / sc.dt))
        else:
            self._draw = draw_segments(sw, sc.dt)
            self.period_steps = 0
        self._segs = segs
        self._starts = [s.start for s in segs]
        self._end = (segs[-1].start + segs[-1].steps) if segs else 0
        # in-neighbours per (graph, agent): tuple of (node id, weight), leader first
        self._nb: dict[tuple[str, int], tuple[tuple[int, float], ...]] = {}
        nodes = node_ids(self.ids)
        for name, g in sc.graphs.items():
            for aid in self.ids:
                row = g.adjacency[self.index[aid]]
                self._nb[(name, aid)] = tuple((j, float(row[self.index[j]])) for j in nodes if row[self.index[j]] > 0)

    # ------------------------------------------------------------------ segments
    @property
    def segments(self) -> tuple[Segment, ...]:
        """One period (periodic), or the segments known so far (the others)."""
        return tuple(self._segs)

    def _extend(self, k: int) -> None:
        while self._draw is not None and self._end <= k:
            g, n = next(self._draw)
            self._segs.append(Segment(g, self._end, n))
            self._starts.append(self._end)
            self._end += n

    def segment_index(self, k: int) -> int:
        if self.kind == "periodic":
            if not self.repeat and k >= self.period_steps:
                return len(self._segs) - 1          # a one-shot sequence keeps its last graph
            return int(self._seg_of[k % self.period_steps])
        self._extend(k)
        return bisect.bisect_right(self._starts, k) - 1

    def segment_at(self, k: int) -> Segment:
        return self._segs[self.segment_index(k)]

    def graph_at(self, k: int) -> str:
        return self.segment_at(k).graph

    def neighbours_in_graph(self, graph: str, agent_id: int) -> tuple[tuple[int, float], ...]:
        return self._nb[(graph, agent_id)]

    def switch_steps(self, total_steps: int) -> list[tuple[int, str]]:
        """(first step, graph) of every interval that starts before total_steps."""
        if self.kind != "periodic":
            if total_steps > 0:
                self._extend(total_steps - 1)
            return [(s.start, s.graph) for s in self._segs if s.start < total_steps]
        out, k0 = [], 0
        if not self.repeat:
            return [(s.start, s.graph) for s in self._segs if s.start < total_steps]
        while k0 < total_steps:
            for s in self._segs:
                if k0 + s.start >= total_steps:
                    break
                out.append((k0 + s.start, s.graph))
            k0 += self.period_steps
        return out

    def intervals(self, total_steps: int) -> list[tuple[str, int]]:
        """(graph, steps) of consecutive intervals covering steps 0 .. total_steps - 1,
        repeats of one graph merged."""
        sw = self.switch_steps(total_steps) + [(total_steps, None)]
        out: list[tuple[str, int]] = []
        for (a, g), (b, _) in zip(sw[:-1], sw[1:]):
            if out and out[-1][0] == g:
                out[-1] = (g, out[-1][1] + b - a)
            elif b > a:
                out.append((g, b - a))
        return out

    # ------------------------------------------------------------------ live
    def add_switch(self, step: int, graph: str) -> None:
        """A live switch to `graph` from `step` on (the coordinator decided the step with
        live_switch_step; earlier steps keep the graph they had)."""
        if self.kind != "live":
            raise ScenarioError(f"switching kind {self.kind!r} does not take live switches")
        msg = check_live_graph(graph, self.graphs)
        if msg:
            raise ScenarioError(msg)
        last = self._segs[-1]
        if step <= last.start:
            raise ScenarioError(f"a live switch at step {step} is not after the previous one at step {last.start}")
        self._segs[-1] = Segment(last.graph, last.start, step - last.start)
        self._segs.append(Segment(graph, step, FOREVER))
        self._starts.append(step)

    @property
    def last_switch_step(self) -> int:
        return self._segs[-1].start if self._segs else 0


# ------------------------------------------------------------------ classes of signals
@dataclass(frozen=True)
class SignalClass:
    """Every signal that activates `graphs`, each interval lasting kmin .. kmax steps
    (kmax None: unbounded), an interval of graph h following one of g only when
    transitions[g][h] (h = g: a new interval of the same graph), and, when
    max_empty_share is given, the long-run share of empty-graph (no spanning tree) time
    at most that."""
    graphs: tuple[str, ...]
    empty: tuple[bool, ...]
    transitions: tuple[tuple[bool, ...], ...]
    kmin: int
    kmax: int | None
    dt: float
    max_empty_share: float | None = None

    def describe(self) -> dict:
        return {"graphs": list(self.graphs), "empty_graphs": [g for g, e in zip(self.graphs, self.empty) if e],
                "dwell_min": self.kmin * self.dt, "dwell_max": None if self.kmax is None else self.kmax * self.dt,
                "transitions": {g: [h for h, ok in zip(self.graphs, row) if ok]
                                for g, row in zip(self.graphs, self.transitions)},
                "max_empty_share": self.max_empty_share, "empty_share_allowed": self.empty_share_allowed()}

    def dwell_choices(self) -> tuple[np.ndarray, bool]:
        """(interval lengths in steps to enumerate, whether an interval may be continued by
        another of the same graph). An unbounded dwell (or kmax >= 2 kmin) is covered by
        pieces of kmin .. 2 kmin - 1 steps: every length >= kmin is a sum of such pieces."""
        if self.kmax is None or self.kmax >= 2 * self.kmin:
            return np.arange(self.kmin, 2 * self.kmin), True
        return np.arange(self.kmin, self.kmax + 1), False

    def edge_allowed(self, a: int, b: int, continuation: bool) -> bool:
        return bool(self.transitions[a][b]) or (continuation and a == b)

    def empty_share_allowed(self) -> float:
        """The largest long-run share of empty-graph time a signal of the class can have."""
        from .cycle_ratio import max_cycle_ratio
        if self.max_empty_share is not None:
            cap = self.max_empty_share
        else:
            cap = 1.0
        if not any(self.empty):
            return 0.0
        if self.kmax is None:
            ks, cont = np.array([self.kmin, 1 << 30]), True       # unbounded: the share of two extremes
        else:
            ks, cont = np.array([self.kmin, self.kmax]), False
        n = len(self.graphs)
        W = [[None] * n for _ in range(n)]
        T = [[None] * n for _ in range(n)]
        for a in range(n):
            for b in range(n):
                if self.edge_allowed(a, b, cont):
                    T[a][b] = ks.astype(float)
                    W[a][b] = ks.astype(float) if self.empty[b] else np.zeros(len(ks))
        r = max_cycle_ratio(W, T)
        return float(min(cap, 1.0 if r is None else min(1.0, max(0.0, r))))


def signal_class(sc: Scenario, empty: dict[str, bool], dwell_min: float | None = None,
                 empty_share: float | None = None) -> SignalClass:
    """The class of signals a scenario's [switching] admits (random: any order of its
    graphs of positive weight; markov: the transitions of positive probability; live: any
    of the scenario's graphs, dwell >= dwell_min), or, given `dwell_min` (seconds), the
    class "any of the scenario's graphs, dwell >= dwell_min, empty-graph share <= empty_share"."""
    sw = sc.switching
    dt = sc.dt
    if dwell_min is not None:
        names = tuple(sc.graphs)
        n = len(names)
        kmin = max(1, int(round(dwell_min / dt)))
        return SignalClass(names, tuple(empty[g] for g in names), tuple((True,) * n for _ in range(n)),
                           kmin, None, dt, empty_share)
    if sw.kind == "random":
        names = tuple(g for g, p in zip(sw.graphs, sw.weights) if p > 0)
        n = len(names)
        kmin, kmax = dwell_steps(sw.dwell, dt)
        trans = tuple((True,) * n for _ in range(n))
    elif sw.kind == "markov":
        names = sw.graphs
        kmin, kmax = dwell_steps(sw.dwell, dt)
        trans = tuple(tuple(p > 0 for p in row) for row in sw.P)
    elif sw.kind == "live":
        names = tuple(sc.graphs)
        n = len(names)
        kmin, kmax = max(1, int(round(sw.dwell_min / dt))), None
        trans = tuple((True,) * n for _ in range(n))
    else:
        raise ScenarioError(f"switching kind {sw.kind!r} is one signal, not a class; certify it exactly")
    return SignalClass(names, tuple(empty[g] for g in names), trans, kmin, kmax, dt, empty_share)


def lemma3_times(sc: Scenario, connected: dict[str, bool]) -> tuple[float, float, float]:
    """(T^c, T^d, tau_d) the paper's Lemma 3 speaks about: one period of a periodic
    sequence; the recorded intervals of a trace; for a class (random, markov, live) its
    worst member: shares 1 - s and s of the largest empty-graph share s it allows, and its
    minimum dwell."""
    sw = sc.switching
    if sw.kind == "periodic":
        Tc = sum(d for g, d in sw.sequence if connected[g])
        Td = sum(d for g, d in sw.sequence if not connected[g])
        return Tc, Td, min(d for _, d in sw.sequence)
    if sw.kind == "trace":
        times = [t for t, _ in sw.trace] + [max(sc.duration, sw.trace[-1][0] + sc.dt)]
        durs = [(g, times[i + 1] - times[i]) for i, (_, g) in enumerate(sw.trace)]
        Tc = sum(d for g, d in durs if connected[g])
        Td = sum(d for g, d in durs if not connected[g])
        return Tc, Td, min(d for _, d in durs)
    cls = signal_class(sc, {g: not c for g, c in connected.items()})
    s = cls.empty_share_allowed()
    return 1.0 - s, s, cls.kmin * sc.dt
