"""`cornet` command line. Each subcommand lives in its own module and is imported only
when used, so `cornet agent` loads numpy, msgpack and zenoh and nothing heavier.

A user's mistake (`ScenarioError`) becomes one clear message on stderr and exit status 2.

BLAS runs single-threaded unless the user says otherwise (OPENBLAS_NUM_THREADS, inherited by
the processes a fleet launches): cornet's matrices are small (tens of rows), where OpenBLAS's
threads only add hand-offs; on a loaded 2-core machine a 6x6 expm took 1.7 ms with them and
0.02 ms without (docs/design.md, "Simulator").
"""
from __future__ import annotations

import importlib
import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")          # before numpy is first imported (by a command module)

# command -> (module, function, one-line help); function(argv: list[str]) -> int
COMMANDS = {
    "design": ("coordinator.analysis.design_cmd", "main", "design every agent's observer and controller, print the report"),
    "simulate": ("coordinator.analysis.simulate_cmd", "main", "simulate the whole network in one process"),
    "certify": ("coordinator.analysis.certify_cmd", "main", "monodromy certificate of the switched error dynamics"),
    "run": ("coordinator.launch.run_cmd", "main", "run a whole fleet of processes on loopback over Zenoh"),
    "plan": ("coordinator.launch.plan_cmd", "main", "print the launch plan of `cornet run` (every process as data)"),
    "leader": ("agent.leader_process", "main", "run the leader (group exosystem) process"),
    "agent": ("agent.process", "main", "run one agent process"),
    "host": ("agent.host", "main", "run several agents in one process (one Zenoh session)"),
    "router": ("coordinator.launch.router_cmd", "main", "run a Zenoh router (no application logic)"),
    "switch": ("coordinator.runtime.switch_cmd", "main", "switch a live fleet to another graph"),
    "plant": ("agent.plant_process", "main", "run one agent's plant as its own process (docs/plants.md)"),
    "coordinator": ("coordinator.runtime.coordinator_cmd", "main", "run the switching coordinator process"),
    "pki": ("coordinator.launch.pki_cmd", "main", "a fleet CA and node certificates for a trusted fleet"),
    "configs": ("coordinator.launch.configs_cmd", "main", "every process's Zenoh config of a secure fleet on real hosts"),
    "sweep": ("coordinator.sweep.sweep_cmd", "main", "a study: many jobs of a scenario's parameters on Dask (docs/studies.md)"),
    "codegen": ("coordinator.embedded.codegen_cmd", "main", "agent I as a self-contained C program on zenoh-pico (docs/embedded.md)"),
    "report": ("coordinator.analysis.report", "main", "compare many studies' or runs' results (summaries, recordings)"),
}


def _usage() -> str:
    lines = ["usage: cornet COMMAND [options]   (cornet COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<12} {h}" for name, (_, _, h) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        print(f"cornet: unknown command {cmd!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    mod_name, fn_name, _ = COMMANDS[cmd]
    from shared.errors import ScenarioError
    try:
        fn = getattr(importlib.import_module(mod_name), fn_name)
        return int(fn(rest) or 0)
    except ScenarioError as exc:
        print(f"cornet {cmd}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:            # a file that could not be read or written (disk full, permissions)
        if isinstance(exc, BrokenPipeError):
            raise
        where = f" {exc.filename}" if exc.filename else ""
        print(f"cornet {cmd}: error: cannot access{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:          # e.g. `cornet design X | head`
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
