"""Key expressions of a cornet fleet: one root ``cornet/<fleet>/...`` and liveliness under
``@cornet_lv/<fleet>/...`` (the convention of rmw_zenoh's ``@ros2_lv``). The layout is
documented in docs/runtime.md; every process builds its keys here and nowhere else.

Node ids: the leader is node 0, agents are their scenario ids (>= 1). The coordinator
has no node id; on the wire it signs as ``COORDINATOR_ID`` (-1).
"""
from __future__ import annotations

import re

from .edge_slots import edge_slot

COORDINATOR_ID = -1
LEADER_ID = 0


def node_ids(agent_ids) -> list[int]:
    """Every node of a fleet, in the order of the adjacency rows (shared/scenario.py
    GraphSpec): the leader, then the agents in file order."""
    return [LEADER_ID] + list(agent_ids)

def node_label(node) -> str:
    """A node as people read it, from its id (0: "leader", i: "agent i") or its name in a
    fault plan or policy ("agent/2": "agent 2", "coordinator")."""
    if isinstance(node, int) and not isinstance(node, bool):
        return "leader" if node == LEADER_ID else f"agent {node}"
    return str(node).replace("/", " ")


_FLEET_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_fleet(name: str) -> str:
    """A fleet name is one key chunk: letters, digits, '_' and '-' (no '/', '*', '$', '@')."""
    if not isinstance(name, str) or not _FLEET_RE.match(name):
        from .errors import ScenarioError
        raise ScenarioError(f"fleet name {name!r} must be non-empty and use only letters, digits, '_' and '-'")
    return name


class FleetKeys:
    """All key expressions of one fleet."""

    def __init__(self, fleet: str):
        self.fleet = check_fleet(fleet)
        self.root = f"cornet/{fleet}"
        self.lv_root = f"@cornet_lv/{fleet}"

    def _node(self, node: int) -> str:
        return f"{self.root}/leader" if node == LEADER_ID else f"{self.root}/agent/{node}"

    # ---------------------------------------------------------------- control path
    def out(self, node: int) -> str:
        """A node's per-step output: agent (k, y_d, yhat), leader (k, y_d0)."""
        return f"{self._node(node)}/out"

    def assign(self, agent: int) -> str:
        """Neighbour assignments for one agent, published by the coordinator."""
        return f"{self.root}/agent/{agent}/assign"

    def progress(self, node: int) -> str:
        """Last completed step of a node (lockstep flow control) and its counters."""
        return f"{self._node(node)}/progress"

    @property
    def progress_all(self) -> str:
        return f"{self.root}/*/**/progress"

    @property
    def faults(self) -> str:
        """Fault injector -> coordinator: what it enacted and when (kill, pause, inject)."""
        return f"{self.root}/faults"

    @property
    def switch(self) -> str:
        """Operator -> coordinator: switch a live fleet to a graph (payload: the graph name as
        UTF-8, or JSON {"graph": NAME, "id": ANY}; `cornet switch`)."""
        return f"{self.root}/switch"

    @property
    def switch_decision(self) -> str:
        """Coordinator -> operator: JSON {"id", "graph", "accepted", "step", "deferred", "message"}."""
        return f"{self.root}/switch/decision"

    @property
    def clock(self) -> str:
        """Coordinator -> all: lockstep grant (highest step that may run) and start / stop."""
        return f"{self.root}/clock"

    # ---------------------------------------------------------------- plant boundary
    def plant_meas(self, agent: int) -> str:
        """Plant process -> agent: (step, y_s, y_d, ground truth for telemetry)."""
        return f"{self.root}/agent/{agent}/plant/meas"

    def plant_cmd(self, agent: int) -> str:
        """Agent -> plant process: (step, u)."""
        return f"{self.root}/agent/{agent}/plant/cmd"

    def plant_stats(self, agent: int) -> str:
        """Plant process -> launcher at the end of a run: its counters and latency figures."""
        return f"{self.root}/agent/{agent}/plant/stats"

    def plant_alive(self, agent: int) -> str:
        """The plant process's liveliness token (not a fleet node: parse_alive ignores it)."""
        return f"{self.lv_root}/plant/{agent}"

    # ---------------------------------------------------------------- recording only
    def telemetry(self, node: int) -> str:
        """Ground truth for the recorder; the control path never subscribes to it."""
        return f"{self.root}/telemetry/leader" if node == LEADER_ID else f"{self.root}/telemetry/agent/{node}"

    @property
    def telemetry_all(self) -> str:
        return f"{self.root}/telemetry/**"

    def report(self, node: int) -> str:
        """A node's final counters at the end of a run."""
        return f"{self._node(node)}/report"

    @property
    def report_all(self) -> str:
        return f"{self.root}/*/**/report"

    # ---------------------------------------------------------------- bundles
    def bundle(self, node: int) -> str:
        """Queryable served by the coordinator: the node's msgpack bundle (shared/bundle.py)."""
        return f"{self.root}/bundle/leader" if node == LEADER_ID else f"{self.root}/bundle/agent/{node}"

    @property
    def bundle_all(self) -> str:
        """The coordinator's one queryable for every node's bundle (it answers exact keys only)."""
        return f"{self.root}/bundle/**"

    # ---------------------------------------------------------------- liveliness
    def alive(self, role: str, node: int | None = None) -> str:
        """One token per process: @cornet_lv/<fleet>/<role>/<id> (coordinator: .../coordinator/0)."""
        return f"{self.lv_root}/{role}/{0 if node is None else node}"

    def edge_token_of(self, dst: int) -> str:
        """Every edge token a receiver `dst` may declare (any source, any slot)."""
        return f"{self.lv_root}/edge/*/{dst}/*"

    @property
    def alive_all(self) -> str:
        return f"{self.lv_root}/**"

    def edge_token(self, src: int, dst: int, switch: int) -> str:
        """Declared by dst, after its subscriber to src's output, for the assignment that
        takes effect at step `switch`, on the slot `switch mod R` (a bounded set of keys per
        edge, shared/edge_slots.py); seen by src (readiness barrier, docs/runtime.md)."""
        return f"{self.lv_root}/edge/{src}/{dst}/{edge_slot(switch)}"


def parse_alive(key: str) -> tuple[str, int] | None:
    """'@cornet_lv/<fleet>/<role>/<id>' -> (role, id); None for anything else (edge tokens)."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[2] not in ("leader", "agent", "coordinator"):
        return None
    try:
        return parts[2], int(parts[3])
    except ValueError:
        return None


def parse_edge_token(key: str) -> tuple[int, int, int] | None:
    """'@cornet_lv/<fleet>/edge/<src>/<dst>/<slot>' -> (src, dst, slot); None otherwise."""
    parts = str(key).split("/")
    if len(parts) != 6 or parts[2] != "edge":
        return None
    try:
        return int(parts[3]), int(parts[4]), int(parts[5])
    except ValueError:
        return None


def node_of_key(key: str) -> int | None:
    """The node a data key belongs to: 'cornet/<fleet>/leader/...' -> 0,
    'cornet/<fleet>/agent/<id>/...' -> id, 'cornet/<fleet>/telemetry/leader' -> 0,
    'cornet/<fleet>/telemetry/agent/<id>' -> id; None for anything else."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[2] == "leader":
        return LEADER_ID
    if len(parts) >= 5 and parts[2] == "agent":
        try:
            return int(parts[3])
        except ValueError:
            return None
    if len(parts) >= 4 and parts[2] == "telemetry":
        if parts[3] == "leader":
            return LEADER_ID
        try:
            return int(parts[4])
        except (ValueError, IndexError):
            return None
    return None
