"""The fixed-rate loop of a node, shared by the agent and the leader processes.

It knows time, grants and rejoins; what a step does is the node's (mosaik's split: the
scheduler knows steps and deadlines, the simulators know dynamics). A node provides

    execute(k)      run step k (publish, update, done = k)
    jump(k, J)      lockstep: continue at step J > k (the fleet went on while it was paused)
    skip(k, n)      realtime: the n periods from step k have passed unexecuted (plant and models
                    keep time, u held)
    settle()        realtime: once the loop ends (the advance still pending)

lockstep: step k runs once the coordinator has granted it (`Node.wait_grant`); a rejoin
step J > k from the coordinator makes the node jump. realtime: absolute deadlines
t0 + k dt on time.monotonic(); a step whose deadline has passed by a whole period is
skipped and counted as an overrun; the clock, not the coordinator, says where the node is.
"""
from __future__ import annotations

import time

GRANT_TIMEOUTS = 3        # lockstep: give up after this many --timeout without a grant


def grant_wait_over(now: float, since: float, timeout: float, wait: float, coordinator_alive: bool) -> bool:
    """Whether a lockstep node waiting for a grant gives up (`Node.wait_grant`): after
    `timeout` s without a new grant from a coordinator that is alive, after `wait` s (at
    least `timeout`) while its token is gone - a lost coordinator may be resumed, or this
    node's links may come back. `since`: the later of the last grant change and the moment
    the coordinator's token was last seen coming back, so a node whose links return (a
    router restarted) gives the coordinator a whole `timeout` to send its rejoin: counted
    from the last grant instead, it gave up the instant the token came back, before the
    rejoin message (tests/test_hosts_routed.py, router killed and restarted)."""
    return now - since > (timeout if coordinator_alive else max(timeout, wait))


def run_lockstep(node, K: int, timeout: float, execute, jump, k0: int = 0) -> None:
    """Steps k0..K-1 as the coordinator grants them; returns on stop or a lost coordinator."""
    k = k0
    while k < K:
        if node.grant < k and not node.wait_grant(k, GRANT_TIMEOUTS * timeout):
            return
        if node.rejoin_to is not None:        # we were paused and the fleet went on
            J, node.rejoin_to = node.rejoin_to, None
            if J > k:
                jump(k, J)
                k = J
                continue
        execute(k)
        if (k & 7) == 7:
            node.pump(0)
            node.progress(force=True)
        k += 1


def run_realtime(node, K: int, execute, skip, settle=None, k0: int = 0) -> None:
    """Steps k0..K-1 at their deadlines t0 + k dt; returns at K or on stop."""
    t0, dt = node.realtime_clock()
    mono = time.monotonic
    k = k0
    while k < K:
        deadline = t0 + k * dt
        now = mono()
        while now < deadline:      # sleep to the deadline, handling messages meanwhile
            node.pump(deadline - now)
            now = mono()
        if node.stopped:
            break
        node.rejoin_to = None      # realtime: the clock, not the coordinator, says where we are
        if now > deadline + dt:    # overrun: skip every step whose period has passed
            late = min(int((now - deadline) / dt), K - k)
            skip(k, late)
            node.c.overruns += late
            k += late
            continue
        execute(k)
        if (k & 15) == 15:
            node.progress(force=True)
        k += 1
    if settle is not None:
        settle()
