"""`cornet agent --id I`: one agent as its own process, talking only over Zenoh.

The wiring of the agent's parts: `AgentStep` knows the math (agent/step.py), the
neighbour table knows which r_j may be used for step m (agent/neighbours.py), the loop
knows time and grants (agent/loop.py), the node knows the session and the coordinator's
clock (agent/node.py). Per step k the agent

    measures y_s, y_d from its plant, observe(k) -> u, yhat, r; publishes (k, y_d, yhat)
    collects the in-neighbours' r_j of step m = k - delay (leader: y_d0), by step index
    advance(count, weights, r_nb); actuates u

The plant is an adapter (agent/adapters.py, `--plant sim|zenoh|mujoco:FILE|MODULE:FACTORY`,
docs/plants.md). A step without a measurement applies the scenario's `on_plant_loss`
action (hold or zero u), observes nothing, publishes nothing and is counted (`plant_lost`);
realtime goes on, lockstep (where the plant is the clock) ends the agent with status 5.

lockstep: waits for exactly the values of step m (and for the coordinator's grant, so it
never runs more than a window ahead of the slowest node); a neighbour that is dead
(liveliness token gone) or silent for `timeout` s is an absent edge for that step.
realtime: absolute deadlines t0 + k dt on time.monotonic(); a step whose deadline has
passed is skipped (counted as an overrun; plant and observer model propagated with u held), the advance of step k runs
at the start of period k + 1 with r_j of the newest step m' in [m - stale, m] that has
arrived, paired with the agent's own value of the same step m'; no such value -> absent
edge (counted as stale).

Imports numpy, msgpack and zenoh only: no scipy, rerun or matplotlib (tests check).
The protocol (keys, readiness barrier, grant window) is in docs/runtime.md.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import zenoh

from shared import wire
from shared.bundle import AgentBundle
from shared.cli_args import OneLineParser, check_rerun_sink, check_writable, int_in
from shared.errors import ScenarioError
from shared.edge_slots import edge_slot
from shared.keys import FleetKeys
from shared.out_mac import attach
from agent import checkpoint, loop
from agent.horizon import beyond_horizon
from agent.neighbours import NeighbourTable, quiet_steps
from agent.node import (T_ASSIGN, Node, add_node_args, control_sample, fetch_bundle, link_keys, load_bundle_file, out_keys,
                        out_sample)
from agent.adapters import AdapterOptions, SimPlant, open_plant
from agent.step import AgentStep
from agent.secure_io import setup as setup_secure
from agent.zenoh_io import make_config

CHECKPOINT_EVERY = 25     # steps between two checkpoints (--checkpoint)
DEFAULT_MEAS_STALE = 2    # realtime: oldest measurement used, in steps (--meas-stale)


class NonFinite(RuntimeError):
    """The agent's own state (observer z or plant x) is no longer finite."""


class PlantLost(RuntimeError):
    """Lockstep: no measurement within the timeout (or the plant's token went)."""


PLANT_LOST_EXIT = 5


