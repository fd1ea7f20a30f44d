"""`cornet sweep` and `cornet report` (coordinator/sweep/, coordinator/analysis/report.py; docs/studies.md).

Study files are expanded by pure functions (checked here without running anything); the
runs use a real `distributed.LocalCluster` in a `cornet sweep` process of its own (no mocks),
on Example 1 cut to a few seconds so that each job takes well under a second.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenario_util import SCEN, ROOT, generated_fleet, write
from coordinator.cli import main as cli
from coordinator.sweep.study import MAX_JOBS, MAX_STUDY_BYTES, MAX_STUDY_NUMBERS, apply, expand, job_key, load_study

EX1 = SCEN / "paper-example-1.toml"
ENV = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"}
RUN_TIMEOUT = 120          # s: bound of one `cornet sweep` process (a LocalCluster start on a loaded machine included)


def strict_json(text: str):
    """A document cornet wrote, read as strict JSON (no NaN or Infinity: shared/json_out.py)."""
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} written"))


def study_file(tmp_path: Path, body: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(f'[study]\nscenario = "{EX1}"\n' + body)
    return p


def cornet_bounded(*args, timeout=RUN_TIMEOUT, env=None) -> subprocess.CompletedProcess:
    """`cornet ARGS` in a process group of its own, which is killed whole when the command
    ends or its time is up: a LocalCluster's worker processes (children of the sweep) never
    outlive the test."""
    proc = subprocess.Popen([sys.executable, "-m", "coordinator.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env or ENV, cwd=ROOT, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        out, err = proc.communicate(timeout=10)
        pytest.fail(f"cornet {' '.join(map(str, args[:2]))} did not end within {timeout} s:\n{err}")
    finally:
        _kill_group(proc)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)       # whatever of the group is left (nothing, normally)
    except (ProcessLookupError, PermissionError):
        pass
    if proc.poll() is None:
        proc.wait(10)


def sweep(*args, timeout=RUN_TIMEOUT, env=None) -> subprocess.CompletedProcess:
    return cornet_bounded("sweep", *args, timeout=timeout, env=env)


# --------------------------------------------------------------------------- expansion (pure)
def test_jobs_are_the_union_of_each_grid_product(tmp_path):
    st = load_study(study_file(tmp_path, '[set]\n"time.duration" = 2.0\n'
                               '[[grid]]\n"plant.noise_std" = [1e-4, 1e-3, 1e-2]\n"plant.seed" = {range = [1, 4]}\n'
                               '[[grid]]\nplant.mismatch = [0.01, 0.05]\nplant.seed = [1, 2]\n'))
    assert st.job_count() == 3 * 4 + 2 * 2
    jobs = expand(st)
    assert len(jobs) == 16 and len({j.key for j in jobs}) == 16
    assert st.parameters == ["plant.noise_std", "plant.seed", "plant.mismatch"]
    j = next(j for j in jobs if j.params == {"plant.noise_std": 1e-3, "plant.seed": 3})
    assert j.doc["plant"] == {"noise_std": 1e-3, "seed": 3} and j.doc["time"]["duration"] == 2.0
    base = load_study(study_file(tmp_path, '[[grid]]\n"plant.seed" = [1]\n', "b.toml")).base_doc
    assert "plant" not in base and base["time"]["duration"] == 200.0       # the base document is not changed


def test_job_key_is_a_hash_of_the_content_not_of_the_order():
    a = {"name": "x", "time": {"dt": 0.01, "duration": 1.0}}
    b = {"time": {"duration": 1.0, "dt": 0.01}, "name": "x"}
    s = {"job": "simulate"}
    assert job_key(a, s) == job_key(b, s)
    assert job_key(a, s) != job_key({**a, "time": {"dt": 0.01, "duration": 2.0}}, s)
    assert job_key(a, s) != job_key(a, {"job": "certify"})


def test_samples_are_reproducible_and_draw_i_does_not_depend_on_n(tmp_path):
    body = '[[sample]]\nn = {n}\nseed = 7\n"observer.eps" = {{uniform = [0.1, 0.3]}}\n"plant.seed" = {{integers = [1, 9]}}\n'
    ten = expand(load_study(study_file(tmp_path, body.format(n=10), "a.toml")))
    five = expand(load_study(study_file(tmp_path, body.format(n=5), "b.toml")))
    assert [j.params for j in ten[:5]] == [j.params for j in five]
    eps = [j.params["observer.eps"] for j in ten]
    assert all(0.1 <= e <= 0.3 for e in eps) and len(set(eps)) == 10
    assert all(1 <= j.params["plant.seed"] <= 9 and isinstance(j.params["plant.seed"], int) for j in ten)


def test_graph_scale_multiplies_every_edge_weight():
    doc = {"graph": [{"name": "g1", "edges": [[0, 1], [1, 2, 0.5]]}, {"name": "g2", "adjacency": [[0, 0], [2, 0]]}]}
    out = apply(doc, {"graph.scale": 3.0})
    assert out["graph"][0]["edges"] == [[0, 1, 3.0], [1, 2, 1.5]] and out["graph"][1]["adjacency"] == [[0, 0], [6, 0]]
    one = apply(doc, {"graph.g2.scale": 0.5})
    assert one["graph"][0] == doc["graph"][0] and one["graph"][1]["adjacency"] == [[0, 0], [1.0, 0]]
    assert doc["graph"][0]["edges"] == [[0, 1], [1, 2, 0.5]]                  # not changed in place


def test_summary_statistics_of_one_value_leave_nan_apart():
    from coordinator.sweep.results import stats
    s = stats([3.0, 1.0, 2.0, float("nan"), None], "tail_abs_e")
    assert (s["n"], s["n_nan"], s["mean"], s["median"], s["min"], s["max"], s["worst"]) == (3, 1, 2.0, 2.0, 1.0, 3.0, 3.0)
    half = 4.302652729749464 / 3 ** 0.5           # t(0.975, 2 degrees of freedom) = 4.3026527297494..., s = 1
    assert s["ci95"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-12)
    assert stats([True, False, True], "converges")["worst"] == 0.0      # converges: the smallest is the worst
    assert stats([5.0], "tail_abs_e")["ci95"] is None                   # one job: no interval


BAD = {
    "unknown parameter": ('[[grid]]\n"plant.nosie_std" = [1e-3]\n', "unknown parameter 'plant.nosie_std'"),
    "wrong value type": ('[[grid]]\n"plant.noise_std" = ["1e-3"]\n', "plant.noise_std = '1e-3' (string): expected a finite number"),
    "empty list": ('[[grid]]\n"plant.seed" = []\n', "has no values: an empty grid gives no jobs"),
    "empty grid": ('[[grid]]\n', "[[grid]] 1 is empty"),
    "no parameters": ('', "the study varies nothing"),
    "1e9 jobs": ('[[grid]]\n"plant.seed" = {range = [1, 100000]}\n"switching.seed" = {range = [1, 10000]}\n',
                 "the study expands to 1,000,000,000 jobs"),
    "unknown metric": ('metrics = ["tail_e"]\n[[grid]]\n"plant.seed" = [1]\n', "[study] metrics: unknown ['tail_e']"),
    "a value the scenario refuses": ('[[grid]]\n"observer.eps" = [0.2, 2.0]\n',
                                     "grid 1, job 2 (observer.eps = 2.0): [observer] eps = 2 is outside (0, 1]"),
    "TOML syntax": ('[[grid]\n', "at line 3, column 7"),
    "a fault plan the fault parser refuses": ('[[grid]]\nfault = [[{kind = "drop_link", from = 0, to = 99, start = 1.0, '
                                              'end = 2.0}]]\n', "[[fault]]: fault 1: to = 99 (integer) must be one of [1, 2, 3]"),
    "NaN as a value": ('[[grid]]\n"plant.noise_std" = [nan]\n', "plant.noise_std = nan (float): expected a finite number"),
    "too many array elements": ('[[grid]]\n"plant.seed" = [' + "1," * (MAX_STUDY_NUMBERS + 1) + '1]\n',
                                f"array elements; the limits allow at most {MAX_STUDY_NUMBERS:,}"),
    "too large a file": ("#" * MAX_STUDY_BYTES + '\n[[grid]]\n"plant.seed" = [1]\n',
                         f"bytes; the limit is {MAX_STUDY_BYTES:,} bytes"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_study_file_exits_2_with_one_message_before_any_work(tmp_path, capsys, case):
    body, expected = BAD[case]
    p = study_file(tmp_path, body)
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr()
    assert err.out == ""                                   # not even the size: nothing was accepted
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cornet sweep: error: ") and expected in lines[0], lines
    assert not out.exists()                                # no job file, no result
    assert MAX_JOBS < 10 ** 9


def _refused(capsys, argv: list, out: Path) -> str:
    assert cli(argv) == 2
    err = capsys.readouterr()
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cornet sweep: error: "), err.err
    return lines[0]


def test_a_fifo_as_the_study_or_a_missing_base_scenario_is_refused_not_waited_on(tmp_path, capsys):
    fifo = tmp_path / "study.toml"
    os.mkfifo(fifo)                                        # open() would block until a writer came
    out = tmp_path / "out"
    assert "is a FIFO, expected a regular file" in _refused(capsys, ["sweep", str(fifo), "--out", str(out)], out)
    p = tmp_path / "s.toml"
    p.write_text(f'[study]\nscenario = "{tmp_path / "nowhere.toml"}"\n[[grid]]\n"plant.seed" = [1]\n')
    assert "base scenario file not found" in _refused(capsys, ["sweep", str(p), "--out", str(out)], out)
    assert not out.exists()


def test_a_result_that_is_not_a_regular_file_is_refused_before_any_work(tmp_path, capsys):
    p = study_file(tmp_path, '[set]\n"time.duration" = 1.0\n[[grid]]\n"plant.seed" = [1, 2]\n')
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    os.mkfifo(out / "results" / f"{expand(load_study(p))[1].key}.json")
    msg = _refused(capsys, ["sweep", str(p), "--out", str(out), "--serial"], out)
    assert "result file" in msg and "is a FIFO" in msg and "remove it" in msg
    assert sorted(f.name for f in out.iterdir()) == ["results"]           # no job file, no table


def test_size_is_printed_first_and_dry_run_runs_nothing(tmp_path, capsys):
    p = study_file(tmp_path, '[set]\n"time.duration" = 2.0\n[[grid]]\n"plant.noise_std" = [1e-4, 1e-3]\n'
                             '"plant.seed" = {range = [1, 3]}\n')
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out), "--dry-run", "--workers", "2"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("study study: 6 simulate jobs (6 (grid 1)); 0 already finished; estimated ~")
    assert "on 2 worker(s); disk ~" in first and not out.exists()


# --------------------------------------------------------------------------- runs on a real LocalCluster
def _by_hand(cmd: str, job_toml: str, *extra) -> dict:
    r = subprocess.run([sys.executable, "-m", "coordinator.cli", cmd, job_toml, "--json", *extra], capture_output=True,
                       text=True, timeout=60, env=ENV, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return strict_json(r.stdout)


def test_sweep_on_a_local_cluster_equals_cornet_simulate_run_by_hand(tmp_path):
    import pyarrow.parquet as pq
    p = study_file(tmp_path, 'name = "eq"\n[set]\n"time.duration" = 3.0\n'
                             '[[grid]]\n"plant.noise_std" = [0.0, 1e-3]\n"plant.seed" = [1, 2]\n'
                             '[[grid]]\n"plant.mismatch" = [0.02]\n"plant.seed" = [1]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    doc = strict_json(r.stdout)
    assert doc["ran"] == 5 and doc["skipped_finished"] == 0 and r.stderr.startswith("study eq: 5 simulate jobs")
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [row["plant.noise_std"] for row in table] == [0.0, 0.0, 1e-3, 1e-3, None]
    # a sample: the fused path (noise 0), the per-agent path (noise), a mismatched plant
    for row in (table[0], table[3], table[4]):
        res = strict_json((out / "results" / f"{row['key']}.json").read_text())
        hand = _by_hand("simulate", res["scenario_file"])
        hand.pop("wall_time_s")
        assert res["simulate"] == hand                      # the whole document, every float exactly
        agents = hand["agents"].values()
        assert row["tail_abs_e"] == max(a["max_abs_e_tail"] for a in agents)
        assert row["final_abs_e"] == max(a["final_abs_e"] for a in agents)
        assert row["peak_abs_u"] == max(a["peak_abs_u"] for a in agents)
        assert row["ripple"] == hand["inter_sample_ripple"]
        assert row["cert_decay_rate"] == hand["certificate"]["decay_rate"]
    assert (out / "results.csv").read_text().count("\n") == 6            # header + 5 rows
    summary = strict_json((out / "summary.json").read_text())["summary"]
    noise = summary["by_parameter"]["plant.noise_std"]
    assert [g["value"] for g in noise] == [0.0, 1e-3] and [g["jobs"] for g in noise] == [2, 2]
    assert noise[1]["tail_abs_e"]["worst"] == max(table[2]["tail_abs_e"], table[3]["tail_abs_e"])


def test_fault_plans_as_a_parameter_equal_cornet_simulate_of_the_job_run_by_hand(tmp_path):
    drop = '{kind = "drop_link", from = 0, to = 1, start = 1.0, end = 2.0}'
    p = study_file(tmp_path, f'[set]\n"time.duration" = 3.0\n[[grid]]\nfault = [[], [{drop}]]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--serial", "--quiet", "--json")        # the same job code as a Dask task
    assert r.returncode == 0, r.stderr
    results = [strict_json(f.read_text()) for f in sorted((out / "results").glob("*.json"))]
    assert sorted(len(res["params"]["fault"]) for res in results) == [0, 1]
    for res in results:
        hand = _by_hand("simulate", res["scenario_file"])
        hand.pop("wall_time_s")
        assert res["simulate"] == hand                      # the plan simulated as cornet simulate does
    faulty = next(res for res in results if res["params"]["fault"])
    assert faulty["simulate"]["path"] == "agent" and faulty["simulate"]["faults"]["plan"][0]["exact"]
    clean = next(res for res in results if not res["params"]["fault"])
    assert faulty["metrics"]["tail_abs_e"] != clean["metrics"]["tail_abs_e"]   # the dropped link changed the run


def test_certify_jobs_equal_cornet_certify_run_by_hand(tmp_path):
    p = study_file(tmp_path, 'job = "certify"\n[[grid]]\n"observer.eps" = [0.15, 0.2]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--serial", "--json")       # the same job code as a Dask task (run_chunk)
    assert r.returncode == 0, r.stderr
    results = sorted((out / "results").glob("*.json"))
    assert len(results) == 2
    for f in results:
        res = strict_json(f.read_text())
        hand = _by_hand("certify", res["scenario_file"], "--samples", "20")
        assert res["certify"] == hand
        assert res["metrics"]["decay_rate"] == hand["fixed_step"]["exact"]["decay_rate"]
        assert res["metrics"]["sampled_rate_mean"] is None     # NaN (a periodic signal samples no members): null


def test_a_killed_workers_job_is_retried(tmp_path):
    marker = tmp_path / "exited-once"
    p = study_file(tmp_path, '[set]\n"time.duration" = 1.0\n'
                             '[[grid]]\n"plant.adapter" = ["sim", "plant_adapters_for_tests:exit_once"]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--workers", "2", "--json", env={**ENV, "CORNET_TEST_EXIT_MARKER": str(marker)})
    assert r.returncode == 0, r.stderr
    assert marker.exists()                                 # the first attempt ended its worker process
    dead = int(marker.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(dead, 0)
    doc = strict_json(r.stdout)
    assert doc["ran"] == 2 and doc["summary"]["ok"] == 2   # and the job was run again, to the end


def _sigint_default():
    # Ctrl-C as a terminal delivers it: a test run started in the background by a shell without
    # job control (CI) inherits SIGINT ignored, and Python keeps an ignored SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_an_interrupted_study_rerun_finishes_only_the_missing_jobs(tmp_path):
    # jobs of 2,000 steps (~0.1-0.2 s each, chunks of 3 on one worker thread): the interrupt
    # comes while chunks remain
    p = study_file(tmp_path, 'name = "int"\n[set]\n"time.duration" = 20.0\n'
                             '[[grid]]\n"plant.noise_std" = [1e-3]\n"plant.seed" = {range = [1, 12]}\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "sweep", str(p), "--out", str(out),
                             "--workers", "1", "--quiet"], env=ENV, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_sigint_default)
    try:
        deadline = time.monotonic() + RUN_TIMEOUT
        finished = lambda: len(list((out / "results").glob("*.json"))) if (out / "results").is_dir() else 0
        while time.monotonic() < deadline and finished() < 2 and proc.poll() is None:
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        _kill_group(proc)                                  # the worker too, if the sweep left it
    assert proc.returncode == 130, err
    first = {f.name: f.read_bytes() for f in (out / "results").glob("*.json")}
    assert 2 <= len(first) < 12, f"{len(first)} jobs finished before SIGINT"
    assert f"interrupted: {len(first)} of 12 jobs finished" in err
    r = sweep(p, "--out", out, "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    doc = strict_json(r.stdout)
    assert (doc["ran"], doc["skipped_finished"]) == (12 - len(first), len(first))
    assert f"{len(first)} already finished" in r.stderr
    assert all((out / "results" / n).read_bytes() == b for n, b in first.items())   # not run again
    assert len(list((out / "results").glob("*.json"))) == 12


# --------------------------------------------------------------------------- cornet report
def test_report_reads_a_study_and_its_recordings_served_as_one_rerun_dataset(tmp_path):
    p = study_file(tmp_path, 'name = "rec"\nrecord = true\n[set]\n"time.duration" = 8.0\n'
                             '[[grid]]\n"plant.noise_std" = [0.0, 1e-3]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--serial", "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    results = {f.stem: strict_json(f.read_text()) for f in (out / "results").glob("*.json")}
    assert sorted(f.stem for f in (out / "recordings").glob("*.rrd")) == sorted(results)
    rep = cornet_bounded("report", out, out / "recordings", "--json", "--out", tmp_path / "report")
    assert rep.returncode == 0, rep.stderr
    rows = strict_json(rep.stdout)["rows"]
    assert [row["kind"] for row in rows] == ["study", "recording", "recording"]
    final = [res["metrics"]["final_abs_e"] for res in results.values()]
    assert rows[0]["jobs"] == 2 and rows[0]["final_abs_e_worst"] == max(final)
    assert rows[0]["final_abs_e"] == pytest.approx(sum(final) / 2, rel=1e-15)   # numpy's mean of two: one rounding
    for row in rows[1:]:
        res = results[Path(row["source"]).stem]
        # the recording's e series, read back through the dataset query, are the simulation's floats
        assert row["final_abs_e"] == res["metrics"]["final_abs_e"]
        assert row["tail_abs_e"] == res["metrics"]["tail_abs_e"]
        # the fit's dt comes from the recorded timestamps (integer nanoseconds): equal to ~1e-9 at most
        assert row["decay_rate"] == pytest.approx(res["metrics"]["decay_rate"], rel=1e-9)
        assert row["plant_noise_std"] == res["params"]["plant.noise_std"] and row["group"] == "grid 1"  # properties
    written = strict_json((tmp_path / "report" / "report.json").read_text())["rows"]
    assert [w["source"] for w in written] == [row["source"] for row in rows]
    assert (tmp_path / "report" / "report.csv").read_text().count("\n") == 4 and (tmp_path / "report" / "fig-report.png").is_file()


def test_run_jobs_are_lockstep_fleets_equal_to_cornet_simulate_of_the_job_files(tmp_path):
    """job = "run": each job a whole lockstep `cornet run` (a process per node, two fleets at
    once on the two workers, each on its own fleet name and ports); lockstep is the simulation
    bit for bit, so every agent's tail, final error and peak input equal `cornet simulate
    --agent-path` of the job's own file exactly (seeded noise included)."""
    p = study_file(tmp_path, 'name = "runs"\njob = "run"\n[set]\n"time.duration" = 4.0\n'
                             '[[grid]]\n"plant.noise_std" = [0.0, 1e-3]\n')
    out = tmp_path / "out"
    r = sweep(p, "--out", out, "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    assert strict_json(r.stdout)["ran"] == 2 and r.stderr.startswith("study runs: 2 run jobs")
    results = [strict_json(f.read_text()) for f in sorted((out / "results").glob("*.json"))]
    assert len(results) == 2
    for res in results:
        assert res["status"] == "ok" and res["run"]["steps"] == 400 and not res["metrics"]["failed"], res
        hand = _by_hand("simulate", res["scenario_file"], "--agent-path")
        for aid, a in hand["agents"].items():
            got = res["run"]["agents"][aid]
            for key in ("max_abs_e_tail", "final_abs_e", "peak_abs_u"):
                assert got[key] == a[key], (aid, key, got[key], a[key])
        assert res["metrics"]["tail_abs_e"] == max(a["max_abs_e_tail"] for a in hand["agents"].values())
    assert results[0]["metrics"]["tail_abs_e"] != results[1]["metrics"]["tail_abs_e"]      # the noise is in


def test_run_jobs_of_a_large_fleet_are_refused_before_any_work(tmp_path, capsys):
    big = write(tmp_path, generated_fleet(21))
    p = tmp_path / "study.toml"
    p.write_text(f'[study]\nscenario = "{big}"\njob = "run"\n[[grid]]\n"plant.seed" = [1]\n')
    out = tmp_path / "out"
    assert cli(["sweep", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "starts a process per agent" in err and "21 agents, at most 20" in err, err
    assert not out.exists()


def test_report_of_run_directories_reads_their_summaries(tmp_path):
    """`cornet report` over two `cornet run --out` directories: one row each, its errors the
    worst agent's of the run's own summary.json, exactly."""
    dirs = []
    for n in (1, 2):
        d = tmp_path / f"run{n}"
        r = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", f"scenarios/paper-example-{n}.toml",
                            "--duration", "3", "--out", str(d)], capture_output=True, text=True, timeout=120,
                           env=ENV, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        dirs.append(d)
    rep = cornet_bounded("report", *dirs, "--json", "--out", tmp_path / "rep")
    assert rep.returncode == 0, rep.stderr
    doc = strict_json(rep.stdout)
    assert [row["kind"] for row in doc["rows"]] == ["run", "run"]
    for row, d in zip(doc["rows"], dirs):
        summ = strict_json((d / "summary.json").read_text())
        assert row["tail_abs_e"] == max(a["max_abs_e_tail"] for a in summ["agents"].values())
        assert row["final_abs_e"] == max(a["final_abs_e"] for a in summ["agents"].values())
    assert {p.name for p in (tmp_path / "rep").iterdir()} >= {"report.json", "report.csv", "fig-report.png"}
