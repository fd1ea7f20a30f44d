"""Inputs that used to hang, be refused for no reason, or be dropped without an answer
(issue 26): each is refused at once with one message (exit 2), or answered."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from scenario_util import ROOT, example_doc, write
from shared import json_out
from shared.scenario import load_scenario
from shared.switching import CommandRefused, check_graph_name, parse_switch_command


def cornet(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_a_fifo_as_the_scenario_is_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    for cmd in ("simulate", "design", "certify"):
        r = cornet(cmd, fifo, timeout=20)          # it blocked for ever before
        assert r.returncode == 2 and "is a FIFO, expected a regular file" in r.stderr, (cmd, r.stderr)
        assert "Traceback" not in r.stderr


@pytest.mark.parametrize("value", ["nan", "inf", "-5", "0"])
def test_switch_timeout_must_be_positive_and_finite(value):
    r = cornet("switch", "g2", "--fleet", "nobody", "--timeout", value)
    assert r.returncode == 2 and "--timeout" in r.stderr and "finite number" in r.stderr, r.stderr


@pytest.mark.parametrize("name, why", [("", "empty"), ("g" * 10_000, "characters"), ("g\x01", "unprintable"),
                                       ("g 2", "white space")])
def test_switch_refuses_a_name_no_graph_can_have_before_sending(name, why):
    assert why in check_graph_name(name)
    r = cornet("switch", name, "--fleet", "nobody", "--timeout", "0.5")
    assert r.returncode == 2 and why in r.stderr and "no coordinator answered" not in r.stderr, r.stderr


def test_switch_commands_are_refused_with_their_id_so_the_sender_is_answered():
    for data, cid in ((b'{"graph": "", "id": "a1"}', "a1"), (b'{"graph": 5, "id": 7}', 7),
                      ('{"graph": "g\\u0000", "id": "x"}'.encode(), "x")):
        with pytest.raises(CommandRefused) as ei:
            parse_switch_command(data)
        assert ei.value.cid == cid, data
    for data in (b"\xff\xfe", b"{not json", b"x" * 5000, b'{"graph": "g1", "id": 1e400}'):
        with pytest.raises(CommandRefused) as ei:      # nothing to answer to: counted and logged
            parse_switch_command(data)
        assert ei.value.cid is None
    assert parse_switch_command(b'{"graph": "g2", "id": "abc"}') == ("g2", "abc")
    assert parse_switch_command(b"g3") == ("g3", None)


@pytest.mark.parametrize("extra", [{}, {"dwell_min": 0}, {"dwell_min": 0.5}])
def test_live_switching_without_dwell_min_or_with_zero_is_accepted(tmp_path, extra):
    d = example_doc(1)
    d["switching"] = {"kind": "live", "initial": "g1", **extra}
    sc = load_scenario(write(tmp_path, d))
    assert sc.switching.kind == "live" and sc.switching.dwell_min == extra.get("dwell_min", 0.0)


def test_every_json_document_is_strict():
    doc = {"a": math.inf, "b": [-math.inf, math.nan, 1.5], "c": np.float64(np.nan), "d": np.arange(3),
           "e": complex(1, math.inf), 4: np.int64(2), "f": (True, None)}
    text = json_out.dumps(doc)
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} written"))
    assert back == {"a": None, "b": [None, None, 1.5], "c": None, "d": [0, 1, 2], "e": [1.0, None], "4": 2,
                    "f": [True, None]}
    with pytest.raises(TypeError):
        json_out.dumps({"x": object()})


def test_simulate_json_is_strict(tmp_path):
    r = cornet("simulate", "scenarios/paper-example-1.toml", "--duration", "1", "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in --json"))


def _timed_refusal(*args):
    import time
    t = time.monotonic()
    r = cornet(*args, timeout=120)
    took = time.monotonic() - t
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    print(f"refused in {took:.2f} s: {r.stderr.strip()[:160]}")
    return r.stderr


def test_inputs_larger_than_the_limits_are_counted_and_refused_before_parsing(tmp_path):
    # a 4,000 x 4,000 matrix: 16 million numbers (took 25 s to parse before it was refused)
    big = tmp_path / "big.toml"
    text = (ROOT / "scenarios" / "paper-example-1.toml").read_text()
    row = "[" + "0," * 3999 + "0],\n"
    big.write_text(text + "\n# padding\n[extra]\nM = [\n" + row * 4000 + "]\n")
    assert "array elements; the limits allow at most" in _timed_refusal("simulate", big)
    # a switching trace of 300,000 rows (under its byte bound; rows are what a schedule keeps)
    trace = tmp_path / "trace.csv"
    trace.write_text("time,graph\n" + "".join(f"{k / 100:.2f},g{1 + k % 3}\n" for k in range(300_000)))
    d = example_doc(1)
    d["switching"] = {"kind": "trace", "file": str(trace)}
    assert "lines; the limit is 200,000 switches" in _timed_refusal("design", write(tmp_path, d))
    trace.write_text("time,graph\n" + "0.0,g1\n" * 1_300_000)        # 9 MB: over the byte bound
    assert "switching trace" in _timed_refusal("design", write(tmp_path, d))
    # a fault plan of 3 MB
    plan = tmp_path / "plan.toml"
    plan.write_text('[[fault]]\nkind = "drop_link"\nfrom = 0\nto = 1\nstart = 1.0\nend = 2.0\n' * 50_000)
    assert "fault plan" in _timed_refusal("run", "scenarios/paper-example-1.toml", "--faults", plan)


@pytest.mark.parametrize("name, what", [("a\nb", "'\\n'"), ("a\x00b", "'\\x00'"), ("n" * 1001, "1001 characters")])
def test_a_scenario_name_with_control_characters_or_too_long_is_refused(tmp_path, name, what):
    from shared.errors import ScenarioError
    d = example_doc(1)
    d["name"] = name
    with pytest.raises(ScenarioError) as ei:
        load_scenario(write(tmp_path, d))
    assert what in str(ei.value)


def test_scenarios_written_back_as_toml_read_back_equal():
    import tomllib
    from shared.toml_out import dumps
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        doc = tomllib.loads(path.read_text())
        assert tomllib.loads(dumps(doc)) == doc, path.name


def test_undecodable_progress_telemetry_and_clock_are_counted_by_the_status_line_and_the_injector():
    import time
    import uuid
    import zenoh
    from zenoh_util import listening_peer
    from coordinator.launch.injector import FaultInjector
    from coordinator.launch.status import FleetStatus
    from shared.design import design_fleet
    from shared.faults import parse_faults
    from shared.keys import FleetKeys
    fd = design_fleet(load_scenario(ROOT / "scenarios" / "paper-example-1.toml"))
    keys = FleetKeys(f"bad{uuid.uuid4().hex[:8]}")
    conf, _ = listening_peer()
    with zenoh.open(conf) as s:
        status = FleetStatus(s, keys, fd, 100)
        inj = FaultInjector(s, keys, parse_faults([], fd.scenario.agent_ids, fd.scenario.dt), 100,
                            fd.scenario.agent_ids, 1, {}, lambda name: None, "lockstep")
        inj.start()          # an empty plan: its thread has nothing to enact
        try:
            for key in (keys.progress(1), keys.telemetry(1), keys.telemetry(0), keys.clock):
                s.put(key, b"\xc1 not msgpack")
            deadline = time.monotonic() + 10
            while (status.invalid < 3 or inj.invalid < 2) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert status.invalid == 3 and inj.invalid == 2, (status.invalid, inj.invalid)
            status.progress = {n: 5 for n in status.expected}
            status.alive = set(status.expected)
            assert "bad samples 3" in status.text()
        finally:
            inj.stop()


@pytest.mark.parametrize("argv", [["router"], ["switch", "g1"]])
def test_commands_that_do_not_use_pki_refuse_it_with_the_reason(argv, tmp_path):
    """A command either honours --pki or refuses it (issue 20): router and switch accepted
    it and ignored it; now exit 2, one line, with what to do instead (cornet plant and cornet
    host honour it: tests/test_trust.py)."""
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", *argv, "--pki", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=30)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and f"--pki is not used by cornet {argv[0]}" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
