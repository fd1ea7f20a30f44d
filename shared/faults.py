"""Fault plans: what to break, when, and the switching signal it leaves the fleet with.

A plan is a list of `[[fault]]` tables (in the scenario or in a file given with
`cornet run --faults FILE`). Times are in seconds (`start`, `end`) or steps (`start_step`,
`end_step`); `end` absent means "for good"; `every` repeats the fault with that period.

    kind = "drop_link"   from = J, to = I          I stops hearing J (its subscription is removed)
    kind = "partition"   hosts = [[0, 1], [2, 3]]  transport-level split (namespace tests)
    kind = "kill"        node = N, restart_after = 5.0    SIGKILL, then restart after the delay
    kind = "pause"       node = N                   SIGSTOP at start, SIGCONT at end
    kind = "inject"      node = N, payloads = [...], rate = 50   bad samples on N's output key

N names a node: "leader", "coordinator" (kill and pause only) or "agent/<i>"; `agent = I`
is shorthand for node = "agent/I" (`parse_node`).

The *experienced* signal: a dropped link, a partition and a dead or paused sender all remove
edges (the receiver treats a missing neighbour as an absent edge); the leader is node 0, so
its outage is the edges from node 0 removed. The coordinator is on no edge: its outage
removes nothing (lockstep time stands still, realtime agents follow what was announced). `experienced_adjacency`
gives the adjacency each step really uses, which the simulator can run and the certificate
can evaluate - that is the theory check of a fault plan.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ScenarioError
from .keys import node_label
from .limits import MAX_FAULTS, MAX_STEPS
from .reader import describe, is_finite_number
from .scenario import node_index
from .tables import refuse_unknown_keys

_TIMES = {"start", "start_step", "end", "end_step", "every", "every_step"}
FAULT_KEYS = {"drop_link": {"from", "to"}, "partition": {"hosts"}, "kill": {"node", "agent", "restart_after"},
              "pause": {"node", "agent"}, "inject": {"node", "agent", "payloads", "rate"}}

MAX_RATE = 10_000.0      # bad samples per second of an inject fault

KINDS = ("drop_link", "partition", "kill", "pause", "inject")
LEADER, COORDINATOR = "leader", "coordinator"
PAYLOADS = ("random", "truncated", "oversized", "bad_version", "wrong_dim", "nan", "inf", "forged_sender",
            "duplicate", "reordered", "stale")


@dataclass(frozen=True)
class Fault:
    kind: str
    start: int                     # first step affected
    end: int | None                # first step no longer affected (None: for good)
    every: int | None = None       # repeat period in steps
    src: int | None = None         # drop_link: sender
    dst: int | None = None         # drop_link: receiver
    agent: int | None = None       # kill / pause / inject: the node id (0 = leader; None = the coordinator)
    node: str | None = None        # kill / pause / inject: "leader" | "coordinator" | "agent/<i>"
    restart_after: int | None = None
    groups: tuple = ()             # partition: tuple of tuples of node ids
    payloads: tuple = ()
    rate: float = 50.0
    index: int = 0

    def active(self, k: int) -> bool:
        if self.every:
            if k < self.start:
                return False
            k = self.start + (k - self.start) % self.every
        return k >= self.start and (self.end is None or k < self.end)

    def describe(self) -> str:
        span = f"steps [{self.start}, {'inf' if self.end is None else self.end})" + (f" every {self.every}" if self.every else "")
        if self.kind == "drop_link":
            return f"drop link {self.src} -> {self.dst}, {span}"
        if self.kind == "partition":
            return f"partition {list(map(list, self.groups))}, {span}"
        who = node_label(self.node)
        if self.kind == "inject":
            return f"inject {list(self.payloads)} on {who} at {self.rate:g}/s, {span}"
        extra = f", restart after {self.restart_after} steps" if self.kind == "kill" and self.restart_after else ""
        return f"{self.kind} {who}, {span}{extra}"


def parse_node(doc: dict, agent_ids: list[int], allow_coordinator: bool, where: str) -> tuple[str, int | None]:
    """(name, node id) of the node a kill / pause / inject fault names: `node = "leader" |
    "coordinator" | "agent/<i>"`, or the shorthand `agent = I`. The coordinator has no id
    (None); the leader is node 0. One clear message for anything else."""
    has_node, has_agent = "node" in doc, "agent" in doc
    ok = [LEADER] + ([COORDINATOR] if allow_coordinator else []) + [f"agent/{i}" for i in agent_ids]
    if has_node and has_agent:
        raise ScenarioError(f"{where}: give node or agent, not both (node = {doc['node']!r}, agent = {doc['agent']!r})")
    if has_agent:
        v = doc["agent"]
        if isinstance(v, bool) or not isinstance(v, int) or v not in agent_ids:
            raise ScenarioError(f"{where}: agent = {v!r} must be one of {sorted(agent_ids)} "
                                f"(or name any node: node = one of {ok})")
        return f"agent/{v}", v
    if not has_node:
        raise ScenarioError(f"{where}: missing node (one of {ok}) or agent (an agent id)")
    v = doc["node"]
    if v == LEADER:
        return LEADER, 0
    if v == COORDINATOR and allow_coordinator:
        return COORDINATOR, None
    if isinstance(v, str) and v.startswith("agent/") and v[6:].isdigit() and int(v[6:]) in agent_ids:
        return v, int(v[6:])
    hint = ""
    if isinstance(v, str) and v.split("/")[0] in ("host", "router"):
        hint = "; hosts and routers are not nodes of this fleet (partition faults split hosts)"
    elif v == COORDINATOR:
        hint = "; the coordinator sends no output samples to inject into"
    raise ScenarioError(f"{where}: node = {v!r} must be one of {ok}{hint}")


@dataclass
class FaultPlan:
    faults: list[Fault] = field(default_factory=list)

    def __bool__(self):
        return bool(self.faults)

    def of_kind(self, *kinds) -> list[Fault]:
        return [f for f in self.faults if f.kind in kinds]


def _time(doc: dict, key: str, dt: float, where: str, required: bool) -> int | None:
    skey = f"{key}_step"
    if skey in doc:
        v = doc[skey]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_STEPS:
            raise ScenarioError(f"{where}: {skey} = {describe(v)} must be an integer from 0 to {MAX_STEPS:.0e}")
        return v
    if key in doc:
        return _seconds_to_steps(doc[key], key, dt, where)
    if required:
        raise ScenarioError(f"{where}: missing {key} (seconds) or {skey}")
    return None


def _seconds_to_steps(v, key: str, dt: float, where: str) -> int:
    """A non-negative number of seconds as steps of dt, bounded (no float overflow)."""
    if not is_finite_number(v) or v < 0:
        raise ScenarioError(f"{where}: {key} = {describe(v)} must be a non-negative finite number of seconds")
    steps = v / dt
    if not steps <= MAX_STEPS:
        raise ScenarioError(f"{where}: {key} = {v:g} s is {steps:.3g} steps of {dt:g} s, beyond the limit of "
                            f"{MAX_STEPS:.0e} steps" + ("; leave `end` out for a fault that lasts for good"
                                                         if key == "end" else ""))
    return int(round(steps))


def parse_faults(items: list, agent_ids: list[int], dt: float, source: str = "fault plan") -> FaultPlan:
    if not isinstance(items, list):
        raise ScenarioError(f"{source}: [[fault]] must be an array of tables; found {describe(items)}")
    if len(items) > MAX_FAULTS:
        raise ScenarioError(f"{source}: {len(items)} faults; cornet's limit is {MAX_FAULTS}")
    nodes = set(agent_ids) | {0}
    out = []
    for n, doc in enumerate(items):
        where = f"{source}: fault {n + 1}"
        if not isinstance(doc, dict):
            raise ScenarioError(f"{where} must be a table; found {describe(doc)}")
        kind = doc.get("kind")
        if not isinstance(kind, str) or kind not in KINDS:
            raise ScenarioError(f"{where}: kind = {describe(kind)} is not one of {list(KINDS)}")
        refuse_unknown_keys(doc, {"kind"} | _TIMES | FAULT_KEYS[kind], where, f" for kind = {kind!r}")
        start = _time(doc, "start", dt, where, True)
        end = _time(doc, "end", dt, where, False)
        if end is not None and end <= start:
            raise ScenarioError(f"{where}: end ({end} steps) must come after start ({start} steps)")
        every = _time(doc, "every", dt, where, False)
        if every is not None and (end is None or every <= end - start):
            raise ScenarioError(f"{where}: every must exceed the fault's length (end - start)")
        kw = dict(kind=kind, start=start, end=end, every=every, index=n)

        def agent_key(key="agent", allow_leader=False):
            """A node id, or its name as kill / pause name it ("leader" = 0, "agent/<i>")."""
            v = doc.get(key)
            ok = (nodes if allow_leader else set(agent_ids))
            if isinstance(v, str) and v == LEADER and allow_leader:
                return 0
            if isinstance(v, str) and v.startswith("agent/") and v[6:].isdigit() and int(v[6:]) in agent_ids:
                return int(v[6:])
            if isinstance(v, bool) or not isinstance(v, int) or v not in ok:
                names = ([LEADER] if allow_leader else []) + [f"agent/{i}" for i in agent_ids]
                raise ScenarioError(f"{where}: {key} = {describe(v)} must be one of {sorted(ok)} "
                                    f"(or a name: one of {names})")
            return v
        if kind == "drop_link":
            kw["src"] = agent_key("from", allow_leader=True)
            kw["dst"] = agent_key("to")
            if kw["src"] == kw["dst"]:
                raise ScenarioError(f"{where}: from and to are the same node {kw['src']}")
        elif kind == "partition":
            groups = doc.get("hosts")
            if (not isinstance(groups, list) or len(groups) < 2
                    or not all(isinstance(g, list) and g and all(isinstance(x, int) and not isinstance(x, bool) and x in nodes for x in g) for g in groups)):
                raise ScenarioError(f"{where}: hosts must be two or more lists of node ids from {sorted(nodes)}")
            flat = [x for g in groups for x in g]
            if len(flat) != len(set(flat)):
                raise ScenarioError(f"{where}: a node appears in two groups of the partition")
            kw["groups"] = tuple(tuple(g) for g in groups)
        elif kind in ("kill", "pause", "inject"):
            kw["node"], kw["agent"] = parse_node(doc, list(agent_ids), kind != "inject", where)
            if kw["node"] == COORDINATOR:
                if kind == "kill" and doc.get("restart_after") is None:
                    raise ScenarioError(f"{where}: a kill of the coordinator needs restart_after (seconds): "
                                        f"nothing else can finish the run; it restarts with --resume")
                if kind == "pause" and end is None:
                    raise ScenarioError(f"{where}: a pause of the coordinator needs end (or end_step)")
            if kind == "kill":
                r = doc.get("restart_after")
                if r is not None:
                    kw["restart_after"] = _seconds_to_steps(r, "restart_after", dt, where)
                if end is None and r is not None:
                    kw["end"] = start + kw["restart_after"]
            if kind == "inject":
                pl = doc.get("payloads", list(PAYLOADS))
                bad = [p for p in pl if not isinstance(p, str) or p not in PAYLOADS] if isinstance(pl, list) else [pl]
                if bad:
                    raise ScenarioError(f"{where}: unknown payload kind(s) {describe(bad)} in payloads; "
                                        f"known: {list(PAYLOADS)}")
                if not pl:
                    raise ScenarioError(f"{where}: payloads = []: give at least one of {list(PAYLOADS)}")
                kw["payloads"] = tuple(pl)
                rate = doc.get("rate", 50.0)
                if not is_finite_number(rate) or not 0 < rate <= MAX_RATE:
                    raise ScenarioError(f"{where}: rate = {describe(rate)} must be a number of samples per second "
                                        f"in (0, {MAX_RATE:g}]")
                kw["rate"] = float(rate)
        out.append(Fault(**kw))
    return FaultPlan(out)


def removed_edges(plan: FaultPlan, k: int) -> set[tuple[int, int]]:
    """(sender, receiver) pairs that no sample crosses at step k. A killed or paused agent
    sends nothing (its out-edges are gone); inject faults remove nothing (bad samples are
    dropped, good ones still arrive)."""
    out = set()
    for f in plan.faults:
        if not f.active(k):
            continue
        if f.kind == "drop_link":
            out.add((f.src, f.dst))
        elif f.kind in ("kill", "pause") and f.agent is not None:     # the coordinator is on no edge
            out.add((f.agent, "*"))
        elif f.kind == "partition":
            for g in f.groups:
                for h in f.groups:
                    if g is not h:
                        out.update((a, b) for a in g for b in h)
    return out


def announced_cuts(plan: FaultPlan | None, k: int) -> set[tuple[int, int | str]]:
    """The edges the coordinator leaves out of step k's assignments, announced ahead like a
    switch, so that they are absent exactly as planned (lockstep: deterministic): dropped
    links (sender, receiver), and every edge from the leader (0, "*") while a kill or pause
    of the leader is active - its outage is the edges from node 0 removed, so the followers
    neither wait for it nor use it (docs/faults.md). Agents' kills and pauses are not
    announced: their neighbours see them go by liveliness."""
    out = set()
    for f in (plan.faults if plan else ()):
        if not f.active(k):
            continue
        if f.kind == "drop_link":
            out.add((f.src, f.dst))
        elif f.kind in ("kill", "pause") and f.agent == 0:
            out.add((0, "*"))
    return out


def is_cut(cut: set, src: int, dst: int) -> bool:
    """Whether edge src -> dst is in a set of (sender, receiver | "*") pairs."""
    return (src, dst) in cut or (src, "*") in cut


def experienced_adjacency(adjacency: np.ndarray, ids: list[int], removed: set) -> np.ndarray:
    if not removed:
        return adjacency
    A = adjacency.copy()
    index = node_index(ids)
    for src, dst in removed:
        if dst == "*":
            A[:, index[src]] = 0.0
        else:
            A[index[dst], index[src]] = 0.0
    return A


def simulated_effect(f: Fault) -> tuple[bool, str]:
    """(exact, what) of fault `f` in `cornet simulate` (coordinator/analysis/simulate.py, `removed_edges`):
    exact when the lockstep runtime enacts nothing else (the run of the same plan equals the
    simulation bit for bit), else what the simulation leaves out."""
    if f.kind in ("drop_link", "partition"):
        return True, "its edges absent over the span, as the coordinator announces them"
    if f.kind == "inject":
        return True, "every bad sample is dropped by its receiver: nothing changes"
    if f.agent is None:
        return True, "the coordinator is on no edge: a lockstep fleet waits for it, nothing changes"
    if f.agent == 0:
        return True, "the leader's edges absent over the span, as the coordinator announces them"
    what = ("restart from its checkpoint, the plant carried with u held" if f.kind == "kill"
            else "the plant run on with u held and the observer's model prediction")
    return False, (f"only its out-edges are absent over the span; the agent's own outage ({what}) is not "
                   f"simulated, so its trajectory differs from the lockstep run's from step {f.start}")
