"""`cornet leader`: the group exosystem x0[k+1] = A0d x0[k] as its own process.

Per step k it publishes (k, y_d0) on cornet/<fleet>/leader/out and (k, x0) on the
telemetry key. lockstep: step k runs once the coordinator grants it; realtime: at the
absolute deadline t0 + k dt (time.monotonic()), a passed deadline is skipped and counted
as an overrun (the exosystem keeps physical time). The loop is the agents' (agent/loop.py).

A restarted leader (`cornet leader --rejoin`, after a kill) waits for the coordinator's
rejoin step J and takes x0[J] exactly from its model and x0(0) (shared/exosystem.py): no
checkpoint is needed, its state is a function of the step alone (docs/faults.md).
"""
from __future__ import annotations

import sys
import time

import zenoh

from shared import wire
from shared.bundle import LeaderBundle
from shared.cli_args import OneLineParser
from shared.errors import ScenarioError
from shared.keys import LEADER_ID, FleetKeys
from shared.out_mac import attach
from agent.plant import LeaderStep
from agent import loop
from agent.node import Node, add_node_args, fetch_bundle, link_keys, load_bundle_file, out_keys
from agent.secure_io import setup as setup_secure
from agent.zenoh_io import make_config


class LeaderNode(Node):
    role = "leader"

    def __init__(self, session, keys, bundle: LeaderBundle, run_mode: str):
        super().__init__(session, keys, LEADER_ID, run_mode)
        self.leader = LeaderStep(bundle)
        self.tel = wire.TelemetryBatch(wire.TELEM_LEADER, LEADER_ID, (bundle.A0d.shape[0],), self.put_telemetry)

    def _execute(self, k: int) -> None:
        """Step k of the leader: publish y_d0[k] (and its telemetry), advance x0."""
        ld = self.leader
        data = wire.encode_out(0, k, ld.output(), None)
        if self.out_send is None:
            self.pub_out.put(data)
        else:                        # a tag per receiver (shared/out_mac.py)
            self.pub_out.put(data, attachment=attach(self.out_send, data))
        self.tel.add(k, ld.x0)
        ld.advance()
        self.done = k

    def _jump(self, k: int, J: int) -> None:
        """Resumed after the fleet went on: the exosystem keeps its time."""
        for _ in range(J - k):
            self.leader.advance()
        self.done = J - 1
        self.c.rejoins += 1

    def _skip(self, k: int, late: int) -> None:
        for _ in range(late):
            self.leader.advance()

    def rejoin_at(self, k0: int) -> None:
        """A restarted leader continues at step k0: x0[k0] from the model, exactly."""
        self.leader.restore(k0)
        self.done = k0 - 1
        self.c.rejoins += 1

    def run_lockstep(self, K: int, timeout: float, k0: int = 0) -> None:
        loop.run_lockstep(self, K, timeout, self._execute, self._jump, k0)

    def run_realtime(self, K: int, k0: int = 0) -> None:
        loop.run_realtime(self, K, self._execute, self._skip, k0=k0)


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    p = OneLineParser(prog="cornet leader", description="run the leader (group exosystem) process")
    add_node_args(p)
    p.add_argument("--rejoin", action="store_true", help="this process restarts a dead leader: wait for the "
                   "coordinator's rejoin step J, take x0[J] from the model and go on (docs/faults.md)")
    return p


def main(argv: list[str]) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    keys = FleetKeys(args.fleet)
    conf = make_config(args)
    secure = setup_secure(args, "leader", conf)    # files and config checked before the session
    with zenoh.open(conf) as session:
        refused: list = []
        bundle = load_bundle_file(args.bundle) if args.bundle else fetch_bundle(
            session, keys, LEADER_ID, args.wait, verifier=secure and secure.verifier, refused=refused)
        if not isinstance(bundle, LeaderBundle):
            raise ScenarioError("the bundle is not a leader bundle")
        node = LeaderNode(session, keys, bundle, args.run_mode)
        node.coordinator_wait = args.wait
        node.verifier = secure and secure.verifier
        for _ in refused:            # served bundles refused (counted as invalid "bundle")
            node.c.bad("bundle")
        keyed = out_keys(args, [LEADER_ID])
        if keyed:
            node.out_send = keyed[LEADER_ID][0]
        node.report_key = link_keys(args, "progress").get(LEADER_ID)
        node.declare_alive()
        try:
            node.wait_rejoin(args.wait) if args.rejoin else node.wait_start(args.wait)
        except TimeoutError as exc:
            print(f"cornet leader: {exc}", file=sys.stderr)
            return 3
        info = node.start_info
        k0 = 0
        if args.rejoin:
            node.wait_routes(float(info["timeout"]))
            k0, node.rejoin_to = node.rejoin_to, None
            if not node.lockstep:      # realtime: start at the step the clock is at
                t0, dt = node.realtime_clock()
                k0 = max(k0, int((time.monotonic() - t0) / dt) + 1)
            node.rejoin_at(k0)
            print(f"cornet leader: rejoins at step {k0}: x0 from the model", file=sys.stderr, flush=True)
        try:
            if node.lockstep:
                node.run_lockstep(int(info["steps"]), float(info["timeout"]), k0)
            else:
                node.run_realtime(int(info["steps"]), k0)
        finally:
            node.tel.flush()
        node.finish(float(info.get("linger", 10.0)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
