"""The launch plan of `cornet run` as data (coordinator/launch/plan.py), without starting a
process: every combination of the run's options gives a plan whose every command line is
what that node's own parser takes, that holds every agent exactly once, whose links reach
a listener, and whose refusals are the documented ones."""
from __future__ import annotations

import importlib
import itertools
import json
import pytest

from coordinator.cli import COMMANDS
from coordinator.launch.plan import make_plan, node_of_child, process_count
from coordinator.launch.run_cmd import parse_run_args
from coordinator.runtime.faults import load_plan
from scenario_util import example_path, write
from shared.errors import ScenarioError
from shared.scenario import load_scenario
from shared.toml_out import dumps

PROCESS = {"one per agent": [], "hosts of 2": ["--agents-per-process", "2"],
           "routed": ["--agents-per-process", "2", "--topology", "routed", "--hosts", "2"]}
PLANTS = {"model": [], "plant processes": ["--plants", "process"]}
FAULTS = {"none": None,
          "link drop": [{"kind": "drop_link", "from": 0, "to": 1, "start": 1.0, "end": 2.0}],
          "kill and restart": [{"kind": "kill", "node": "agent/2", "start": 1.0, "restart_after": 1.0}],
          "leader outage": [{"kind": "kill", "node": "leader", "start": 1.0, "restart_after": 1.0}],
          "coordinator outage": [{"kind": "kill", "node": "coordinator", "start": 1.0, "restart_after": 1.0}]}
SECURITY = {"plain": [], "secure": ["--secure"]}
MODES = {"lockstep": [], "realtime": ["--run-mode", "realtime"]}


def _refusal(sec, proc, plants):
    """What parse_run_args refuses of these combinations: nothing (every capability composes)."""
    return None


def _node_parser(role: str):
    mod, _, _ = COMMANDS["host" if role == "host" else role]
    return importlib.import_module(mod).build_parser()


def _plan(tmp_path, argv, faults, status=False):
    path = example_path(1)
    if faults is not None:
        plan_file = tmp_path / "faults.toml"
        plan_file.write_text(dumps({"fault": faults}))
        argv = argv + ["--faults", str(plan_file)]
    args = parse_run_args("cornet plan", [str(path), *argv], "test")
    sc = load_scenario(args.scenario)
    fp = load_plan(sc, args.faults)
    from coordinator.launch.plan import RunOptions
    opts = RunOptions.of(args)
    n, r = process_count(opts, sc, fp, live_status=status)
    ports = list(range(20000, 20000 + n))
    return sc, make_plan(opts, sc, fp, fleet="planfleet", run_id="plan-run", work=tmp_path / "work", out=tmp_path / "out",
                         ports=ports, router_ports=list(range(21000, 21000 + r)), live_status=status,
                         secure_dir=tmp_path / "out" if args.secure else None)


COMBOS = list(itertools.product(SECURITY, PROCESS, PLANTS, FAULTS, MODES))


