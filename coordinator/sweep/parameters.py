"""The parameters a study may vary (docs/studies.md), each with its check, and `apply`: a
scenario document with a job's parameters set. Pure functions of documents."""
from __future__ import annotations

import copy
from typing import Any

from shared.errors import ScenarioError
from shared.reader import describe, is_finite_number


def _num(v) -> bool:
    return is_finite_number(v)


def _check_number(v, what):
    if not _num(v):
        raise ScenarioError(f"{what} = {describe(v)}: expected a finite number")


def _check_int(v, what):
    if isinstance(v, bool) or not isinstance(v, int):
        raise ScenarioError(f"{what} = {describe(v)}: expected an integer")


def _check_str(v, what):
    if not isinstance(v, str):
        raise ScenarioError(f"{what} = {describe(v)}: expected a string")


def _check_bool(v, what):
    if not isinstance(v, bool):
        raise ScenarioError(f"{what} = {describe(v)}: expected true or false")


def _check_num_or_auto(v, what):
    if v != "auto" and not _num(v):
        raise ScenarioError(f'{what} = {describe(v)}: expected a finite number or "auto"')


def _check_dwell(v, what):
    if not (_num(v) or (isinstance(v, list) and len(v) == 2 and all(_num(x) for x in v))):
        raise ScenarioError(f"{what} = {describe(v)}: expected seconds or [min, max] seconds")


def _check_list(v, what):
    if not isinstance(v, list):
        raise ScenarioError(f"{what} = {describe(v)}: expected an array")


def _check_faults(v, what):
    if not isinstance(v, list) or not all(isinstance(f, dict) for f in v):
        raise ScenarioError(f"{what} = {describe(v)}: expected an array of fault tables ([] for none)")


# name -> value check. `graph.NAME.scale` is checked against the base scenario's graphs.
PARAMS: dict[str, Any] = {
    "plant.noise_std": _check_number, "plant.seed": _check_int, "plant.mismatch": _check_number,
    "plant.u_max": _check_number, "plant.adapter": _check_str, "plant.integrator": _check_str,
    "observer.eps": _check_num_or_auto, "observer.theta": _check_num_or_auto,
    "time.dt": _check_number, "time.duration": _check_number, "time.delay": _check_int,
    "time.discretization": _check_str,
    "switching.kind": _check_str, "switching.seed": _check_int, "switching.dwell": _check_dwell,
    "switching.graphs": _check_list, "switching.weights": _check_list, "switching.sequence": _check_list,
    "switching.P": _check_list, "switching.initial": _check_str, "switching.dwell_min": _check_number,
    "switching.repeat": _check_bool, "switching.period": _check_number,
    "graph.scale": _check_number,
    "fault": _check_faults,
}
GRID_SPECS = ("range", "linspace", "geomspace")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")


def known_parameter(name: str, graphs: list[str]) -> bool:
    if name in PARAMS:
        return True
    parts = name.split(".")
    return len(parts) == 3 and parts[0] == "graph" and parts[2] == "scale" and parts[1] in graphs


def check_value(name: str, v, where: str) -> None:
    PARAMS.get(name, _check_number)(v, f"{where}: {name}")


def apply(doc: dict, params: dict[str, Any]) -> dict:
    """The scenario document `doc` with `params` set: a new document (doc is not changed).

    ``plant.K``, ``observer.K``, ``time.K``: that key of the table; ``switching.kind``
    different from the base's starts an empty [switching] table (the job's other
    ``switching.*`` parameters fill it); ``switching.K``: that key; ``graph.scale``: every
    edge weight (and adjacency entry) of every graph times the value; ``graph.NAME.scale``:
    of graph NAME; ``fault``: the scenario's [[fault]] tables replaced by the value (a plan:
    an array of fault tables, [] for none)."""
    out = copy.deepcopy(doc)
    kind = params.get("switching.kind")
    if kind is not None and out.get("switching", {}).get("kind", "periodic") != kind:
        out["switching"] = {"kind": kind}
    for name in sorted(params):
        v = params[name]
        head, _, rest = name.partition(".")
        if name == "switching.kind":
            out.setdefault("switching", {})["kind"] = v
        elif head in ("plant", "observer", "time", "switching"):
            tbl = out.setdefault(head, {})
            tbl[rest] = copy.deepcopy(v)
        elif name == "fault":                   # a fault plan: the [[fault]] tables (docs/faults.md)
            out["fault"] = copy.deepcopy(v)
        elif name == "graph.scale":
            for g in out.get("graph", []):
                _scale_graph(g, v)
        elif head == "graph":
            gname = rest.rsplit(".", 1)[0]
            for g in out.get("graph", []):
                if g.get("name") == gname:
                    _scale_graph(g, v)
        else:                                   # not reached: names are checked when the study is read
            raise ScenarioError(f"unknown parameter {name!r}")
    return out


def _scale_graph(g: dict, s: float) -> None:
    if "edges" in g and isinstance(g["edges"], list):
        g["edges"] = [[e[0], e[1], float(e[2] if len(e) == 3 else 1.0) * s] if isinstance(e, list) and len(e) in (2, 3)
                      else e for e in g["edges"]]
    if "adjacency" in g and isinstance(g["adjacency"], list):
        g["adjacency"] = [[x * s if _num(x) else x for x in r] if isinstance(r, list) else r for r in g["adjacency"]]
