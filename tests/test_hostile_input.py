"""Hostile and careless input: every reader of outside data ends in success or in one
`ScenarioError` (the CLI: one line on stderr, exit 2), never another exception.

Byte-level property tests (hypothesis) per reader: random bytes, truncations of a valid
file, a valid file with one leaf replaced by a value of another type, huge numbers, deep
nesting. Then one test per case of issue 17, through the real command line.
"""
from __future__ import annotations

import copy
import datetime
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenario_util import ROOT, example_doc, example_path, write
from shared.errors import ScenarioError
from shared.toml_out import dumps

# a few thousand cases per reader in a few seconds each: no per-example deadline (the
# machine is shared), a bounded number of examples, no database between runs
FAST = settings(max_examples=700, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
FEW = settings(max_examples=200, deadline=None, database=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

EX1 = example_path(1).read_bytes()
FAULTS = b"""
[[fault]]
kind = "drop_link"
from = 1
to = 2
start = 1.0
end = 2.0

[[fault]]
kind = "kill"
agent = 3
start = 3.0
restart_after = 1.5

[[fault]]
kind = "inject"
agent = 1
start_step = 10
end_step = 20
payloads = ["random", "nan"]
rate = 20
"""


def one_line_error(fn, *args):
    """Run fn; a ScenarioError must be one line that is not empty. Returns the message or None."""
    try:
        fn(*args)
    except ScenarioError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and "Traceback" not in msg, repr(msg)
        return msg
    return None


# --------------------------------------------------------------------------- value strategies
HUGE = st.sampled_from([10 ** 400, -(10 ** 400), 2 ** 63, 1e308, -1e308, 5e-324, float("inf"), float("nan"),
                        float("-inf"), 0, -1, 10 ** 19])
LEAF = st.one_of(
    HUGE, st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30), st.just(""), st.just("../../etc/passwd"), st.just("a\0b"),
    st.lists(st.integers(-3, 3), max_size=4), st.lists(st.lists(st.floats(-2, 2), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    st.just(datetime.datetime(2020, 1, 1)), st.just([[[]]]), st.just([{}]))


def leaf_paths(doc, prefix=()):
    """Every path to a leaf (and to every list and table) of a parsed TOML document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += leaf_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += leaf_paths(v, prefix + (i,))
    return out


def set_path(doc, path, value):
    doc = copy.deepcopy(doc)
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value
    return doc


def toml_text(doc) -> str | None:
    """The document as TOML, or None when toml_out cannot write a value (then the dict is
    tested directly)."""
    try:
        return dumps(doc)
    except TypeError:
        return None


# --------------------------------------------------------------------------- scenario reader
def _load(path):
    from shared.scenario import load_scenario
    return load_scenario(path)


@FAST
@given(data=st.binary(max_size=3000))
def test_scenario_reader_random_bytes_end_in_one_message(tmp_path, data):
    p = tmp_path / "s.toml"
    p.write_bytes(data)
    one_line_error(_load, p)


@FAST
@given(cut=st.integers(0, len(EX1)), flip=st.integers(0, 255), pos=st.integers(0, len(EX1) - 1),
       do_flip=st.booleans())
def test_scenario_reader_truncated_or_byte_flipped_file(tmp_path, cut, flip, pos, do_flip):
    data = bytearray(EX1[:cut])
    if do_flip and pos < len(data):
        data[pos] = flip
    p = tmp_path / "s.toml"
    p.write_bytes(bytes(data))
    one_line_error(_load, p)


_EX_DOCS = {n: example_doc(n) for n in (1, 2, 3)}
_EX_PATHS = {n: leaf_paths(d) for n, d in _EX_DOCS.items()}


@FAST
@given(n=st.sampled_from([1, 2, 3]), idx=st.integers(0, 10 ** 6), value=LEAF)
def test_scenario_reader_one_leaf_of_another_type(tmp_path, n, idx, value):
    from shared.scenario import parse_scenario
    doc, paths = _EX_DOCS[n], _EX_PATHS[n]
    mutated = set_path(doc, paths[idx % len(paths)], value)
    one_line_error(parse_scenario, mutated, "mutated")          # the typed boundary itself
    text = toml_text(mutated)
    if text is not None:                                       # and through the file reader
        p = tmp_path / "s.toml"
        p.write_bytes(text.encode("utf-8", "surrogatepass"))
        one_line_error(_load, p)


@pytest.mark.parametrize("depth", [10, 999, 5000])
def test_scenario_reader_deep_nesting(tmp_path, depth):
    p = tmp_path / "deep.toml"
    p.write_text("name = 'x'\nA = " + "[" * depth + "]" * depth + "\n")
    assert one_line_error(_load, p)


def test_scenario_reader_enormous_file_refused_before_reading(tmp_path):
    p = tmp_path / "big.toml"
    with open(p, "wb") as fh:
        fh.truncate(65 * 1024 * 1024)        # sparse: 65 MiB (> the 64 MiB limit) of NULs on no disk at all
    msg = one_line_error(_load, p)
    assert "limit" in msg and str(p) in msg


def test_toml_error_names_the_line(tmp_path):
    text = EX1.decode().replace("theta = 0.1", "theta = = 0.1")
    line = next(i for i, s in enumerate(text.splitlines(), 1) if "theta = =" in s)
    msg = one_line_error(_load, write_text(tmp_path, text))
    assert f"line {line}" in msg, msg


def write_text(tmp_path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# --------------------------------------------------------------------------- fault plan reader
def _load_faults(path):
    from coordinator.runtime.faults import load_fault_file
    return load_fault_file(str(path), [1, 2, 3], 0.01)


_FAULT_DOC = tomllib.loads(FAULTS.decode())
_FAULT_PATHS = leaf_paths(_FAULT_DOC)


@FAST
@given(data=st.binary(max_size=2000))
def test_fault_reader_random_bytes(tmp_path, data):
    p = tmp_path / "f.toml"
    p.write_bytes(data)
    one_line_error(_load_faults, p)


@FAST
@given(cut=st.integers(0, len(FAULTS)))
def test_fault_reader_truncated(tmp_path, cut):
    p = tmp_path / "f.toml"
    p.write_bytes(FAULTS[:cut])
    one_line_error(_load_faults, p)


@FAST
@given(idx=st.integers(0, 10 ** 6), value=LEAF)
def test_fault_reader_one_leaf_of_another_type(idx, value):
    from shared.faults import parse_faults
    mutated = set_path(_FAULT_DOC, _FAULT_PATHS[idx % len(_FAULT_PATHS)], value)
    one_line_error(parse_faults, mutated.get("fault"), [1, 2, 3], 0.01)


# --------------------------------------------------------------------------- bundle reader
def _bundles():
    from shared.bundle import to_bytes
    from shared.design import design_fleet
    from shared.scenario import load_scenario
    fd = design_fleet(load_scenario(example_path(2)))
    return [to_bytes(b) for b in fd.agents.values()] + [to_bytes(fd.leader)]


_BUNDLES = _bundles()


def _decode_bundle(data):
    """What every bundle consumer does: from_bytes, its BundleError reported as one line."""
    from shared.bundle import BundleError, from_bytes
    try:
        return from_bytes(data)
    except BundleError as exc:
        raise ScenarioError(f"bundle does not decode: {exc}") from None


@FAST
@given(data=st.binary(max_size=4000))
def test_bundle_reader_random_bytes(data):
    one_line_error(_decode_bundle, data)


@FAST
@given(which=st.integers(0, len(_BUNDLES) - 1), cut=st.floats(0, 1), pos=st.floats(0, 1),
       byte=st.integers(0, 255), flip=st.booleans())
def test_bundle_reader_truncated_or_flipped(which, cut, pos, byte, flip):
    data = bytearray(_BUNDLES[which])
    data = data[: int(cut * len(data))]
    if flip and data:
        data[int(pos * (len(data) - 1))] = byte
    one_line_error(_decode_bundle, bytes(data))


@FAST
@given(which=st.integers(0, len(_BUNDLES) - 1), idx=st.integers(0, 10 ** 6),
       value=st.one_of(LEAF, st.binary(max_size=40), st.just({"__nd__": True, "shape": [-1], "data": b"\0" * 8}),
                       st.just({"__nd__": True, "shape": [10 ** 30], "data": b""}), st.none()))
def test_bundle_reader_one_field_of_another_type(which, idx, value):
    import msgpack
    doc = msgpack.unpackb(_BUNDLES[which], raw=False)
    paths = [p for p in leaf_paths(doc) if p[-1] not in ("__nd__",)]
    try:
        data = msgpack.packb(set_path(doc, paths[idx % len(paths)], value), use_bin_type=True)
    except (OverflowError, TypeError, ValueError):
        return                                # not representable in msgpack: cannot arrive
    one_line_error(_decode_bundle, data)


def test_bundle_round_trip_still_exact():
    from shared.bundle import from_bytes, to_bytes
    for data in _BUNDLES:
        assert to_bytes(from_bytes(data)) == data


def test_bundle_file_reader_names_the_file(tmp_path):
    from agent.process import load_bundle_file
    p = tmp_path / "agent-1.bundle"
    p.write_bytes(b"\x93\x01\x02")
    msg = one_line_error(load_bundle_file, str(p))
    assert str(p) in msg


# --------------------------------------------------------------------------- checkpoint reader
def _ckpt():
    from agent.checkpoint import Checkpoint, encode
    return encode(Checkpoint(41, np.arange(3.0), np.ones(1), np.array([0.5]), np.arange(6.0), 42))


def _decode_ckpt(data):
    from agent.checkpoint import CheckpointError, decode
    try:
        return decode(data, {"x": (3,), "w": (1,), "u": (1,), "z": (6,)})
    except CheckpointError as exc:
        raise ScenarioError(str(exc)) from None


@FAST
@given(data=st.one_of(st.binary(max_size=300), st.integers(0, 200).map(lambda c: _ckpt()[:c])))
def test_checkpoint_reader_random_and_truncated(data):
    one_line_error(_decode_ckpt, data)


@FAST
@given(idx=st.integers(0, 6), value=st.one_of(LEAF, st.binary(max_size=64), st.none()))
def test_checkpoint_reader_one_item_of_another_type(idx, value):
    import msgpack
    doc = msgpack.unpackb(_ckpt())
    doc[idx] = value
    try:
        data = msgpack.packb(doc)
    except (OverflowError, TypeError, ValueError):
        return
    one_line_error(_decode_ckpt, data)


def test_checkpoint_round_trip():
    ck = _decode_ckpt(_ckpt())
    assert ck.step == 41 and ck.z_step == 42 and np.array_equal(ck.z, np.arange(6.0))


# --------------------------------------------------------------------------- zenoh config and --cfg
def _zenoh_conf(path=None, cfg=()):
    import argparse

    from agent.zenoh_io import add_zenoh_args, make_config
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    argv = (["-c", str(path)] if path else []) + [x for c in cfg for x in ("--cfg", c)]
    return make_config(p.parse_args(argv))


GOOD_JSON5 = b'{ mode: "peer", scouting: { multicast: { enabled: false } }, listen: { endpoints: ["tcp/127.0.0.1:0"] } }'


@FEW
@given(data=st.one_of(st.binary(max_size=400), st.integers(0, len(GOOD_JSON5)).map(lambda c: GOOD_JSON5[:c])))
def test_zenoh_config_file_random_or_truncated(tmp_path, data):
    p = tmp_path / "z.json5"
    p.write_bytes(data)
    msg = one_line_error(_zenoh_conf, p)
    assert msg is None or (".rs:" not in msg and ".cargo" not in msg), msg


@FEW
@given(key=st.sampled_from(["mode", "transport/link/tx/lease", "connect/endpoints", "scouting/multicast/enabled",
                            "no/such/key", ""]),
       value=st.one_of(st.text(max_size=30), st.sampled_from(["1e400", "{{{", "[1,", '"banana"', "null", "[5]"])))
def test_zenoh_cfg_values(key, value):
    msg = one_line_error(_zenoh_conf, None, [f"{key}:{value}"])
    assert msg is None or (".rs:" not in msg and ".cargo" not in msg and len(msg) < 500), msg


def test_zenoh_config_error_is_short_and_names_the_line(tmp_path):
    p = tmp_path / "bad.json5"
    p.write_text('{ mode: "peer",\n  listen: { endpoints: [ 5 ] } }')
    msg = one_line_error(_zenoh_conf, p)
    assert msg.startswith(f"zenoh config {p}: line 2") and "expected a string" in msg, msg
    msg = one_line_error(_zenoh_conf, None, ['mode:"banana"'])
    assert msg.startswith("--cfg") and "expected one of" in msg and "/root" not in msg, msg


# --------------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["/", "..", "../../escape", "/abs/path", "a\0b", "x" * 10_000, "Ωμέγα/名前",
                                  ".hidden", "-rf", "", " ", "a..b", "con:1", "\n", "a/" * 40, "ok-name_1.0"])
def test_safe_name_is_one_bounded_component(name):
    from shared.names import MAX_NAME, run_id, safe_name
    s = safe_name(name)
    assert 0 < len(s) <= MAX_NAME
    assert all(c.isascii() and (c.isalnum() or c in "._-") for c in s), s
    assert s not in (".", "..") and not s.startswith((".", "-")) and ".." not in s
    assert Path(s).name == s and len(Path(s).parts) == 1
    rid = run_id(name)
    assert Path(rid).name == rid and len(rid) <= 48 + 1 + 8


@FAST
@given(a=st.text(max_size=80), b=st.text(max_size=80))
def test_safe_name_distinct_names_stay_distinct(a, b):
    from shared.names import safe_name
    sa, sb = safe_name(a), safe_name(b)
    assert Path(sa).name == sa and 0 < len(sa) <= 64
    # names that sanitising changed carry a hash of the original: no collision short of SHA-256's
    if a != b:
        assert sa != sb


def test_safe_name_keeps_safe_names():
    from shared.names import bundle_file, safe_name
    assert safe_name("paper-example-1") == "paper-example-1"
    assert bundle_file(0) == "leader.bundle" and bundle_file(7) == "agent-7.bundle"


# --------------------------------------------------------------------------- the cases, end to end
def cli(*argv, cwd=None, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "coordinator.cli", *map(str, argv)], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def cli_in(*argv):
    """The same command line in this process (coordinator.cli.main): fast, for the cases
    that are refused before any work. Returns what `cli` returns."""
    import contextlib
    import io
    from types import SimpleNamespace

    from coordinator.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def assert_refused(r, *needles):
    """Exit 2, one line on stderr, no traceback, nothing on stdout."""
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def test_non_utf8_scenario_is_refused_with_line(tmp_path):
    p = tmp_path / "s.toml"
    p.write_bytes(EX1.replace(b"paper-example-1", b"paper-\xe9xample"))
    line = EX1.split(b"paper-example-1")[0].count(b"\n") + 1
    assert_refused(cli("design", p, "--bundle", tmp_path / "out"), "not UTF-8", f"line {line}")
    assert not (tmp_path / "out").exists()


def test_non_utf8_fault_plan_is_refused_before_anything_starts(tmp_path):
    f = tmp_path / "f.toml"
    f.write_bytes(b'[[fault]]\nkind = "drop_link" # \xff\xfe\n')
    r = cli_in("run", example_path(1), "--faults", f, "--out", tmp_path / "out")
    assert_refused(r, "fault plan", "not UTF-8")
    assert not (tmp_path / "out").exists()


def test_duration_shorter_than_one_step(tmp_path):
    doc = example_doc(1)
    doc["time"]["duration"] = 0.004              # dt = 0.01
    assert_refused(cli_in("simulate", write(tmp_path, doc)), "shorter than one step")
    assert_refused(cli_in("simulate", example_path(1), "--duration", "0.001"), "shorter than one step")


def test_enormous_duration_is_refused_saying_what_fits():
    msg = assert_refused(cli_in("simulate", example_path(1), "--duration", "1e12"))
    assert "limit" in msg and "fit" in msg, msg
    msg = assert_refused(cli_in("simulate", example_path(1), "--duration", "1e9"), "CORNET_MAX_MEMORY_MB")
    assert "at most" in msg and "steps" in msg, msg


def test_fault_end_1e308_is_refused(tmp_path):
    f = tmp_path / "f.toml"
    f.write_text('[[fault]]\nkind = "drop_link"\nfrom = 1\nto = 2\nstart = 1.0\nend = 1e308\n')
    r = cli_in("run", example_path(1), "--faults", f, "--out", tmp_path / "out")
    assert_refused(r, "end = 1e+308", "leave `end` out")
    assert not (tmp_path / "out").exists()


def test_scenario_name_never_chooses_where_outputs_go(tmp_path):
    """A name with /../../ (and NUL-free but hostile characters) writes only under runs/."""
    doc = example_doc(1)
    doc["name"] = "x/../../escaped/../../../tmp/evil"
    doc["time"]["duration"] = 0.3
    work = tmp_path / "a" / "b" / "work"
    work.mkdir(parents=True)
    scen = write(tmp_path, doc, "hostile.toml")
    r = cli("run", scen, cwd=work, timeout=150)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = list((work / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("x-escaped-tmp-evil-"), runs
    assert {p.name for p in runs[0].iterdir()} >= {"summary.json", "run.rrd", "trajectories.npz"}
    # nothing anywhere else under tmp_path but the scenario, the work dir and what is in runs/
    others = [p for p in tmp_path.rglob("*") if not (p == scen or work in p.parents or p == work
                                                      or p in work.parents)]
    assert others == [], others


def test_bad_recording_options_refused_before_work(tmp_path):
    assert_refused(cli_in("simulate", example_path(1), "--record-every", "0", "--rrd", tmp_path / "r.rrd"),
                   "--record-every")
    assert_refused(cli_in("simulate", example_path(1), "--rotate-mb", "nan", "--rrd", tmp_path / "r.rrd"),
                   "--rotate-mb")
    assert not (tmp_path / "r.rrd").exists()


# --------------------------------------------------------------------------- every CLI option
OPTIONS = ["--dt", "--duration", "--delay", "--discretization", "--eps", "--json", "--bundle", "--plot", "--rrd",
           "--record-every", "--rotate-mb", "--rotate-seconds", "--batch-steps", "--serve-port", "--run-id",
           "--window", "--timeout", "--stale", "--lease", "--fault-seed", "--faults", "--mode", "--run-mode", "--fleet",
           "--wait", "--cfg", "-m", "-e", "-l", "-c", "--bundles", "--connect", "--rerun-connect", "--peer", "--bogus"]
VALUES = st.one_of(st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e400", "1e308", "abc", "", "10" * 30,
                                    "../../x", "a\x01b", "Ωμέγα", "2", "0.5", "lockstep"]),
                   st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"),
                           max_size=12))


@FEW
@given(cmd=st.sampled_from(["design", "simulate", "certify", "run", "coordinator"]),
       tokens=st.lists(st.one_of(st.sampled_from(OPTIONS), VALUES), max_size=6))
def test_every_cli_option_error_is_one_line_exit_2(capsys, tmp_path, cmd, tokens):
    from coordinator.cli import main
    if any(t in ("-h", "--help") or t.startswith("--h") for t in tokens):
        return                                   # help is not an error
    missing = str(tmp_path / "no-such-scenario.toml")
    rc = main([cmd, missing, *tokens])
    err = capsys.readouterr().err
    assert rc == 2, (rc, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == [], "an error path wrote something"


def test_unwritable_outputs_refused_before_work(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    assert_refused(cli_in("design", example_path(2), "--bundle", f), "--bundle", "not a directory")
    assert_refused(cli_in("simulate", example_path(2), "--plot", tmp_path), "--plot", "is a directory")
    assert_refused(cli_in("simulate", example_path(2), "--rrd", tmp_path / "no" / "such" / "x.rrd"), "does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_day_long_run_refused_with_the_decimation_that_fits(tmp_path):
    """Example 1 for a day at dt = 10 ms: 8.64 million steps x 352 bytes ~ 2.8 GiB > 2 GiB."""
    r = cli_in("run", example_path(1), "--run-mode", "realtime", "--duration", "86400", "--out", tmp_path / "out")
    assert_refused(r, "--record-every 2 fits")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv,needle", [
    (["agent", "--id", "0"], "--id"),
    (["agent", "--id", "1", "--wait", "nan"], "--wait"),
    (["agent", "--id", "1", "--checkpoint", "/nonexistent-dir/x.ckpt"], "--checkpoint"),
    (["agent", "--id", "1", "--rerun-connect", "somewhere"], "--rerun-connect"),
    (["agent", "--id", "1", "--cfg", 'mode:"banana"'], "expected one of"),
    (["agent", "--id", "1", "--bogus"], "unrecognized"),
    (["leader", "-c", "/nonexistent.json5"], "not found"),
    (["leader", "--fleet", "a/b"], "fleet name"),
])
def test_agent_and_leader_options_one_line_exit_2(capsys, argv, needle):
    from coordinator.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and ".rs:" not in err, err


def test_bundle_file_with_bad_values_names_the_field(tmp_path):
    """A bundle whose Phi holds NaN (e.g. a corrupted copy) is refused naming the field."""
    import msgpack
    doc = msgpack.unpackb(_BUNDLES[0], raw=False)
    data = bytearray(doc["body"]["Phi"]["data"])
    data[:8] = np.array([np.nan]).tobytes()
    doc["body"]["Phi"]["data"] = bytes(data)
    p = tmp_path / "agent-1.bundle"
    p.write_bytes(msgpack.packb(doc, use_bin_type=True))
    from agent.node import load_bundle_file
    msg = one_line_error(load_bundle_file, str(p))
    assert "Phi" in msg and "non-finite" in msg, msg
