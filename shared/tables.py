"""Strict tables: a key a table does not know is refused, naming the key and the table.

One definition for every table of a scenario, a fault plan and a hosts file (a key that
is silently ignored is a setting the user thinks is in force and is not)."""
from __future__ import annotations

from .errors import ScenarioError


def refuse_unknown_keys(doc: dict, known, where: str, qualifier: str = "", hint: str = "") -> None:
    """Raise ScenarioError when `doc` has a key outside `known`: "<where>: unknown key(s)
    [...]<qualifier>; known keys are [...]<hint>"."""
    unknown = sorted(str(k) for k in set(doc) - set(known))
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {unknown}{qualifier}; known keys are {sorted(known)}{hint}")