class AgentNode(Node):
    """One agent: its plant and step, its neighbour table, and the Zenoh handles of both."""

    role = "agent"

    def __init__(self, session, keys, bundle: AgentBundle, run_mode: str, plant: str | None = None,
                 meas_stale: int = 2, host=None, kernel: str = "numpy", plant_key: bytes | None = None):
        super().__init__(session, keys, bundle.agent_id, run_mode, host)
        b = bundle
        self.b = b
        # plant_key: a secure fleet's plant link key (a plant process's measurements and
        # this agent's commands tagged, shared/out_mac.py); refusals counted at this agent
        self.plant_options = AdapterOptions(run_mode=run_mode, session=session, keys=keys, meas_stale=meas_stale,
                                            link_key=plant_key, bad=self.c.bad)
        if kernel == "c":        # the generated C step and plant through cffi (agent/c_kernel.py)
            from agent.c_kernel import step_and_plant
            self.step, self.plant = step_and_plant(b, "c", plant, self.plant_options)
        else:
            self.step = AgentStep(b)
            self.plant = open_plant(plant, b, self.plant_options)
        self.sim = self.plant.plant if isinstance(self.plant, SimPlant) else None   # state in this process
        self._hold = getattr(self.plant, "hold", self.plant.actuate)
        self._zero_on_loss = b.on_plant_loss == "zero"
        self.delay = int(b.delay)
        self.nb_subs: dict[int, object] = {}      # src -> subscriber
        self.tokens: dict[tuple[int, int], tuple] = {}   # (src, slot) -> (switch step, edge token)
        self.nt = NeighbourTable(b.p2, self.c, prepared=b.prepared, realtime=run_mode == "realtime",
                                 subscribe=self._subscribe, unsubscribe=self._unsubscribe,
                                 confirm=self._confirm, release=self._release, resubscribe=self._resubscribe)
        self.log = None                           # agent.rerun_log.AgentSideLogger (--rerun)
        self.ckpt_path: str | None = None         # checkpoint file (written atomically)
        self.ckpt_every = CHECKPOINT_EVERY
        self.tel = wire.TelemetryBatch(wire.TELEM_AGENT, self.id, wire.agent_row_widths(b.n, b.q, b.m, b.nz, b.p1, b.p2),
                                       self.put_telemetry, self.tel_batch)
        # a plant without ground truth: rows of what is measured and computed only
        self.tel_m = wire.TelemetryBatch(wire.TELEM_MEASURED, self.id,
                                         wire.agent_row_widths(b.n, b.q, b.m, b.nz, b.p1, b.p2, truth=False),
                                         self.put_telemetry, self.tel_batch)
        # the step whose z the lockstep computation reached (the row's `exact` flag): z[k] is
        # exact when the advance of k - 1 used exactly the values of its step from every
        # neighbour of the assignment; a prediction, a rejoin or a missing value leaves it behind
        self._exact_step = 0
        self._exact = np.zeros(1)
        self.y_s = np.zeros(b.p1)
        self.y_d = np.zeros(b.p2)
        self._slot_steps = np.full(self.delay + 1, -1, dtype=np.int64)  # which step AgentStep's own slot holds
        self._prev = -1                           # realtime: last executed step, its advance pending
        self._residual = b.own_ref == "residual"
        self._stale = 0
        self._timeout = 0.0
        # the collectors of the step body's second half, bound once (no method object a step)
        self._take_lockstep, self._take_realtime = self._collect_lockstep, self._collect_realtime
        q, me = self.inbox, self.id
        holder = host if host is not None else self      # whoever verifies (a host: once for all)
        self._subs.append(session.declare_subscriber(keys.assign(self.id), control_sample(
            holder, T_ASSIGN, me, keys.assign(self.id), q, self.c.bad)))

    def set_window(self, H: int) -> None:
        self.nt.set_window(H)

    def _body(self) -> dict:
        body = super()._body()
        body["confirmed"] = sorted(self.tokens)       # the edge tokens this receiver declared (src, s)
        more = getattr(self.plant, "counters", None)     # a plant process's client: its own counts
        if more is not None:
            body.update(more())
        return body

    # ------------------------------------------------------------------ Zenoh side of the table
    def _subscribe(self, j: int) -> None:
        if self.host is not None:          # the host holds one subscription per source
            self.host.subscribe(self, j)
            return
        q = self.inbox
        self.nb_subs[j] = self.s.declare_subscriber(
            self.keys.out(j), out_sample(self, j, q, (self.out_recv or {}).get(j), self.id))

    def _unsubscribe(self, j: int) -> None:
        if self.host is not None:
            self.host.unsubscribe(self, j)
            return
        self.nb_subs.pop(j).undeclare()

    def _resubscribe(self, j: int) -> None:
        """The subscription to j declared again (agent/neighbours.py resubscribe_due)."""
        if self.host is not None:
            self.host.resubscribe(j)
            return
        self._unsubscribe(j)
        self._subscribe(j)

    def send_out(self, data: bytes) -> None:
        """Publish OUT (with a tag per receiver in a secure fleet, shared/out_mac.py); a host
        also hands it in memory to its own agents hearing this one."""
        if self.out_send is None:
            self.pub_out.put(data)
        else:
            self.pub_out.put(data, attachment=attach(self.out_send, data))
        if self.host is not None:
            self.host.deliver(self.id, data)

    def _confirm(self, j: int, s: int) -> None:
        # one token per (source, slot): a token still held on the slot (a pending switch
        # s - R, or s announced again) is declared anew, a new PUT (shared/edge_slots.py)
        k = (j, edge_slot(s))
        old = self.tokens.pop(k, None)
        if old is not None:
            old[1].undeclare()
        self.tokens[k] = (s, self.s.liveliness().declare_token(self.keys.edge_token(j, self.id, s)))

    def _release(self, j: int, s: int) -> None:
        k = (j, edge_slot(s))
        held = self.tokens.get(k)
        if held is not None and held[0] == s:     # not a later switch's token on the slot
            del self.tokens[k]
            held[1].undeclare()

    # ------------------------------------------------------------------ messages
    def on_out(self, src: int, data: bytes) -> None:
        self.nt.receive(src, data)

    def on_assign(self, data: bytes) -> None:
        try:
            s, graph, nbrs = wire.decode_assign(data)
        except wire.Invalid as exc:
            self.c.bad(exc.reason)
            return
        self.nt.announce(s, graph, nbrs)

    def on_dead(self, nid: int) -> None:
        self.nt.on_dead(nid)
        if self.log is not None:
            self.log.text(max(self.done, 0), f"node {nid} lost (liveliness)", "WARN")

    def on_alive(self, nid: int) -> None:
        self.nt.on_alive(nid)

    def on_rejoin(self, nid: int, step: int) -> None:
        self.nt.on_rejoin(nid, step)
        if self.log is not None:
            self.log.text(max(self.done, 0), f"node {nid} rejoins at step {step}")

    # ------------------------------------------------------------------ own state
    def check_finite(self, k: int, truth) -> None:
        x = 0.0 if truth is None else truth[0].sum()
        if not np.isfinite(self.step.z.sum() + x):
            raise NonFinite(f"agent {self.id}: own state became non-finite at step {k} "
                            f"(observer z or plant x; the design diverges at this dt/eps); stopping")

    def _telemetry(self, k: int, truth) -> None:
        st = self.step
        self._exact[0] = 1.0 if self._exact_step == k else 0.0
        if truth is not None:
            self.tel.add(k, truth[0], truth[1], st.u, st.z, self.y_s, self.y_d, st.yhat, self._exact)
        else:
            self.tel_m.add(k, st.u, st.z, self.y_s, self.y_d, st.yhat, self._exact)

    def _advanced(self, k: int, exact: bool) -> None:
        """The advance of step k is done: z is z[k + 1], by the lockstep computation or not."""
        if exact:
            self._exact_step = k + 1

    def plant_lost(self, k: int) -> None:
        """Step k without a measurement: the safe action (docs/plants.md). u is held or set
        to zero, the observer propagates its model with it (no measurement, as an overrun),
        the plant is commanded; nothing is published for step k, so the neighbours count
        this agent's edge stale for it."""
        st = self.step
        if self._zero_on_loss:
            st.u.fill(0.0)
        st.predict()
        self.plant.actuate(k, st.u)
        self.c.plant_lost += 1
        if self.c.plant_lost == 1:
            print(f"cornet agent {self.id}: no measurement from the plant for step {k}: "
                  f"on_plant_loss = {self.b.on_plant_loss!r}", file=sys.stderr, flush=True)
            if self.log is not None:
                self.log.text(k, f"plant lost at step {k}: {self.b.on_plant_loss}", "WARN")
        self.done = k

    def write_checkpoint(self, k: int, z_step: int) -> None:
        """Plant state after step k (the plant in this process only; an outside plant keeps
        its own), u[k], and the observer state z of step z_step."""
        st, pl = self.step, self.sim
        x, w = (pl.x, pl.w) if pl is not None else (np.zeros(0), np.zeros(0))
        checkpoint.write(self.ckpt_path, checkpoint.Checkpoint(k, x, w, st.u, st.z, z_step))

    def restore(self, k0: int) -> str:
        """A restarted agent: the simulated plant from the checkpoint, carried to step k0 with
        the checkpointed u held (the plant kept running while the process was down), and the
        observer state of the checkpoint predicted to step k0 with the same u (its model and
        the plant move together, so the estimate error is the checkpoint's, propagated). An
        unreadable or missing checkpoint: plant from x_init carried with u = 0, observer afresh.
        A plant outside this process kept its own state: only the observer is restored, and
        the plant is told the u held up to step k0 (a lockstep plant process catches up)."""
        if self.sim is None:
            return self._restore_observer(k0)
        pl, b, st = self.sim, self.b, self.step
        k_c, u, z, z_step = -1, np.zeros(b.m), None, None
        what = "no checkpoint: plant from x_init, observer afresh"
        if self.ckpt_path and Path(self.ckpt_path).exists():
            try:
                ck = checkpoint.read(self.ckpt_path, {"x": pl.x.shape, "w": pl.w.shape, "u": (b.m,),
                                                      "z": st.z.shape})
            except Exception as exc:      # any corruption: said in the rejoin line, run goes on
                what = f"checkpoint unreadable ({exc}): plant from x_init, observer afresh"
            else:
                k_c, u, z, z_step = ck.step, ck.u, ck.z, ck.z_step
                np.copyto(pl.x, ck.x)
                np.copyto(pl.w, ck.w)
                what = f"plant and observer from the checkpoint of step {k_c}"
        for _ in range(max(0, k0 - (k_c + 1))):
            pl.actuate(u)
        if z is not None:
            np.copyto(st.z, z)
            np.copyto(st.u, u)
            for _ in range(max(0, k0 - z_step)):
                st.predict()
        return f"{what}, carried to step {k0} with u held"

    def _restore_observer(self, k0: int) -> str:
        b, st = self.b, self.step
        what = "no checkpoint: observer afresh"
        u = np.zeros(b.m)
        if self.ckpt_path and Path(self.ckpt_path).exists():
            try:
                ck = checkpoint.read(self.ckpt_path, {"x": (0,), "w": (0,), "u": (b.m,), "z": st.z.shape})
            except Exception as exc:      # any corruption: said in the rejoin line, run goes on
                what = f"checkpoint unreadable ({exc}): observer afresh"
            else:
                u = ck.u
                np.copyto(st.z, ck.z)
                np.copyto(st.u, ck.u)
                for _ in range(max(0, k0 - ck.z_step)):
                    st.predict()
                what = f"observer from the checkpoint of step {ck.step}"
        if k0 > 0:
            self._hold(k0 - 1, u)
        return f"{what} (the plant runs outside this process), predicted to step {k0} with u held"

    def _log_step(self, k: int, count: int) -> None:
        self.log.scalar(k, "r", self.step.r)
        self.log.scalar(k, "in_degree", [float(self.nt.weights[:count].sum())])

    # ------------------------------------------------------------------ lockstep
    def collect_lockstep(self, m: int, timeout: float) -> int:
        """Wait (handling messages) until no r_j[m] of a live current neighbour is missing, or
        `timeout` s; then take what has arrived (agent/neighbours.py)."""
        nt = self.nt
        nt.lo = m
        t_end = None
        while nt.missing(m) and self.rejoin_to is None:
            now = time.monotonic()
            if t_end is None:
                t_end = now + timeout
            elif now > t_end:
                self.c.timeouts += 1
                break
            self.pump(min(0.05, t_end - now))
            for n in (self.host.all if self.host is not None else (self,)):
                n.progress()       # still here while waiting (a secure coordinator's silence rule)
        return nt.take_lockstep(m)

    def _execute_lockstep(self, k: int) -> None:
        self.publish_lockstep(k)
        self.complete_lockstep(k)

    # ------------------------------------------------------------------ the step body (both modes)
    def _publish(self, k: int, realtime: bool) -> bool:
        """The first half of step k in either mode: measure, observe, publish OUT(k) and
        telemetry, actuate u[k] = Ku z[k] (known now: before waiting for the neighbours, so a
        plant process computes meas[k+1] meanwhile; the advance does not change u[k]).
        Realtime also keeps its own value of step k (neighbour values are paired with it).
        False: no measurement (plant_lost has been counted; what follows is the mode's)."""
        step, plant = self.step, self.plant
        ys, yd = self.y_s, self.y_d
        if not plant.measure(k, ys, yd):
            self.plant_lost(k)
            return False
        step.observe(k, ys, yd)
        truth = plant.truth()
        self.check_finite(k, truth)
        if realtime:
            self._slot_steps[k % (self.delay + 1)] = k
            self.nt.record_own(k, step.r if self._residual else yd)
        self.send_out(wire.encode_out(self.id, k, yd, step.yhat))
        self._telemetry(k, truth)
        plant.actuate(k, step.u)
        return True

    def _advance(self, k: int, collect) -> None:
        """The second half of step k in either mode: the assignments in force at m = k - delay,
        the neighbour values `collect(m)` takes -> (count, exact), and the advance."""
        nt = self.nt
        m = k - self.delay
        count = 0
        exact = True
        if m >= 0:
            if nt.pending and nt.pending[0][0] <= m:
                nt.apply_assignments(m)
            count, exact = collect(m)
        self.step.advance(count, nt.weights, nt.r_nb)
        self._advanced(k, exact)
        if self.log is not None:
            self._log_step(k, count)

    # ------------------------------------------------------------------ lockstep
    def publish_lockstep(self, k: int) -> None:
        """First half of lockstep step k (`_publish`); no measurement ends the agent."""
        if not self._publish(k, False):
            why = getattr(self.plant, "lost_reason", "") or f"none within {self.plant_options.timeout:g} s"
            raise PlantLost(f"agent {self.id}: no measurement for step {k} ({why}); safe action "
                            f"{self.b.on_plant_loss!r} commanded; leaving the fleet (lockstep: the plant is the clock)")

    def _collect_lockstep(self, m: int) -> tuple[int, bool]:
        nt = self.nt
        count = 0
        if nt.cur and m >= nt.joined:   # own values of steps < joined do not exist
            count = self.collect_lockstep(m, self._timeout)
        nt.lo = m + 1
        return count, count == len(nt.cur)

    def complete_lockstep(self, k: int) -> None:
        """Second half: collect r_j[k - delay] and advance (a host runs every agent's first
        half before any second half, so co-hosted values are there without waiting)."""
        self._advance(k, self._take_lockstep)
        self.done = k
        if self.ckpt_path and k % self.ckpt_every == 0:
            self.write_checkpoint(k, k + 1)      # after the advance: z[k+1]

    def _jump(self, k: int, J: int) -> None:
        """Rejoin at step J > k (after a pause): the plant keeps physical time with u held,
        the observer's model is propagated with it; neighbour values of steps < J are never used."""
        for kk in range(k, J):
            self._hold(kk, self.step.u)
            self.step.predict()        # the observer's model keeps time too (u held)
        self.nt.jumped(J, self.delay)
        self.done = J - 1
        self.c.rejoins += 1
        self.progress(force=True)
        if self.log is not None:
            self.log.text(J, f"rejoined at step {J} (skipped {J - k} steps, u held)")

    def begin_lockstep(self, timeout: float, k0: int = 0) -> None:
        self._timeout = timeout
        self.nt.joined = k0
        self.nt.lo = max(self.nt.lo, k0 - self.delay)

    def run_lockstep(self, K: int, timeout: float, k0: int = 0) -> None:
        self.begin_lockstep(timeout, k0)
        loop.run_lockstep(self, K, timeout, self._execute_lockstep, self._jump, k0)

    # ------------------------------------------------------------------ realtime
    def _execute_realtime(self, k: int) -> None:
        if self._prev >= 0:            # advance of step k-1 at the start of period k
            self._advance_rt(self._prev)
            self._prev = -1
        if not self._publish(k, True):
            # no measurement fresh enough: the safe action, and on; the neighbour window
            # moves with the clock as if step k had advanced, so that the neighbours' samples
            # of the steps to come are stored as what they are (they were counted invalid,
            # "ahead", while the window stood at the last advance)
            self.nt.lo = max(self.nt.lo, k - self.delay + 1 - self._stale)
            return
        self._prev = k
        self.done = k
        if self.ckpt_path and k % self.ckpt_every == 0:
            self.write_checkpoint(k, k)          # the advance of step k is still pending: z[k]

    def _skip_realtime(self, k: int, late: int) -> None:
        """Periods that passed unexecuted: the plant keeps physical time with u held, and so
        does the observer's model (no catch-up); their telemetry rows are sent all the same
        (the plant lived through them), so the recording covers every step."""
        if self._prev >= 0:
            self._advance_rt(self._prev)
            self._prev = -1
        step, ys, yd, plant = self.step, self.y_s, self.y_d, self.plant
        in_agent = getattr(plant, "hold", None) is None    # a plant without hold: it lives through the periods here
        for kk in range(k, k + late):
            if in_agent and plant.measure(kk, ys, yd):
                self._telemetry(kk, plant.truth())
                plant.actuate(kk, step.u)     # the plant keeps physical time, u held,
            else:
                self._hold(kk, step.u)
            step.predict()                    # and so does the observer's model (no catch-up)
        self.done = k + late - 1

    def _settle_realtime(self) -> None:
        if self._prev >= 0:
            self._advance_rt(self._prev)

    def _collect_realtime(self, m: int) -> tuple[int, bool]:
        nt = self.nt
        if beyond_horizon(m, self.horizon):    # the coordinator is gone: assignment held
            self.c.held += 1
        nt.own_slot_step = int(self._slot_steps[m % (self.delay + 1)])
        late = self.c.late
        count = 0
        if nt.cur and m >= nt.joined:
            count = nt.take_realtime(m, self._stale)
        nt.lo = m + 1 - self._stale
        # exact: every neighbour's value of step m itself (none older), own slot of step m
        return count, count == len(nt.cur) and self.c.late == late and nt.own_slot_step == m

    def _advance_rt(self, kp: int) -> None:
        self._advance(kp, self._take_realtime)

    def begin_realtime(self, stale: int, k0: int = 0) -> None:
        self._stale = stale
        self.nt.quiet = quiet_steps(float(self.start_info["dt"]))
        self._prev = -1
        self._slot_steps.fill(-1)
        self.nt.own_slot_step = -1
        self.nt.joined = k0

    def run_realtime(self, K: int, stale: int, k0: int = 0) -> None:
        self.begin_realtime(stale, k0)
        loop.run_realtime(self, K, self._execute_realtime, self._skip_realtime, self._settle_realtime, k0)


