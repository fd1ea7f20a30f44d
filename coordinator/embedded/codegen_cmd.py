"""`cornet codegen SCENARIO --agent I --out DIR`: agent I as a self-contained C program.

DIR receives the kernel generated from the agent's bundle (shared/codegen.py:
cornet_kernel.h, cornet_kernel.c, cornet_plant.c - the step and the plant hook, matrices as
exact hex floats, the bundle's SHA-256 compiled in) and the templates of agent/c/ (the wire
codec, the zenoh-pico main, the test-vector harness, CMakeLists.txt). Build it against a
zenoh-pico install (docs/embedded.md):

    cmake -S DIR -B DIR/build -DZENOH_PICO_DIR=PREFIX && cmake --build DIR/build

`--build` does that here, with zenoh-pico built once from its tarball and cached
(coordinator/embedded/c_build.py), and prints the program's path."""
from __future__ import annotations

from pathlib import Path

from shared.codegen import CodegenError, bundle_sha256
from shared.design import design_fleet, require_convergent
from shared.errors import ScenarioError

from coordinator.cliutil import add_force, add_time_overrides, check_writable, load_with_overrides, parser


def main(argv: list[str]) -> int:
    p = parser("cornet codegen", "Generate agent I's step, plant hook, wire codec and zenoh-pico main as C.")
    p.add_argument("scenario")
    p.add_argument("--agent", type=int, required=True, metavar="I", help="the agent's id (as in the scenario)")
    p.add_argument("--out", required=True, metavar="DIR", help="directory for the sources (created)")
    p.add_argument("--build", action="store_true", help="also build the program (zenoh-pico cached) and print its path")
    add_time_overrides(p)
    add_force(p)
    args = p.parse_args(argv)
    check_writable(args.out, "--out", directory=True)
    sc = load_with_overrides(args.scenario, args)
    if args.agent not in sc.agent_ids:
        raise ScenarioError(f"--agent {args.agent}: the scenario's agents are {list(sc.agent_ids)}")
    fd = design_fleet(sc)
    if not args.force:
        require_convergent(fd)
    b = fd.agents[args.agent]
    from . import c_build
    try:
        files = c_build.write_sources(b, Path(args.out))
    except CodegenError as exc:
        raise ScenarioError(str(exc)) from None
    print(f"agent {args.agent} of {sc.name}: bundle SHA-256 {bundle_sha256(b)}")
    for name in sorted(files):
        print(f"  {files[name]}")
    if args.build:
        print(f"program: {c_build.c_agent(b)}")
    return 0
