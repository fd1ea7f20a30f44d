"""Test helpers: build scenario files from the shipped ones with small changes.

Scenarios are edited as dicts and written back with shared.toml_out."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

from shared.toml_out import dumps

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def example_path(n: int) -> Path:
    return SCEN / f"paper-example-{n}.toml"


def example_doc(n: int) -> dict:
    return tomllib.loads(example_path(n).read_text())


def write(tmp_path: Path, doc: dict, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(dumps(doc))
    return p


def modified(n: int, fn) -> dict:
    doc = copy.deepcopy(example_doc(n))
    fn(doc)
    return doc


def generated_fleet(n: int, period: float = 2.0) -> dict:
    """n agents, Example 1's three plant types in turn; two graphs switched every `period`
    s: a chain from the leader (0 -> 1 -> 2 -> ... -> n) and a star (the leader to every
    agent). The benches' fleet (bench/bench_runtime.py, bench/bench_scale.py)."""
    doc = copy.deepcopy(example_doc(1))
    types = doc["agent"]
    doc["agent"] = [dict(types[(i - 1) % len(types)], id=i) for i in range(1, n + 1)]
    doc["name"] = f"generated-{n}"
    doc["graph"] = [{"name": "chain", "edges": [[0, 1]] + [[i, i + 1] for i in range(1, n)]},
                    {"name": "star", "edges": [[0, i] for i in range(1, n + 1)]}]
    doc["switching"] = {"sequence": [["chain", period], ["star", period]]}
    doc.pop("fault", None)
    return doc