def prepare_run(node: AgentNode, run_mode: str, rejoin: bool, rerun: str | None = None,
                run_id: str = "") -> int:
    """After the start (or rejoin) message: ring length, mode check, the agent's own Rerun
    logger, and for a restarted agent its restored state. Returns the first step k0."""
    info = node.start_info
    node.set_window(int(info["ring"]))
    if info.get("mode", run_mode) != run_mode:
        raise ScenarioError(f"agent {node.id}: the coordinator runs {info.get('mode')}, this agent {run_mode}")
    if rerun:     # imported only here: without --rerun-connect the agent never loads rerun
        from agent.rerun_log import AgentSideLogger
        node.log = AgentSideLogger(node.id, run_id, rerun, dt=float(info["dt"]))
    node.plant_options.timeout = float(info["timeout"]) if "timeout" in info else node.plant_options.timeout
    if not node.lockstep:
        node.plant_options.clock = node.realtime_clock()
    k0 = 0
    if rejoin:
        k0, node.rejoin_to = node.rejoin_to, None
        if not node.lockstep:      # realtime: start at the step the clock is at
            t0, dt = node.realtime_clock()
            k0 = max(k0, int((time.monotonic() - t0) / dt) + 1)
        what = node.restore(k0)
        node.c.rejoins += 1
        print(f"cornet agent {node.id}: rejoins at step {k0}: {what}", file=sys.stderr, flush=True)
    return k0


