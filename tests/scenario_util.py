"""Test helpers: build scenario files from the shipped ones with small changes.

Scenarios are edited as dicts and written back with a minimal TOML writer that covers the
subset cornet's scenario files use (tables, arrays of tables, numbers, strings, lists)."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def example_path(n: int) -> Path:
    return SCEN / f"paper-example-{n}.toml"


def example_doc(n: int) -> dict:
    return tomllib.loads(example_path(n).read_text())


def _val(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    raise TypeError(type(v))


def dumps(doc: dict) -> str:
    lines = []
    for k, v in doc.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and not (v and isinstance(v[0], dict))):
            lines.append(f"{k} = {_val(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_val(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {_val(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, doc: dict, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(dumps(doc))
    return p


def modified(n: int, fn) -> dict:
    doc = copy.deepcopy(example_doc(n))
    fn(doc)
    return doc
