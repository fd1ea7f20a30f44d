"""Scenario documents written back as TOML, by tomli-w (the standard library reads TOML
but does not write it): generated fleets for benchmarks and tests, and the files tests
derive from the shipped scenarios. `tomllib.loads(dumps(doc)) == doc` for every document
of TOML's types (tests/test_input_answers.py checks it on the shipped scenarios)."""
from __future__ import annotations

import tomli_w


def dumps(doc: dict) -> str:
    return tomli_w.dumps(doc)