def build_parser():
    """The command line of this node: what its main parses and what a launch plan writes."""
    p = OneLineParser(prog="cornet agent", description="run one agent process")
    p.add_argument("--id", type=int_in(1, 2 ** 31 - 1), required=True, help="agent id (as in the scenario)")
    add_node_args(p)
    p.add_argument("--checkpoint", metavar="FILE", help="write the plant state to FILE every 25 steps "
                   "(atomically: tmp file + rename); with --rejoin, restore it")
    p.add_argument("--rejoin", action="store_true", help="this process restarts a dead agent: wait for the "
                   "coordinator's rejoin step instead of the start of the run (docs/faults.md)")
    p.add_argument("--rerun-connect", metavar="URL", help="log this agent's own entities (agents/<id>/agent/...) "
                   "to a Rerun viewer URL or FILE.rrd, into the run's recording (--run-id)")
    p.add_argument("--plant", metavar="SPEC", default=None,
                   help="the plant adapter: sim, zenoh (a `cornet plant` process), mujoco:FILE.xml or MODULE:FACTORY "
                        "(default: the scenario's [agent.plant] adapter, else sim; docs/plants.md)")
    p.add_argument("--meas-stale", type=int, default=DEFAULT_MEAS_STALE, metavar="STEPS",
                   help="realtime: use a measurement at most this many steps old (default "
                        f"{DEFAULT_MEAS_STALE}); older: the on_plant_loss action")
    p.add_argument("--kernel", choices=("numpy", "c"), default="numpy",
                   help="the step: numpy (agent/step.py, the reference) or the C kernel generated from the bundle "
                        "(needs cffi and a C compiler; what a C agent computes, bit for bit; docs/embedded.md)")
    return p


