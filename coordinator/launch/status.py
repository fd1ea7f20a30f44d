"""Live status on a terminal (rich), for `cornet run` and `cornet simulate`.

`StepBar(total, what)`: a rich progress bar (bar, steps done, time left) that draws only
on a terminal; on a pipe, in CI logs or with --json it does nothing (`cornet simulate`).

`FleetStatus`: what `cornet run` shows while its fleet runs, from a Zenoh session of the
launcher attached to the fleet like any node (it declares no token and publishes nothing):

    starting   nodes up of nodes expected (liveliness tokens); after a few seconds, which
               are missing
    running    step of K (the least completed step over live nodes, from PROGRESS),
               steps/s, the largest |e_i| seen in the last second of telemetry
               (e_i = Ds x + Dw w + D0 x0 of each agent's newest row with the leader's x0 of
               the same step; a plain fleet's only), nodes lost, fault events

Callbacks only store (the zenoh-python examples' rule); `refresh()`, called from the
launcher's loop, computes and draws.
"""
from __future__ import annotations

import sys
import threading
import time

import numpy as np

from shared import wire
from shared.keys import LEADER_ID, node_ids, node_of_key, parse_alive
from agent.plant import tracking_error

MISSING_AFTER = 3.0       # s after launch before the missing nodes are named
E_WINDOW = 1.0            # s of telemetry the largest |e_i| is taken over


def _console():
    from rich.console import Console
    return Console(stderr=True, highlight=False)


def on_terminal(json_mode: bool = False) -> bool:
    """Live output only on a terminal and never with --json."""
    return not json_mode and sys.stderr.isatty()


class StepBar:
    """A rich bar of `total` steps on stderr when it is a terminal (else nothing at all),
    erased by close(). update(done) redraws only when the percentage changes."""

    def __init__(self, total: int, what: str, show: bool = True):
        self.total, self._pct, self.p = max(total, 1), -1, None
        if not (show and on_terminal()):
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
        self.p = Progress(TextColumn(f"  {what}"), BarColumn(), MofNCompleteColumn(), TextColumn("steps"),
                          TimeRemainingColumn(), console=_console(), transient=True)
        self.task = self.p.add_task(what, total=total)
        self.p.start()

    def update(self, done: int) -> None:
        if self.p is None:
            return
        pct = 100 * done // self.total
        if pct != self._pct:
            self._pct = pct
            self.p.update(self.task, completed=done)

    def close(self) -> None:
        if self.p is not None:
            self.p.stop()
            self.p = None