@pytest.mark.parametrize("sec,proc,plants,fault,mode", COMBOS)
def test_every_combination_is_planned_or_refused_by_name(tmp_path, sec, proc, plants, fault, mode):
    argv = SECURITY[sec] + PROCESS[proc] + PLANTS[plants] + MODES[mode]
    why = _refusal(sec, proc, plants)
    if why is not None:
        with pytest.raises(ScenarioError, match=why.replace("(", r"\(")):
            _plan(tmp_path, argv, FAULTS[fault])
        return
    sc, plan = _plan(tmp_path, argv, FAULTS[fault], status=(fault == "none"))
    held = [a for n in plan.agent_processes() for a in n.agents]
    assert sorted(held) == sc.agent_ids and len(held) == len(set(held)), "every agent in exactly one process"
    assert [n.role for n in plan.nodes if n.role == "router"] == ["router"] * (2 if proc == "routed" else 0)
    assert plan.nodes[0].role == ("router" if proc == "routed" else "coordinator"), "routers start first"
    if plants == "plant processes":
        assert sorted(n.agents[0] for n in plan.by_role("plant")) == sc.agent_ids
        assert all(set(n.plants) == {"zenoh"} and "--plant" in n.argv for n in plan.by_role("agent") + plan.by_role("host"))
    listens = [e for n in plan.nodes for e in n.zenoh.get("listen", [])]
    assert len(listens) == len(set(listens)), "every listener on its own port"
    started = set()
    for n in plan.nodes:
        for e in n.zenoh.get("connect", []) + n.zenoh.get("dial", []):
            assert e in started, f"{n.name} dials {e}, which no process started before it listens on"
        started.update(n.zenoh.get("listen", []))
        if n.role == "launcher":
            continue
        args = _node_parser(n.role).parse_args(list(n.argv[1:]))      # the node's own parser takes it
        if n.role != "router":
            assert args.fleet == "planfleet" and args.run_mode == plan.run_mode
            assert (args.pki is not None) == (sec == "secure")
            if sec == "secure":            # signatures cover the run id: every member is told it
                assert args.run_id == "plan-run", n.name
                assert args.config == str(tmp_path / "out" / "zenoh" / f"{node_of_child(n.name).replace('/', '-')}.json5")
        else:
            assert args.mode == "router"
        if n.role == "agent":
            assert args.id == n.agents[0]
            assert (args.checkpoint is not None) == (fault == "kill and restart" or fault == "leader outage"
                                                     or fault == "coordinator outage")
        if n.role == "host":
            assert args.agents == ",".join(map(str, n.agents)) or "-" in args.agents
        if n.role == "coordinator":
            assert (args.journal is not None) == (fault == "coordinator outage")
        if n.role in ("coordinator", "leader", "agent", "host"):     # restarted: the same, taking over
            again = vars(_node_parser(n.role).parse_args(list(n.restart_argv[1:])))
            flag = "resume" if n.role == "coordinator" else "rejoin"
            assert again.pop(flag) is True and not vars(args).pop(flag) and again == vars(args)
        if proc == "routed" and n.role != "router":    # a client of its group's router only
            dialed = n.zenoh["dial"] if sec == "secure" else args.connect
            assert args.mode == "client" and len(dialed) == 1
    assert (plan.launcher() is not None) == (fault in ("kill and restart", "leader outage", "coordinator outage")
                                             or fault == "none")
    doc = json.loads(json.dumps(plan.doc()))
    assert [d["name"] for d in doc["nodes"]] == [n.name for n in plan.nodes]


def test_plan_json_from_the_command_line(tmp_path, capsys):
    from coordinator.cli import main
    rc = main(["plan", str(example_path(1)), "--agents-per-process", "2", "--topology", "routed", "--hosts", "2",
               "--json", "--out", str(tmp_path / "out")])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [n["role"] for n in doc["nodes"]] == ["router", "router", "coordinator", "leader", "host", "host"]
    assert doc["nodes"][4]["agents"] == [1, 2] and doc["nodes"][5]["agents"] == [3]
    assert not (tmp_path / "out").exists(), "cornet plan writes nothing"


def test_old_flag_spellings_are_refused_with_the_new_one(tmp_path):
    from coordinator.cli import main
    for argv, needle in ((["--mode", "realtime"], "--run-mode realtime"), (["--peer", "tcp/127.0.0.1:1"], "-e/--connect"),
                         (["--connect", "rerun+http://127.0.0.1:9876/proxy"], "--rerun-connect"),
                         (["--serve"], "--rerun-serve")):
        with pytest.raises(ScenarioError, match=needle):
            parse_run_args("cornet run", [str(example_path(1)), *argv], "test")
        assert main(["simulate", str(example_path(1)), *argv]) == 2


