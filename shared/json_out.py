"""Every JSON document cornet writes or prints (summary.json, `--json`, the coordinator's
result, live-switch decisions, plant statistics) goes through `dumps`: strict JSON
(RFC 8259), which Python's json module is not by default (it writes NaN and Infinity).

A non-finite number (an unbounded eps bound, a rate of an empty fit, an `id` of 1e400
that a client sent) is written as null; numpy scalars and arrays as numbers and lists;
complex numbers as [re, im]. Anything else that is not JSON is a TypeError (a bug)."""
from __future__ import annotations

import json
import math
from typing import Any


def strict(o: Any) -> Any:
    """`o` with only JSON's types in it, non-finite numbers as None."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, (str, bool, int)) or o is None:
        return o
    if isinstance(o, dict):
        return {str(k): strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict(v) for v in o]
    if isinstance(o, complex):
        return [strict(o.real), strict(o.imag)]
    import numpy as np
    if isinstance(o, np.ndarray):
        return strict(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return strict(o.item())
    raise TypeError(f"not JSON: {type(o).__name__}")


def dumps(doc: Any, indent: int | None = None, sort_keys: bool = False) -> str:
    return json.dumps(strict(doc), indent=indent, allow_nan=False, sort_keys=sort_keys)
