"""Study files: what to vary, checked once and expanded into jobs (docs/studies.md).

A study names a base scenario, the parameters and their values (a grid) or distributions
(random draws), the job (``simulate``, ``certify``, or ``run``: a lockstep `cornet run` of a
small fleet, every agent a process) and the metrics kept:

    [study]
    scenario = "../scenarios/paper-example-1.toml"   # relative to the study file
    job = "simulate"
    metrics = ["tail_abs_e", "decay_rate"]           # default: every metric of the job

    [set]                                             # the same for every job
    "time.duration" = 50.0

    [[grid]]                                          # the product of its lists
    "plant.noise_std" = [1e-4, 1e-3, 1e-2]
    "plant.seed" = { range = [1, 40] }                # 1, 2, ..., 40

    [[sample]]                                        # n random draws
    n = 50
    seed = 7
    "observer.eps" = { uniform = [0.1, 0.3] }

The jobs are the union of every ``[[grid]]``'s product and every ``[[sample]]``'s draws.
A job is the base scenario's document with its parameters set (`apply`), checked by the
scenario parser like a file of its own; its key is a hash of that document and of the job's
settings (`job_key`), so that a re-run finds what is already done.

Everything here is a pure function of the study document; nothing runs.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coordinator.runtime.faults import load_plan
from shared.errors import ScenarioError
from shared.limits import MAX_SCENARIO_NUMBERS, check_memory
from shared.reader import describe, read_toml
from shared.scenario import Scenario, parse_scenario
from coordinator.sweep.parameters import PARAMS, DISTRIBUTIONS, GRID_SPECS, _check_bool, _check_num_or_auto, _check_number, _num, apply, check_value, known_parameter

MAX_JOBS = 100_000           # jobs of one study (each is checked before any runs: ~0.5 ms apiece)
MAX_STUDY_BYTES = 1024 * 1024        # a study file: its lists of values, not matrices (a 100,000-value
MAX_STUDY_NUMBERS = 200_000          # grid is ~0.8 MB); array elements counted before parsing
FORMAT = 1                   # of the job key: bump when a job's computation changes meaning
JOBS = ("simulate", "certify", "run")
MAX_RUN_AGENTS = 20          # a run job starts a process per agent: small fleets only

# metric -> what it is (docs/studies.md); "worst" is the larger value unless listed in LOWER_IS_WORSE
METRICS = {
    "simulate": {
        "final_abs_e": "max over agents of |e_i| at the last step",
        "tail_abs_e": "max over agents of max |e_i| over the last 10 % of the steps",
        "convergence_time": "the latest agent's first time after which |e_i| < 1e-3 stays (NaN: never)",
        "peak_abs_u": "max over agents of max |u_i|",
        "decay_rate": "fitted decay rate of max_i |e_i(t)| (1/s; coordinator/analysis/certify.py measured_decay_rate)",
        "cert_decay_rate": "the executed design's certificate over one period (1/s; NaN without a period)",
        "diverged": "the run stopped at a non-finite state",
        "ripple": "max |e| between samples over the last 10 % (cornet simulate's inter-sample ripple)",
    },
    "run": {
        "final_abs_e": "max over agents of |e_i| at the last step (the fleet's telemetry)",
        "tail_abs_e": "max over agents of max |e_i| over the last 10 % of the steps",
        "convergence_time": "the latest agent's first time after which |e_i| < 1e-3 stays (NaN: never)",
        "peak_abs_u": "max over agents of max |u_i|",
        "decay_rate": "fitted decay rate of max_i |e_i(t)| (1/s; coordinator/analysis/certify.py measured_decay_rate)",
        "stale": "absent neighbour values, summed over agents",
        "invalid": "invalid samples received, summed over agents",
        "steps_per_s": "lockstep steps per second of the whole fleet",
        "failed": "a child failed or a node died (cornet run's exit status 1)",
    },
    "certify": {
        "converges": "the certificate's verdict (runtime discretization)",
        "rho": "spectral radius of the monodromy over one period (periodic signals)",
        "decay_rate": "certified decay rate (1/s): periodic: exact; a class: the bound over every member",
        "sampled_rate_mean": "a class: the sampled Lyapunov exponent of random members (1/s)",
        "sampled_rate_lo": "a class: its 95 % interval, lower end",
        "sampled_rate_hi": "a class: its 95 % interval, upper end",
    },
}
LOWER_IS_WORSE = {"converges"}


# --------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class Job:
    """One expanded job: its parameters, the scenario document they give, and its key."""
    index: int
    group: str                    # "grid 1", "sample 2"
    params: dict
    doc: dict
    key: str
    job: str
    estimate_s: float = 0.0       # a rough cost (estimate_seconds), for the size printed first


# Cost model of the size estimate (measured on Example 1, 2 loaded cores): the design, and one
# agent-step of the per-agent path (a plant that is not the model: noise, mismatch, ...) or of
# the fused path; a periodic certificate; one sampled member of a class.
DESIGN_S, AGENT_STEP_S, FUSED_AGENT_STEP_S = 0.2, 8e-5, 2e-6
RUN_START_S, RUN_AGENT_STEP_S = 4.0, 7e-5      # a lockstep fleet's start-up; ~5,000 steps/s of 3 agents
CERTIFY_S, SAMPLE_S = 0.5, 0.05


def _per_agent_plant(p) -> bool:
    """A plant that is not the model (coordinator/analysis/simulate.py fused_unavailable's rule, on the
    options, before any design): noise, saturation, a disturbance, mismatch, another adapter."""
    return (p.adapter != "sim" or p.noise_std > 0 or p.u_max is not None or p.input_disturbance is not None
            or p.mismatch > 0)


def estimate_seconds(sc: Scenario, job: str, samples: int) -> float:
    """A rough wall time of one job (the size of a study is printed before it runs)."""
    if job == "certify":
        return CERTIFY_S + (samples * SAMPLE_S if sc.switching.kind in ("random", "markov") else 0.0)
    if job == "run":
        return RUN_START_S + sc.steps * len(sc.agents) * RUN_AGENT_STEP_S
    per_agent = bool(sc.faults) or any(_per_agent_plant(a.plant) for a in sc.agents)
    return DESIGN_S + sc.steps * len(sc.agents) * (AGENT_STEP_S if per_agent else FUSED_AGENT_STEP_S)


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    scenario_path: Path
    job: str
    metrics: tuple[str, ...]
    fixed: dict
    groups: tuple[tuple[str, dict], ...]        # ("grid 1", {param: values}) / ("sample 1", {n, seed, param: dist})
    record: bool = False
    bound: bool = False
    force: bool = False
    samples: int = 20                           # certify: random members of a class
    base_doc: dict = field(default_factory=dict, repr=False)
    graphs: tuple[str, ...] = ()

    @property
    def parameters(self) -> list[str]:
        """Every varied parameter, in the order of first appearance."""
        seen: dict[str, None] = {}
        for label, g in self.groups:
            for k in g:
                if not (label.startswith("sample") and k in ("n", "seed")):
                    seen.setdefault(k, None)
        return list(seen)

    def job_count(self) -> int:
        """Jobs of the study, counted without expanding it."""
        total = 0
        for label, g in self.groups:
            if label.startswith("sample"):
                total += g["n"]
            else:
                total += math.prod(len(v) for v in g.values())
        return total


def _flatten(tbl: dict, prefix: str = "") -> dict:
    """{"plant": {"noise_std": [...]}} (TOML's dotted keys) -> {"plant.noise_std": [...]};
    a table whose keys are a value specification ({range = ...}, {uniform = ...}) is a value."""
    out = {}
    for k, v in tbl.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and v and not (set(v) & set(GRID_SPECS + DISTRIBUTIONS)):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def load_study(path: str | Path) -> Study:
    """Read and check a study file (and its base scenario). One ScenarioError naming the file,
    the table and the key otherwise."""
    p = Path(path)
    doc = read_toml(p, "study file", MAX_STUDY_BYTES,      # a regular file, size, UTF-8, TOML syntax
                    max_numbers=MAX_STUDY_NUMBERS)          # with line and column (shared/reader.py)
    try:
        return parse_study(doc, p)
    except ScenarioError as exc:
        msg = str(exc)
        raise ScenarioError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


def parse_study(doc: dict, path: Path) -> Study:
    known = {"study", "set", "grid", "sample"}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ScenarioError(f"unknown top-level key(s) {unknown}; a study has {sorted(known)}")
    st = doc.get("study")
    if not isinstance(st, dict):
        raise ScenarioError("missing table [study] (scenario = \"FILE.toml\", job = \"simulate\" | \"certify\" | \"run\")")
    st_keys = {"name", "scenario", "job", "metrics", "record", "bound", "force", "samples"}
    bad = sorted(set(st) - st_keys)
    if bad:
        raise ScenarioError(f"[study]: unknown key(s) {bad}; its keys are {sorted(st_keys)}")
    scen = st.get("scenario")
    if not isinstance(scen, str) or not scen:
        raise ScenarioError(f"[study] scenario = {describe(scen)}: expected the path of the base scenario file")
    sp = Path(scen) if Path(scen).is_absolute() else path.parent / scen
    job = st.get("job", "simulate")
    if job not in JOBS:
        raise ScenarioError(f"[study] job = {describe(job)} is not one of {list(JOBS)}")
    metrics = st.get("metrics", list(METRICS[job]))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise ScenarioError(f"[study] metrics = {describe(metrics)}: expected a non-empty array of metric names")
    unknown_m = [m for m in metrics if m not in METRICS[job]]
    if unknown_m:
        raise ScenarioError(f"[study] metrics: unknown {unknown_m} for job = {job!r}; its metrics are {list(METRICS[job])}")
    for key in ("record", "bound", "force"):
        if key in st:
            _check_bool(st[key], f"[study] {key}")
    if st.get("record") and job != "simulate":
        raise ScenarioError("[study] record = true: only simulate jobs are recorded")
    samples = st.get("samples", 20)
    if isinstance(samples, bool) or not isinstance(samples, int) or not 0 <= samples <= 10_000:
        raise ScenarioError(f"[study] samples = {describe(samples)}: expected an integer from 0 to 10000")
    name = st.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"[study] name = {describe(name)}: expected a non-empty string")

    base_doc = read_toml(sp, "base scenario file", max_numbers=MAX_SCENARIO_NUMBERS)   # as cornet simulate reads it
    base = _parse_job_doc(base_doc, sp, "the base scenario")
    graphs = list(base.graphs)

    fixed = _flatten(doc.get("set", {})) if isinstance(doc.get("set", {}), dict) else None
    if fixed is None:
        raise ScenarioError(f"[set] must be a table; found {describe(doc['set'])}")
    for k, v in fixed.items():
        _known(k, graphs, "[set]")
        check_value(k, v, "[set]")

    groups: list[tuple[str, dict]] = []
    for kind in ("grid", "sample"):
        items = doc.get(kind, [])
        if isinstance(items, dict):
            items = [items]
        if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
            raise ScenarioError(f"[[{kind}]] must be tables; found {describe(items)}")
        for n, tbl in enumerate(items, 1):
            where = f"[[{kind}]] {n}"
            groups.append((f"{kind} {n}", _grid(tbl, graphs, where) if kind == "grid" else _sample(tbl, graphs, where)))
    if not groups:
        raise ScenarioError("the study varies nothing: give at least one [[grid]] (lists of values) or [[sample]] "
                            "(n draws of distributions)")
    study = Study(name=name, path=path, scenario_path=sp, job=job, metrics=tuple(metrics), fixed=fixed,
                  groups=tuple(groups), record=bool(st.get("record", False)), bound=bool(st.get("bound", False)),
                  force=bool(st.get("force", False)), samples=samples, base_doc=base_doc, graphs=tuple(graphs))
    n = study.job_count()
    if n > MAX_JOBS:
        sizes = " + ".join(f"{_group_size(g, lbl):,} ({lbl})" for lbl, g in groups)
        raise ScenarioError(f"the study expands to {n:,} jobs ({sizes}); the limit is {MAX_JOBS:,} jobs per study: "
                            f"split it or use fewer values")
    return study


def _group_size(g: dict, label: str) -> int:
    return g["n"] if label.startswith("sample") else math.prod(len(v) for v in g.values())


def _known(name: str, graphs: list[str], where: str) -> None:
    if not known_parameter(name, graphs):
        hint = sorted(PARAMS) + [f"graph.{g}.scale" for g in graphs]
        raise ScenarioError(f"{where}: unknown parameter {name!r}; the parameters are {hint}")


def _grid(tbl: dict, graphs: list[str], where: str) -> dict:
    flat = _flatten(tbl)
    if not flat:
        raise ScenarioError(f"{where} is empty: give each parameter a list of values, e.g. \"plant.seed\" = [1, 2, 3]")
    out = {}
    for name, spec in flat.items():
        _known(name, graphs, where)
        values = _grid_values(spec, f"{where}: {name}")
        if not values:
            raise ScenarioError(f"{where}: {name} = {describe(spec)} has no values: an empty grid gives no jobs")
        for v in values:
            check_value(name, v, where)
        out[name] = values
    return out


def _grid_values(spec, what: str) -> list:
    if isinstance(spec, list):
        return list(spec)
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in GRID_SPECS:
        raise ScenarioError(f"{what} = {describe(spec)}: expected a list of values or one of "
                            f"{{range = [first, last]}}, {{linspace = [a, b, n]}}, {{geomspace = [a, b, n]}}")
    (kind, args), = spec.items()
    if kind == "range":
        if (not isinstance(args, list) or len(args) not in (2, 3)
                or not all(isinstance(a, int) and not isinstance(a, bool) for a in args)):
            raise ScenarioError(f"{what} = {describe(spec)}: range = [first, last] or [first, last, step] integers")
        step = args[2] if len(args) == 3 else 1
        if step == 0:
            raise ScenarioError(f"{what}: range step 0")
        count = (args[1] - args[0]) // step + 1
        if count > MAX_JOBS:
            raise ScenarioError(f"{what} = {describe(spec)} has {count:,} values; the limit is {MAX_JOBS:,} jobs")
        return list(range(args[0], args[1] + (1 if step > 0 else -1), step))
    if (not isinstance(args, list) or len(args) != 3 or not all(_num(a) for a in args[:2])
            or isinstance(args[2], bool) or not isinstance(args[2], int) or args[2] < 0):
        raise ScenarioError(f"{what} = {describe(spec)}: {kind} = [a, b, n] with numbers a, b and a count n")
    if args[2] > MAX_JOBS:
        raise ScenarioError(f"{what} = {describe(spec)} has {args[2]:,} values; the limit is {MAX_JOBS:,} jobs")
    if kind == "geomspace" and not (args[0] > 0 and args[1] > 0):
        raise ScenarioError(f"{what} = {describe(spec)}: geomspace needs positive ends")
    fn = np.linspace if kind == "linspace" else np.geomspace
    return [float(x) for x in fn(float(args[0]), float(args[1]), args[2])]


def _sample(tbl: dict, graphs: list[str], where: str) -> dict:
    n, seed = tbl.get("n"), tbl.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ScenarioError(f"{where}: n = {describe(n)}: expected the number of draws, an integer >= 1")
    if n > MAX_JOBS:
        raise ScenarioError(f"{where}: n = {n:,} draws; the limit is {MAX_JOBS:,} jobs per study")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{where}: seed = {describe(seed)}: expected a non-negative integer")
    flat = _flatten({k: v for k, v in tbl.items() if k not in ("n", "seed")})
    if not flat:
        raise ScenarioError(f"{where} draws nothing: give parameters with a distribution, e.g. "
                            f"\"observer.eps\" = {{uniform = [0.1, 0.3]}}")
    out: dict = {"n": n, "seed": seed}
    for name, spec in flat.items():
        _known(name, graphs, where)
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
            raise ScenarioError(f"{where}: {name} = {describe(spec)}: expected one distribution of {list(DISTRIBUTIONS)}, "
                                f"e.g. {{uniform = [0.1, 0.3]}}")
        (kind, args), = spec.items()
        if kind == "choice":
            if not isinstance(args, list) or not args:
                raise ScenarioError(f"{where}: {name}: choice = {describe(args)}: expected a non-empty array of values")
            for v in args:
                check_value(name, v, where)
        elif kind == "integers":
            if (not isinstance(args, list) or len(args) != 2
                    or not all(isinstance(a, int) and not isinstance(a, bool) for a in args) or args[0] > args[1]):
                raise ScenarioError(f"{where}: {name}: integers = {describe(args)}: expected [low, high] (inclusive)")
        else:
            if not isinstance(args, list) or len(args) != 2 or not all(_num(a) for a in args):
                raise ScenarioError(f"{where}: {name}: {kind} = {describe(args)}: expected two numbers")
            if kind in ("uniform", "loguniform") and not args[0] <= args[1]:
                raise ScenarioError(f"{where}: {name}: {kind} = {args}: low exceeds high")
            if kind == "loguniform" and not args[0] > 0:
                raise ScenarioError(f"{where}: {name}: loguniform = {args}: needs positive ends")
            if kind == "normal" and not args[1] >= 0:
                raise ScenarioError(f"{where}: {name}: normal = {args}: the standard deviation must be >= 0")
            if PARAMS.get(name) not in (_check_number, _check_num_or_auto, None):
                raise ScenarioError(f"{where}: {name} is not a number; draw it with choice = [...]")
        out[name] = (kind, args)
    return out


def _draw(rng: np.random.Generator, kind: str, args):
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))
    if kind == "normal":
        return float(rng.normal(args[0], args[1]))
    if kind == "integers":
        return int(rng.integers(args[0], args[1], endpoint=True))
    return copy.deepcopy(args[int(rng.integers(0, len(args)))])


def group_points(label: str, g: dict):
    """The parameter dictionaries of one group, in order."""
    if label.startswith("sample"):
        # one generator per draw: draw i is the same whatever n is
        names = [k for k in g if k not in ("n", "seed")]
        for i in range(g["n"]):
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([g["seed"], i])))
            yield {k: _draw(rng, *g[k]) for k in names}
        return
    names = list(g)
    for combo in itertools.product(*(g[k] for k in names)):
        yield dict(zip(names, combo))


def job_settings(study: Study) -> dict:
    """What a job's result depends on beside its scenario document."""
    return {"job": study.job, "force": study.force, "record": study.record,
            "samples": study.samples if study.job == "certify" else None, "format": FORMAT}


def job_key(doc: dict, settings: dict) -> str:
    """16 hex digits of the SHA-256 of the canonical JSON of the expanded scenario and the
    job's settings: equal documents, equal keys (dict order does not matter)."""
    text = json.dumps({"scenario": doc, "settings": settings}, sort_keys=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def bound_job(study: Study) -> Job:
    """The certificate of the base scenario with the study's fixed values ([set]): the bound
    the figures draw beside the fitted decay rates (`bound = true`)."""
    doc = absolute_paths(apply(study.base_doc, dict(study.fixed)), study.scenario_path.resolve().parent)
    sc = _parse_job_doc(doc, study.scenario_path, "[set] on the base scenario")
    settings = {**job_settings(study), "job": "certify", "samples": study.samples, "record": False}
    return Job(index=-1, group="bound", params={}, doc=doc, key=job_key(doc, settings), job="certify",
               estimate_s=estimate_seconds(sc, "certify", study.samples))


def expand(study: Study) -> list[Job]:
    """Every job of the study, each checked by the scenario parser (before any runs).
    A job that is the same as an earlier one (same key) is listed once."""
    settings = job_settings(study)
    jobs: list[Job] = []
    seen: set[str] = set()
    for label, g in study.groups:
        for params in group_points(label, g):
            full = {**study.fixed, **params}
            doc = absolute_paths(apply(study.base_doc, full), study.scenario_path.resolve().parent)
            where = f"{label}, job {len(jobs) + 1} ({_fmt_params(params)})"
            sc = _parse_job_doc(doc, study.scenario_path, where)
            if study.job in ("simulate", "run"):
                try:
                    check_memory(sc, sc.steps, hint="; shorten time.duration")
                    load_plan(sc, None)         # the fault plan checked as cornet simulate checks it
                except ScenarioError as exc:
                    raise ScenarioError(f"{where}: {exc}") from None
            if study.job == "run" and len(sc.agents) > MAX_RUN_AGENTS:
                raise ScenarioError(f"{where}: job = \"run\" starts a process per agent; this fleet has "
                                    f"{len(sc.agents)} agents, at most {MAX_RUN_AGENTS} (use job = \"simulate\": "
                                    f"bit for bit what a lockstep run computes)")
            key = job_key(doc, settings)
            if key in seen:
                continue
            seen.add(key)
            jobs.append(Job(index=len(jobs), group=label, params=params, doc=doc, key=key, job=study.job,
                            estimate_s=estimate_seconds(sc, study.job, study.samples)))
    return jobs


def absolute_paths(doc: dict, base: Path) -> dict:
    """The file names a scenario holds relative to its own directory (a switching trace, a
    MuJoCo model), made absolute: the job's scenario is written elsewhere (DIR/jobs/)."""
    sw = doc.get("switching")
    if isinstance(sw, dict) and isinstance(sw.get("file"), str) and sw["file"] and not Path(sw["file"]).is_absolute():
        sw["file"] = str(base / sw["file"])
    tables = [doc.get("plant")] + [a.get("plant") for a in doc.get("agent", []) if isinstance(a, dict)]
    for t in tables:
        if isinstance(t, dict) and isinstance(t.get("adapter"), str) and t["adapter"].startswith("mujoco:"):
            f = t["adapter"][len("mujoco:"):]
            if not Path(f).is_absolute():
                t["adapter"] = "mujoco:" + str(base / f)
    return doc


def _fmt_params(params: dict) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in params.items())


def _parse_job_doc(doc: dict, source: Path, where: str) -> Scenario:
    try:
        return parse_scenario(doc, source=str(source))
    except ScenarioError as exc:
        msg = str(exc)
        if msg.startswith(str(source) + ": "):
            msg = msg[len(str(source)) + 2:]
        raise ScenarioError(f"{where}: {msg}") from None