def test_adapter_named_on_the_command_line_when_bundles_are_served(tmp_path):
    from scenario_util import modified
    d = modified(1, lambda doc: doc["agent"][1].setdefault("plant", {}).update(
        {"adapter": "plant_adapters_for_tests:no_truth"}))
    path = write(tmp_path, d)
    args = parse_run_args("cornet plan", [str(path), "--bundles", "zenoh"], "test")
    sc = load_scenario(args.scenario)
    fp = load_plan(sc, None)
    from coordinator.launch.plan import RunOptions
    opts = RunOptions.of(args)
    n, r = process_count(opts, sc, fp)
    plan = make_plan(opts, sc, fp, fleet="f", run_id="r", work=tmp_path, out=None, ports=list(range(1, n + 1)),
                     router_ports=[])
    a2 = plan.node("agent-2")
    assert a2.plants == ("plant_adapters_for_tests:no_truth",) and "--plant" in a2.argv
    assert "--plant" not in plan.node("agent-1").argv


def test_argv_of_writes_what_the_parser_reads():
    """shared.cli_args.argv_of: the inverse of parse_args, so that no flag is spelled twice."""
    from shared.cli_args import argv_of
    p = _node_parser("agent")
    values = {"id": 3, "bundle": "b x.bundle", "rejoin": True, "connect": ["tcp/1.2.3.4:5", "tcp/[::1]:6"],
              "cfg": ["a:1"], "meas_stale": 4, "run_mode": "realtime", "checkpoint": None}
    args = p.parse_args(argv_of(p, **values))
    for k, v in values.items():
        assert getattr(args, k) == v, k
    assert argv_of(p, id=1, rejoin=False, bundle=None) == ["--id", "1"]
    with pytest.raises(ValueError, match="no option for"):
        argv_of(p, id=1, bogus=2)
    c = _node_parser("coordinator")
    assert argv_of(c, window=8, scenario="s.toml")[:1] == ["s.toml"], "positionals first"


@pytest.mark.parametrize("extra", [[], ["--topology", "routed", "--hosts", "2"]])
def test_c_agents_are_clients_of_a_router_in_the_plan(tmp_path, extra):
    """--c-agents 2 (docs/embedded.md): in a mesh a router more, dialed by every Python process,
    the C agent its client; routed, the C agent is a client of its group's router."""
    from coordinator.launch.plan import RunOptions
    args = parse_run_args("cornet plan", [str(example_path(1)), "--c-agents", "2", *extra], "test")
    sc = load_scenario(args.scenario)
    fp = load_plan(sc, None)
    opts = RunOptions.of(args)
    n, r = process_count(opts, sc, fp)
    plan = make_plan(opts, sc, fp, fleet="f", run_id="r", work=tmp_path, out=None, ports=list(range(30000, 30000 + n)),
                     router_ports=list(range(31000, 31000 + r)), c_programs={2: "/opt/c/agent2"})
    c = plan.node("agent-2")
    assert c.role == "c-agent" and c.argv[0] == "/opt/c/agent2" and c.restart_argv == c.argv + ("--rejoin",)
    assert c.zenoh["mode"] == "client" and len(c.zenoh["connect"]) == 1
    routers = {n.zenoh["listen"][0] for n in plan.by_role("router")}
    assert c.zenoh["connect"][0] in routers
    if not extra:
        assert plan.node("router-c").zenoh["listen"] == c.zenoh["connect"]
        for n in plan.children():
            if n.role not in ("router", "c-agent"):
                assert c.zenoh["connect"][0] in n.zenoh["connect"], f"{n.name} does not dial the C agents' router"
    with pytest.raises(ScenarioError, match="--c-agents with --agents-per-process"):
        parse = parse_run_args("cornet plan", [str(example_path(1)), "--c-agents", "2", "--agents-per-process", "2"], "t")
        make_plan(RunOptions.of(parse), sc, fp, fleet="f", run_id="r", work=tmp_path, out=None, ports=list(range(9)),
                  router_ports=[1], c_programs={2: "/x"})