def main(argv: list[str]) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.meas_stale < 0:
        raise ScenarioError(f"--meas-stale {args.meas_stale} must be >= 0")
    check_writable(args.checkpoint, "--checkpoint", parent_exists=True)
    check_rerun_sink(args.rerun_connect)
    keys = FleetKeys(args.fleet)
    conf = make_config(args)
    secure = setup_secure(args, f"agent/{args.id}", conf)   # files and config checked before the session
    refused: list = []
    with zenoh.open(conf) as session:
        if args.bundle:
            bundle = load_bundle_file(args.bundle)
        else:
            bundle = fetch_bundle(session, keys, args.id, args.wait, plant=args.plant,
                                  verifier=secure and secure.verifier, refused=refused)
        if not isinstance(bundle, AgentBundle) or bundle.agent_id != args.id:
            raise ScenarioError(f"bundle is not agent {args.id}'s")
        node = AgentNode(session, keys, bundle, args.run_mode, plant=args.plant, meas_stale=args.meas_stale,
                         kernel=args.kernel, plant_key=link_keys(args, "plant").get(args.id))
        node.verifier = secure and secure.verifier
        for _ in refused:            # served bundles refused (counted as invalid "bundle")
            node.c.bad("bundle")
        keyed = out_keys(args, [args.id])
        if keyed:                    # OUT authenticated end to end (before any subscription)
            node.out_send, node.out_recv = keyed[args.id]
        node.report_key = link_keys(args, "progress").get(args.id)
        node.ckpt_path = args.checkpoint
        node.coordinator_wait = args.wait
        ready = getattr(node.plant, "wait_ready", None)
        if ready is not None and not ready(args.wait):   # a plant process: alive before this agent is
            print(f"cornet agent {args.id}: no plant process (cornet plant --id {args.id}) within {args.wait:g} s",
                  file=sys.stderr)
            return 3
        node.declare_alive()
        try:
            node.wait_rejoin(args.wait) if args.rejoin else node.wait_start(args.wait)
        except TimeoutError as exc:
            print(f"cornet agent: {exc}", file=sys.stderr)
            return 3
        info = node.start_info
        K = int(info["steps"])
        k0 = prepare_run(node, args.run_mode, args.rejoin, args.rerun_connect, args.run_id or args.fleet)
        try:
            if node.lockstep:
                node.run_lockstep(K, float(info["timeout"]), k0)
            else:
                node.run_realtime(K, int(info["stale"]), k0)
        except NonFinite as exc:
            print(f"cornet agent {args.id}: error: {exc}", file=sys.stderr, flush=True)
            return 4         # the token goes with the session: neighbours drop the edge at once
        except PlantLost as exc:
            print(f"cornet agent {args.id}: error: {exc}", file=sys.stderr, flush=True)
            node.progress(force=True)
            return PLANT_LOST_EXIT
        finally:
            node.tel.flush()           # the last rows of telemetry, also after a failure
            node.tel_m.flush()
            node.plant.close()
            if node.log is not None:
                node.log.close()
        node.finish(float(info.get("linger", 10.0)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