class FleetStatus:
    """The live line of `cornet run` (see the module doc)."""

    def __init__(self, session, keys, fleet, K: int, telemetry: bool = True):
        import zenoh
        self._PUT = zenoh.SampleKind.PUT
        self.fleet, self.K = fleet, K
        self.ids = list(fleet.scenario.agent_ids)
        self.expected = node_ids(self.ids)
        self.alive: set[int] = set()
        self.lost: set[int] = set()
        self.progress: dict[int, int] = {}
        self.faults = 0
        self.invalid = 0          # progress / telemetry samples that did not decode: dropped, shown
        self._rows: dict[int, tuple[int, np.ndarray]] = {}      # agent -> (step, row) newest
        self._x0: dict[int, np.ndarray] = {}                     # step -> x0 (recent steps)
        self._lock = threading.Lock()
        self._e_hist: list[tuple[float, float]] = []             # (t, max |e|) of refreshes
        self._rate: list[tuple[float, int]] = []
        self.t0 = time.monotonic()
        A = fleet.agents
        self._dims = {i: wire.agent_row_widths(A[i].n, A[i].q, A[i].m, A[i].nz, A[i].p1, A[i].p2) for i in self.ids}
        self._nx0 = fleet.leader.A0d.shape[0]
        self._subs = [
            session.liveliness().declare_subscriber(keys.alive_all, self._on_alive, history=True),
            session.declare_subscriber(keys.progress_all, self._on_progress),
            session.declare_subscriber(keys.faults, self._on_fault),
        ]
        # a secure fleet's launcher is sent no telemetry (its role, shared/policy.py), and holds no
        # key to authenticate a batch (coordinator/runtime/telemetry_guard.py): none is shown
        if telemetry:
            self._subs.append(session.declare_subscriber(keys.telemetry_all, self._on_telemetry))
        from rich.live import Live
        self._live = Live("", console=_console(), transient=True, refresh_per_second=4)
        self._live.start()

    # ------------------------------------------------------------------ callbacks: store only
    def _on_alive(self, smp) -> None:
        a = parse_alive(str(smp.key_expr))
        if a is None or a[0] == "coordinator":
            return
        with self._lock:
            if smp.kind == self._PUT:
                self.alive.add(a[1])
            elif a[1] in self.alive:
                self.alive.discard(a[1])
                self.lost.add(a[1])

    def _on_progress(self, smp) -> None:
        try:
            msg = wire.decode_progress(smp.payload.to_bytes())
        except wire.Invalid:
            self.invalid += 1
            return
        self.progress[msg.sender] = max(self.progress.get(msg.sender, -1), msg.step)

    def _on_telemetry(self, smp) -> None:
        nid = node_of_key(str(smp.key_expr))
        if nid is None:
            return
        try:
            if nid == LEADER_ID:
                steps, rows = wire.decode_telemetry(smp.payload.to_bytes(), wire.TELEM_LEADER, 0, self._nx0)
                with self._lock:
                    for k, x0 in zip(steps.tolist(), rows):
                        self._x0[k] = x0
                    if len(self._x0) > 4096:
                        for k in sorted(self._x0)[:2048]:
                            del self._x0[k]
            elif nid in self._dims:
                steps, rows = wire.decode_telemetry(smp.payload.to_bytes(), wire.TELEM_AGENT, nid,
                                                    sum(self._dims[nid]))
                self._rows[nid] = (int(steps[-1]), rows[-1])
        except wire.Invalid:
            self.invalid += 1

    def _on_fault(self, smp) -> None:
        self.faults += 1

    # ------------------------------------------------------------------ drawing
    def max_abs_e(self) -> float | None:
        """The largest |e_i| over the agents' newest rows whose leader row is in."""
        worst = None
        with self._lock:
            rows, x0 = dict(self._rows), self._x0
            for i, (k, row) in rows.items():
                if k not in x0:
                    continue
                n, q = self._dims[i][0], self._dims[i][1]
                e = float(np.max(np.abs(tracking_error(self.fleet.agents[i], row[:n], row[n:n + q], x0[k]))))
                worst = e if worst is None else max(worst, e)
        return worst

    def text(self) -> str:
        now = time.monotonic()
        with self._lock:
            alive, lost = set(self.alive), set(self.lost)
        up = [n for n in self.expected if n in alive]
        live = [n for n in self.expected if n in alive and n in self.progress]
        if not self.progress or len(up) < len(self.expected) and not lost:
            s = f"starting: {len(up)} of {len(self.expected)} nodes up"
            missing = [n for n in self.expected if n not in alive]
            if missing and now - self.t0 > MISSING_AFTER:
                names = ", ".join("leader" if n == 0 else str(n) for n in missing[:12])
                s += f"; missing: {names}" + (" ..." if len(missing) > 12 else "")
            return s
        done = {n for n, k in self.progress.items() if k >= self.K - 1}     # finished: not lost
        lost -= done
        k = min((self.progress[n] for n in live if n not in done), default=self.K - 1) + 1
        self._rate.append((now, k))
        while len(self._rate) > 2 and now - self._rate[0][0] > 2.0:
            self._rate.pop(0)
        (t_a, k_a), (t_b, k_b) = self._rate[0], self._rate[-1]
        rate = max(0.0, (k_b - k_a) / (t_b - t_a)) if t_b > t_a else 0.0
        e = self.max_abs_e()
        if e is not None:
            self._e_hist.append((now, e))
        self._e_hist = [(t, v) for t, v in self._e_hist if now - t <= E_WINDOW]
        e_recent = max((v for _, v in self._e_hist), default=None)
        parts = [f"step {k}/{self.K}", f"{rate:.0f} steps/s",
                 "max|e_i| " + ("-" if e_recent is None else f"{e_recent:.1e}"),
                 f"lost {len(lost - alive)}" + (f" (back {len(lost & alive)})" if lost & alive else ""),
                 f"faults {self.faults}"] + ([f"bad samples {self.invalid}"] if self.invalid else [])
        return " · ".join(parts)

    def refresh(self) -> None:
        if self._live is not None:
            self._live.update(self.text())

    def close(self) -> None:
        """Erase the line and stop listening (before the summary is printed); idempotent."""
        if self._live is None:
            return
        self._live.stop()
        self._live = None
        for s in self._subs:
            s.undeclare()
