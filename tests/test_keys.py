"""Key layout: one root cornet/<fleet>/..., liveliness under @cornet_lv/<fleet>/...; the
control path's keys never overlap the telemetry keys (the control path never reads them)."""
import pytest
import zenoh

from shared.errors import ScenarioError
from shared.edge_slots import EDGE_TOKEN_SLOTS
from shared.keys import FleetKeys, parse_alive, parse_edge_token


def test_layout():
    k = FleetKeys("f1")
    assert k.out(0) == "cornet/f1/leader/out"
    assert k.out(3) == "cornet/f1/agent/3/out"
    assert k.assign(3) == "cornet/f1/agent/3/assign"
    assert k.telemetry(3) == "cornet/f1/telemetry/agent/3"
    assert k.telemetry(0) == "cornet/f1/telemetry/leader"
    assert k.bundle(3) == "cornet/f1/bundle/agent/3" and k.bundle(0) == "cornet/f1/bundle/leader"
    assert k.alive("agent", 3) == "@cornet_lv/f1/agent/3"
    assert k.alive("coordinator") == "@cornet_lv/f1/coordinator/0"
    assert k.edge_token(0, 3, 600) == f"@cornet_lv/f1/edge/0/3/{600 % EDGE_TOKEN_SLOTS}"


def _intersects(a, b):
    return zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


def test_wildcards_select_what_they_should_and_nothing_else():
    k = FleetKeys("f1")
    assert _intersects(k.progress_all, k.progress(0)) and _intersects(k.progress_all, k.progress(12))
    assert _intersects(k.report_all, k.report(0)) and _intersects(k.report_all, k.report(5))
    assert _intersects(k.telemetry_all, k.telemetry(5)) and _intersects(k.telemetry_all, k.telemetry(0))
    for control in (k.out(0), k.out(5), k.assign(5), k.clock, k.progress(5)):
        assert not _intersects(k.telemetry_all, control)
    assert not _intersects(k.progress_all, k.out(5)) and not _intersects(k.report_all, k.progress(5))
    assert not _intersects(FleetKeys("f2").alive_all, k.alive("agent", 1))       # fleets are disjoint
    assert not _intersects("cornet/**", k.alive("agent", 1))                       # separate @ prefix


def test_parsers():
    assert parse_alive("@cornet_lv/f1/agent/3") == ("agent", 3)
    assert parse_alive("@cornet_lv/f1/leader/0") == ("leader", 0)
    assert parse_alive("@cornet_lv/f1/edge/0/3/600") is None
    assert parse_alive("@cornet_lv/f1/agent/x") is None
    assert parse_edge_token("@cornet_lv/f1/edge/0/3/600") == (0, 3, 600)
    assert parse_edge_token("@cornet_lv/f1/agent/3") is None


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "@x", "a b"])
def test_fleet_name_is_one_plain_chunk(bad):
    with pytest.raises(ScenarioError):
        FleetKeys(bad)
