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
