"""How often a waiting node reports PROGRESS (agent/node.py progress_due): news (a step done,
an edge token seen or gone) goes out within PROGRESS_EVERY, an unchanged report is only
repeated every PROGRESS_REPEAT. Before the rule a waiting node repeated an unchanged report
every 20 ms, and 1,000 agents waiting for a grant flooded the coordinator until Zenoh closed
the hosts' transports to it (docs/runtime.md, "1,000 agents")."""
from agent.node import PROGRESS_EVERY, PROGRESS_REPEAT, progress_due
from shared.edge_slots import EdgeSightings


def test_news_goes_out_after_the_short_period_and_no_sooner():
    assert not progress_due(PROGRESS_EVERY / 2, news=True)
    assert progress_due(PROGRESS_EVERY * 1.01, news=True)


def test_an_unchanged_report_is_only_repeated_after_the_long_period():
    assert not progress_due(PROGRESS_EVERY * 2, news=False)
    assert not progress_due(PROGRESS_REPEAT * 0.99, news=False)
    assert progress_due(PROGRESS_REPEAT * 1.01, news=False)


def test_forced_always_goes_out():
    assert progress_due(0.0, news=False, force=True)


def test_the_repeat_is_well_inside_a_secure_coordinators_silence_window():
    # coordinator/runtime/liveness.py: a node silent for 2 x --timeout (at least 2 s) is lost
    assert PROGRESS_REPEAT * 4 <= 2.0
    assert PROGRESS_EVERY < PROGRESS_REPEAT


def _sent(polls: int, dt: float, news_every: int | None) -> int:
    """A node polled every `dt` s (a wait loop), with news every `news_every` polls."""
    last, mark, sent, version = -1e9, None, 0, 0
    for i in range(polls):
        now = i * dt
        if news_every and i % news_every == 0:
            version += 1
        if progress_due(now - last, version != mark):
            last, mark, sent = now, version, sent + 1
    return sent


def test_a_node_waiting_without_news_sends_at_most_one_report_per_repeat_period():
    # 10 s of a wait loop polling every 20 ms (Node.wait_grant): 20 reports, not 500
    assert _sent(500, 0.02, None) <= int(10 / PROGRESS_REPEAT) + 1
    assert _sent(500, 0.02, None) >= int(10 / PROGRESS_REPEAT) - 1


def test_news_every_poll_is_reported_at_most_every_short_period():
    n = _sent(10_000, 0.001, 1)
    assert int(10 / PROGRESS_EVERY) * 0.9 <= n <= int(10 / PROGRESS_EVERY) + 1


def test_every_sighting_is_news():
    e = EdgeSightings()
    v0 = e.version
    e.seen(3, 5, True)
    v1 = e.version
    e.seen(3, 5, False)
    assert v0 != v1 != e.version


def test_a_new_step_is_news_for_a_lone_node_and_for_a_hosted_one_only_some_steps_on():
    from agent.node import WAIT_REPORT_STEPS, has_news
    last = (10, 3)                      # step 10 and edge sightings version 3 reported
    assert not has_news(last, 10, 3, hosted=False)
    assert has_news(last, 11, 3, hosted=False)
    assert not has_news(last, 10 + WAIT_REPORT_STEPS - 1, 3, hosted=True)
    assert has_news(last, 10 + WAIT_REPORT_STEPS, 3, hosted=True)


def test_new_edge_sightings_and_a_first_report_are_news_for_every_node():
    from agent.node import has_news
    for hosted in (False, True):
        assert has_news((10, 3), 10, 4, hosted)      # the readiness barrier waits for them
        assert has_news(None, -1, 0, hosted)


def test_the_hosted_report_gap_leaves_the_slowest_host_granted():
    # a host reports every HOST_REPORT_EVERY steps; below the grant window the frontier lags
    # the slowest host by less than the window, so its grant is ahead of it and it never
    # waits on a report another host holds back
    from agent.host import HOST_REPORT_EVERY
    from agent.node import WAIT_REPORT_STEPS
    from coordinator.runtime.grant import DEFAULT_WINDOW
    assert HOST_REPORT_EVERY < DEFAULT_WINDOW and WAIT_REPORT_STEPS <= HOST_REPORT_EVERY
