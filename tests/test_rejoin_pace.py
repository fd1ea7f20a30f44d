"""How many rejoin messages the coordinator publishes (Coordinator.send_rejoin): a node
that comes back gets its own message at once, and every rejoining node's is repeated every
0.2 s. Before, each node back re-sent every rejoining node's message: a host of 250 agents
back at once cost 250 x 250 = 62,500 CLOCK messages, each handled by every hosted agent
(docs/runtime.md, "1,000 agents in 4 hosts")."""
import time

from coordinator.runtime.coordinator import Coordinator


class _Sent:
    """The coordinator's state send_rejoin reads, and what it publishes."""

    def __init__(self):
        self.rejoining: dict[int, int] = {}
        self._last_rejoin_msg = 0.0
        self._t0_wall = None
        self.sent: list[tuple[int, int]] = []

    def start_info(self, t0=None):
        return {"mode": "lockstep", "t0": t0}

    def publish_clock(self, cmd, k, arg=None):
        assert cmd == "rejoin"
        self.sent.append((arg["agent"], k))


def test_a_host_of_250_back_at_once_costs_250_messages_not_250_squared():
    co = _Sent()
    for n in range(1, 251):
        co.rejoining[n] = 32
        Coordinator.send_rejoin(co, only=n)
    assert sorted(co.sent) == [(n, 32) for n in range(1, 251)]


def test_every_rejoining_node_is_repeated_every_0_2_s_and_no_sooner():
    co = _Sent()
    co.rejoining = {3: 40, 7: 41}
    Coordinator.send_rejoin(co)
    assert sorted(co.sent) == [(3, 40), (7, 41)]
    Coordinator.send_rejoin(co)            # at once again: nothing
    assert len(co.sent) == 2
    co._last_rejoin_msg = time.monotonic() - 0.21
    Coordinator.send_rejoin(co)
    assert len(co.sent) == 4


def test_a_node_back_does_not_delay_the_repeat_of_the_others():
    co = _Sent()
    co.rejoining = {3: 40}
    co._last_rejoin_msg = time.monotonic() - 0.21
    co.rejoining[9] = 45
    Coordinator.send_rejoin(co, only=9)
    assert co.sent == [(9, 45)]
    Coordinator.send_rejoin(co)            # the repeat is still due: both
    assert sorted(co.sent[1:]) == [(3, 40), (9, 45)]
