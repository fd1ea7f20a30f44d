"""The bundles a coordinator serves and follows: read from a directory of bundle files
(`cornet run` writes them) or designed from the scenario."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from shared.bundle import MAX_BUNDLE_BYTES, AgentBundle, BundleError, LeaderBundle, from_bytes
from shared.errors import ScenarioError
from shared.names import bundle_file
from shared.reader import read_bytes
from shared.keys import LEADER_ID
from shared.switching import SwitchSchedule


def load_fleet(scenario, bundle_dir: str | None):
    """(fleet-like object with .scenario .agents .leader .schedule). Bundles from DIR
    (agent-<id>.bundle, leader.bundle: `cornet design --bundle DIR`) or designed here."""
    if bundle_dir is None:
        from shared.design import design_fleet
        return design_fleet(scenario)
    d = Path(bundle_dir)

    def read(node: int):
        path = d / bundle_file(node)
        data = read_bytes(path, "bundle file", MAX_BUNDLE_BYTES)
        try:
            return from_bytes(data)
        except BundleError as exc:
            raise ScenarioError(f"bundle file {path} does not decode: {exc}") from None
    agents = {i: read(i) for i in scenario.agent_ids}
    leader = read(LEADER_ID)
    if not all(isinstance(b, AgentBundle) for b in agents.values()) or not isinstance(leader, LeaderBundle):
        raise ScenarioError(f"bundle directory {d}: wrong bundle kinds")
    return SimpleNamespace(scenario=scenario, agents=agents, leader=leader, schedule=SwitchSchedule(scenario))
