"""A visible attack: control messages the fleet's nodes refused (docs/security.md), summed
from a run's result, and the run's verdict on them. A secure fleet refuses forged, replayed,
rate-limited control and rogue bundles and goes on; above `--max-rejected` refusals the run
fails (exit 1) instead of reporting success, with the counts in its summary.
"""
from __future__ import annotations

# invalid_by_reason reasons that are refused control (shared/wire.py REASONS), OUT samples
# without a valid tag of their edge ("mac": a forgery, shared/out_mac.py) and telemetry
# batches without one of their node's key ("telemetry_mac", coordinator/runtime/telemetry_guard.py)
CONTROL_REASONS = ("unsigned", "signature", "replay", "rate", "bundle", "mac", "telemetry_mac")
DEFAULT_MAX_REJECTED = 10


def rejected_control(res: dict) -> dict:
    """{"total", "by_reason": {reason: n}, "by_node": {node: n}} over the agents, the leader,
    the plant processes (commands without a valid tag) and the coordinator (PROGRESS and
    REPORT without one)."""
    by_reason: dict[str, int] = {}
    by_node: dict[str, int] = {}
    rows = [(f"agent/{i}", a) for i, a in res.get("agents", {}).items()] + [("leader", res.get("leader") or {})]
    rows += [(f"plant/{i}", p) for i, p in (res.get("plants") or {}).items() if isinstance(p, dict)]
    rows.append(("coordinator", {"invalid_by_reason": res.get("coordinator_invalid_by_reason") or {}}))
    for node, row in rows:
        for r, n in (row.get("invalid_by_reason") or {}).items():
            if r in CONTROL_REASONS and n:
                by_reason[r] = by_reason.get(r, 0) + int(n)
                by_node[node] = by_node.get(node, 0) + int(n)
    return {"total": sum(by_reason.values()), "by_reason": by_reason, "by_node": by_node}


def verdict(rejected: dict, max_rejected: int) -> str | None:
    """The line that fails the run, or None."""
    if rejected["total"] <= max_rejected:
        return None
    reasons = ", ".join(f"{r} {n}" for r, n in sorted(rejected["by_reason"].items()))
    return (f"{rejected['total']} control messages refused ({reasons}), more than --max-rejected "
            f"{max_rejected}: the fleet was attacked (docs/security.md)")
