"""The switching signal sigma on the step grid, and each agent's in-neighbours under it.

Step k covers [k dt, (k+1) dt); the graph of step k is the graph active at t = k dt
(the paper's sigma is right-continuous). Neighbour lists are ordered by node id with the
leader (0) first: every consumer sums neighbour terms in this order, which is what makes
the distributed run equal the simulation bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import Scenario


@dataclass(frozen=True)
class Segment:
    graph: str
    start: int      # first step (within one period)
    steps: int


class SwitchSchedule:
    def __init__(self, sc: Scenario):
        self.dt = sc.dt
        self.ids = sc.agent_ids
        self.index = sc.node_index
        self.graphs = sc.graphs
        segs, start = [], 0
        for name, d in sc.switching.sequence:
            n = int(round(d / sc.dt))
            segs.append(Segment(name, start, n))
            start += n
        self.segments = tuple(segs)
        self.period_steps = start
        self.repeat = sc.switching.repeat
        self._seg_of = np.repeat(np.arange(len(segs)), [s.steps for s in segs])
        # in-neighbours per (graph, agent): tuple of (node id, weight), leader first
        self._nb: dict[tuple[str, int], tuple[tuple[int, float], ...]] = {}
        nodes = [0] + list(self.ids)
        for name, g in sc.graphs.items():
            for aid in self.ids:
                row = g.adjacency[self.index[aid]]
                self._nb[(name, aid)] = tuple((j, float(row[self.index[j]])) for j in nodes if row[self.index[j]] > 0)

    def segment_index(self, k: int) -> int:
        if not self.repeat and k >= self.period_steps:
            return len(self.segments) - 1          # a one-shot sequence keeps its last graph
        return int(self._seg_of[k % self.period_steps])

    def segment_at(self, k: int) -> Segment:
        return self.segments[self.segment_index(k)]

    def graph_at(self, k: int) -> str:
        return self.segment_at(k).graph

    def in_neighbours(self, agent_id: int, k: int) -> tuple[tuple[int, float], ...]:
        return self._nb[(self.graph_at(k), agent_id)]

    def neighbours_in_graph(self, graph: str, agent_id: int) -> tuple[tuple[int, float], ...]:
        return self._nb[(graph, agent_id)]

    def switch_steps(self, total_steps: int) -> list[tuple[int, str]]:
        """(first step, graph) of every interval that starts before total_steps."""
        out, k0 = [], 0
        if not self.repeat:
            return [(s.start, s.graph) for s in self.segments if s.start < total_steps]
        while k0 < total_steps:
            for s in self.segments:
                if k0 + s.start >= total_steps:
                    break
                out.append((k0 + s.start, s.graph))
            k0 += self.period_steps
        return out
