"""[switching] kinds: parsed and checked at the boundary (one message, exit 2), generated
deterministically on the dt grid, the same signal wherever the scenario is loaded, and
recorded signals (trace CSV) read back exactly."""
import contextlib
import copy
import io
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coordinator.cli import main as cli_main
from shared.errors import ScenarioError
from shared.scenario import parse_scenario
from shared.switching import (SwitchSchedule, decide_live_switch, live_switch_step, parse_switch_command)
from shared.trace import format_trace, parse_trace
from tests.scenario_util import example_doc, write

ROOT = Path(__file__).resolve().parents[1]
GRAPHS = ["g1", "g2", "g3", "g0"]


def cornet(*args):
    """The CLI in this process (what `cornet ARGS` does, without a Python start per case)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli_main([str(a) for a in args])
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def doc_with(switching: dict) -> dict:
    d = example_doc(1)
    d["switching"] = switching
    return d


RANDOM = {"kind": "random", "graphs": GRAPHS, "dwell": [1.0, 3.0], "weights": [1, 1, 1, 0.5], "seed": 4}
MARKOV = {"kind": "markov", "graphs": GRAPHS, "dwell": [1.0, 2.0], "initial": "g2", "seed": 9,
          "P": [[0, 0.5, 0.5, 0], [0, 0, 0.5, 0.5], [0.5, 0, 0, 0.5], [1, 0, 0, 0]]}


def test_each_kind_parses_with_its_keys(tmp_path):
    (tmp_path / "sig.csv").write_text("time,graph\n0,g1\n2.5,g0\n3.0,g2\n")
    kinds = {"random": RANDOM, "markov": MARKOV, "trace": {"kind": "trace", "file": "sig.csv"},
             "live": {"kind": "live", "initial": "g3", "dwell_min": 0.5}}
    for kind, sw in kinds.items():
        sc = parse_scenario(doc_with(sw), source=str(tmp_path / "s.toml"))
        assert sc.switching.kind == kind
    sc = parse_scenario(doc_with(kinds["trace"]), source=str(tmp_path / "s.toml"))
    assert sc.switching.trace == ((0.0, "g1"), (2.5, "g0"), (3.0, "g2"))
    assert parse_scenario(example_doc(1)).switching.kind == "periodic"      # the default, unchanged


BAD = [
    ({**RANDOM, "graphs": ["g1", "nope"]}, "graphs names unknown graph 'nope'"),
    ({**RANDOM, "dwell": [3.0, 1.0]}, "dwell = [3, 1]: the minimum exceeds the maximum"),
    ({**RANDOM, "weights": [1, 1]}, "weights has 2 entries, expected 4"),
    ({**RANDOM, "dwell": [1.005, 2.0]}, "does not divide the [switching] dwell minimum 1.005 s"),
    ({**MARKOV, "P": [[0, 0.5, 0.5, 0], [0, 0, 0.5, 0.4], [0.5, 0, 0, 0.5], [1, 0, 0, 0]]},
     "row 1 of P (graph 'g2') sums to 0.9, not 1"),
    ({**MARKOV, "P": [[0, 1.5, -0.5, 0], [0, 0, 0.5, 0.5], [0.5, 0, 0, 0.5], [1, 0, 0, 0]]}, "P[0][2] = -0.5 is negative"),
    ({**MARKOV, "initial": "g9"}, "initial = 'g9' is an unknown graph"),
    ({"kind": "live", "initial": "g1", "dwell_min": 0.5, "seed": 1}, "unknown key(s) ['seed'] for kind = 'live'"),
    ({"kind": "sometimes"}, "kind = 'sometimes' is not one of"),
]


@pytest.mark.parametrize("sw,message", BAD)
def test_bad_switching_tables_are_refused_with_one_message(sw, message, tmp_path):
    r = cornet("simulate", write(tmp_path, doc_with(sw)), "--duration", "1")
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1                  # one line: the message


@pytest.mark.parametrize("rows,message", [
    ("time,graph\n0,g1\n2.005,g2\n", "time 2.005 (graph 'g2') is not on the dt = 0.01 s grid"),
    ("time,graph\n0,g1\n3,g2\n2,g3\n", "line 4: time 2 is not after the previous row's 3"),
    ("time,graph\n0,g1\n1,gX\n", "line 3: unknown graph 'gX'"),
    ("time,graph\n1,g1\n", "the first row is at time 1; a trace starts at time 0"),
])
def test_bad_traces_are_refused_with_one_message(rows, message, tmp_path):
    (tmp_path / "t.csv").write_text(rows)
    r = cornet("simulate", ROOT / "scenarios/paper-example-1.toml", "--duration", "1",
               "--switching-trace", tmp_path / "t.csv")
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("sw", [RANDOM, MARKOV])
def test_generated_signals_are_a_function_of_the_seed(sw):
    steps = 20000
    a = SwitchSchedule(parse_scenario(doc_with(sw))).switch_steps(steps)
    b = SwitchSchedule(parse_scenario(doc_with(copy.deepcopy(sw)))).switch_steps(steps)
    c = SwitchSchedule(parse_scenario(doc_with({**sw, "seed": sw["seed"] + 1}))).switch_steps(steps)
    assert a == b and a != c
    # every dwell on the grid and within [min, max] (the last interval is cut by the horizon)
    lo, hi = (int(round(x / 0.01)) for x in sw["dwell"])
    gaps = np.diff([k for k, _ in a])
    assert gaps.min() >= lo and gaps.max() <= hi
    if sw["kind"] == "markov":            # only transitions of positive probability
        P = np.array(sw["P"])
        for (_, g), (_, h) in zip(a[:-1], a[1:]):
            assert P[GRAPHS.index(g), GRAPHS.index(h)] > 0


def test_random_weights_are_the_graph_frequencies():
    sch = SwitchSchedule(parse_scenario(doc_with({**RANDOM, "dwell": [0.01, 0.01]})))
    seq = [g for _, g in sch.switch_steps(40000)]
    freq = np.array([seq.count(g) for g in GRAPHS]) / len(seq)
    # 40000 draws: the standard error of a frequency is <= 0.0025, so 0.015 is ~6 sigma
    assert np.allclose(freq, np.array([1, 1, 1, 0.5]) / 3.5, atol=0.015), freq


def test_a_trace_written_and_read_back_is_the_same_signal():
    sch = SwitchSchedule(parse_scenario(doc_with(MARKOV)))
    sw = sch.switch_steps(5000)
    rows = parse_trace(format_trace(sw, 0.01), GRAPHS, "t")
    merged = [sw[0]] + [b for a, b in zip(sw[:-1], sw[1:]) if a[1] != b[1]]
    assert [(int(round(t / 0.01)), g) for t, g in rows] == merged


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_switch_commands_of_any_bytes_are_parsed_or_refused(data):
    try:
        g, _ = parse_switch_command(data)
    except ValueError:
        return
    assert g and g.isprintable() and not any(c.isspace() for c in g)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_trace_text_of_any_content_is_parsed_or_refused_with_a_message(text):
    try:
        rows = parse_trace(text, GRAPHS, "t")
    except ScenarioError as exc:
        assert str(exc).startswith("t")
        return
    assert rows[0][0] == 0.0 and all(a[0] < b[0] for a, b in zip(rows[:-1], rows[1:]))


def test_live_rules_defer_to_the_dwell_time_and_refuse_unknown_graphs():
    assert live_switch_step(120, 100, 50) == 150            # early: deferred to the dwell time
    assert live_switch_step(180, 100, 50) == 180            # after it: at the first announceable step
    d = decide_live_switch("g2", GRAPHS, 110, 120, 100, 50, 1000)
    assert d["accepted"] and d["step"] == 150 and d["deferred"]
    d = decide_live_switch("gX", GRAPHS, 110, 120, 100, 50, 1000)
    assert not d["accepted"] and "unknown graph 'gX'" in d["message"]
    d = decide_live_switch("g2", GRAPHS, 990, 995, 980, 50, 1000)
    assert not d["accepted"] and "after the run's last step 999" in d["message"]
