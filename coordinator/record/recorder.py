"""The fleet's Rerun recording: telemetry joined by step, batched into columns.

One Rerun recording per run: application id ``cornet``, recording id = the run id, so that
what several processes or hosts log under the same run id merges into one recording in
the viewer (``rerun a.rrd b.rrd``, or several streams into one live viewer).

`FleetRecorder` is fed ground-truth telemetry in any order (agent samples and leader
samples of a step may arrive separately, over the network). It computes the tracking
error itself once both halves of a step are there, because agents never see x0:

    e_i[k]              = Ds x_i + Dw w_i + D0 x0                 (agent.plant.tracking_error)
    estimate_error_i[k] = W [x_i; w_i; x0] - E z_i                (xbar - xbar_hat)

and sends everything with ``send_columns`` every `batch_steps` steps (and on flush/close),
never one ``log`` call per sample. Entity tree, timelines, blueprint and sinks are
documented in docs/rerun.md.

Rerun is imported lazily (`_rerun`), so parsing the command line of `cornet run` does not
load it; the agent side (`agent.rerun_log.AgentSideLogger`) is what an agent process
imports, only when it is given ``--rerun URL``.

The blueprint is coordinator/record/blueprint.py, the options `cornet run`, `simulate` and
`coordinator` share are coordinator/record/options.py, and a one-process harness is
``python -m coordinator.record.harness``.
"""
from __future__ import annotations

import atexit
import contextlib
import heapq
import socket
import sys
import threading

import numpy as np

from shared.errors import ScenarioError
from shared.names import run_id as make_run_id
from shared.names import safe_name
from agent.rerun_log import APPLICATION_ID, DEFAULT_GRPC_PORT, _rerun, _time_columns
from agent.plant import tracking_error_rows
from coordinator.record.rrd_rotation import Fanout, Rotation

LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")

from coordinator.record.agent_buffer import AgentBuffer
from coordinator.record.blueprint import default_blueprint, log_topology, _names
from coordinator.signals import _critical
from coordinator.record.options import check_recording_options, rotate_bytes_of



class FleetRecorder:
    """Write one Rerun recording of a fleet run (application id ``cornet``, recording id
    `run_id`) to any of: an .rrd file, a live viewer, a gRPC server a viewer connects to later.

    Parameters
    ----------
    fleet
        Has ``.scenario`` (``.name``, ``.dt``, ``.agent_ids``), ``.agents`` (agent id ->
        `shared.bundle.AgentBundle`) and ``.leader`` (`LeaderBundle`): a
        `shared.design.FleetDesign`.
    run_id
        The Rerun recording id. Every process of the run that logs with the same id
        (`AgentSideLogger`) ends up in the same recording.
    rrd
        Path of an .rrd file to write (headless). Complete (footer and all) after `close`.
    connect
        URL of a running viewer, ``rerun+http://HOST:PORT/proxy``.
    serve
        Start a gRPC server (port `serve_port`) that viewers connect to later; its URL is
        printed and kept in `serve_url`. It buffers up to 1 GiB and stops at `close`.
    batch_steps
        Rows per entity per ``send_columns`` call: every buffer is sent as soon as one agent
        (or the leader) has `batch_steps` samples buffered, and on `flush` / `close`.
    serve_port
        Port of the gRPC server of `serve` (keyword only; an addition to the agreed interface).
    max_pending_steps
        How many leader samples are kept for joining late agent samples, and how many agent
        samples per agent may wait for their leader sample; past it the oldest waiting sample
        is dropped (its e is not recorded) and counted in `dropped`. Default 4 * batch_steps,
        at least 2000.
    record_every
        Decimation: only samples of steps k with k % record_every == 0 are recorded
        (keyword only). Topology and events are always recorded, at their own steps.
    rotate_bytes, rotate_seconds
        Rotation of the .rrd file (keyword only): a new file before the next batch would take
        the current one past `rotate_bytes` (coordinator/record/rrd_rotation.py), or once the run's
        time (k * dt) has passed the next multiple of `rotate_seconds`, checked at every batch sent. Files are named ``<stem>-0000.rrd``,
        ``<stem>-0001.rrd``, ... (`files`), each a complete recording of its own (footer,
        blueprint, entity names, the topology in force) with the same recording id, so that
        ``rerun run-*.rrd`` shows the whole run as one. Live sinks are not rotated.

    Notes
    -----
    Samples of step k may arrive in any order. Values are copied on arrival, so callers may
    reuse their arrays. The methods take a lock and may be called from several threads.
    `close` is idempotent and also runs at interpreter exit; for SIGTERM see `stop_on_signals`.
    """

    def __init__(self, fleet, run_id: str, rrd: str | None = None, connect: str | None = None,
                 serve: bool = False, batch_steps: int = 500, *, serve_port: int = DEFAULT_GRPC_PORT,
                 max_pending_steps: int | None = None, record_every: int = 1,
                 rotate_bytes: int | None = None, rotate_seconds: float | None = None):
        if not (rrd or connect or serve):
            raise ScenarioError("recorder: no sink; give at least one of --rrd FILE, --rerun-connect URL, --rerun-serve")
        check_recording_options(batch_steps=batch_steps, record_every=record_every, rotate_bytes=rotate_bytes,
                                rotate_seconds=rotate_seconds, serve_port=serve_port, connect=connect)
        rr, _ = _rerun()
        self._rr = rr
        self.run_id = safe_name(str(run_id))          # the recording id never carries '/', NUL, ...
        self.dt = float(fleet.scenario.dt)
        self.agent_ids = [int(i) for i in fleet.scenario.agent_ids]
        self.batch_steps = batch_steps
        self.max_pending = int(max_pending_steps or max(4 * batch_steps, 2000))
        self.C0 = np.asarray(fleet.leader.C0, float)
        self._agents = {i: AgentBuffer(fleet.agents[i], batch_steps) for i in self.agent_ids}
        from coordinator.record.bodies3d import MujocoBodies
        self._bodies = MujocoBodies({i: fleet.agents[i] for i in self.agent_ids})
        self._l_k = np.zeros(batch_steps, np.int64)
        self._l_x0 = np.zeros((batch_steps, self.C0.shape[1]))
        self._nl = 0
        self._x0: dict[int, np.ndarray] = {}      # the last max_pending leader states, by step
        from shared.exosystem import LeaderTrajectory
        self._leader_model = LeaderTrajectory(fleet.leader.A0d, fleet.leader.x_init)
        self.leader_computed = 0                  # leader states taken from the model (telemetry missing)
        self.dropped = 0
        self.samples = 0                          # agent + leader samples accepted
        self._lock = threading.Lock()
        self._closed = False
        self.serve_url: str | None = None
        self.record_every = record_every
        self._name = f"{fleet.scenario.name} ({self.run_id})"
        self._blueprint = default_blueprint(self.agent_ids, bodies=bool(self._bodies))
        self._last_topology: tuple | None = None   # rotation: the topology in force, re-logged in a new file
        self._topo_pending: list = []             # rotation: (k, seq, graph, edges) not yet reached by the data
        self._topo_seq = 0
        self._max_k = -1
        self.files: list[str] = []                # the .rrd files written (several when rotated)
        self._rotation = Rotation(rrd, rotate_bytes, rotate_seconds, self.dt) if rrd else None
        self._file: object | None = None          # the RecordingStream of the file sink
        streams = []
        if rrd:
            self._file = self._open_file(self._rotation.path())
            streams.append(self._file)
        sinks = []
        if connect:
            sinks.append(rr.GrpcSink(connect))
        if serve:
            server = rr.GrpcServerSink(port=int(serve_port))
            sinks.append(server)
            self.serve_url = server.uri
        if sinks:
            live = self._new_stream()
            live.set_sinks(*sinks, default_blueprint=self._blueprint)
            live.send_recording_name(self._name)
            streams.append(live)
        if self.serve_url:
            host = socket.gethostname()
            print(f"cornet recorder: serving run {self.run_id} at {self.serve_url}; open it with "
                  f"`rerun {self.serve_url.replace('0.0.0.0', host)}`", file=sys.stderr, flush=True)
        self._rec = Fanout(streams)
        self._streams = streams
        self._log_static_names()
        self._bodies.log_static(self._rec, self._rr)
        atexit.register(self.close)

    # ------------------------------------------------------------------ streams and rotation
    def _new_stream(self):
        rec = self._rr.RecordingStream(APPLICATION_ID, recording_id=self.run_id)
        # only the `step` and `sim_time` timelines; no wall-clock log_time/log_tick columns
        rec.set_log_tick_enabled(False)
        rec.set_log_time_enabled(False)
        return rec

    def _open_file(self, path: str):
        rec = self._new_stream()
        try:
            rec.set_sinks(self._rr.FileSink(path), default_blueprint=self._blueprint)
        except RuntimeError as exc:               # rerun: "Failed to create file: ..."
            raise ScenarioError(f"--rrd {path}: {' '.join(str(exc).split())}") from None
        rec.send_recording_name(self._name)
        self.files.append(path)
        return rec

    def _rotate_by_time(self, k: int) -> None:
        """Before a sample of step k is buffered (lock held): when k starts a new time slot,
        send what is buffered to the current file and start the next one at step k."""
        self._send_buffers(self._rr, self.dt)
        self._rotate(k)

    def _rotate_by_size(self, last_k: int) -> None:
        """After a batch (lock held): the next file when the current one has its size."""
        rot = self._rotation
        if rot is None or not rot.max_bytes:
            return
        self._file.flush()                        # the size on disk, not what is still queued
        if rot.due_by_size(self.files[-1]):
            self._rotate(last_k + 1)

    def _rotate(self, k: int) -> None:
        """Finish the current .rrd and start the next, from step k. The new file gets the
        static entity names and the topology in force, so that it is complete on its own."""
        rot = self._rotation
        old = self._file
        old.flush()
        old.disconnect()                          # footer: the finished file verifies on its own
        rot.advance(k)
        new = self._open_file(rot.path())
        self._streams[self._streams.index(old)] = new
        self._file = new
        self._rec = Fanout(self._streams)
        self._log_static_names(only=new)
        self._bodies.log_static(new, self._rr)
        if self._last_topology is not None:
            k, graph, edges = self._last_topology
            self._log_topology(k, graph, edges, to=new, note=" (in force when this file starts)")

    # ------------------------------------------------------------------ samples
    def add_agent_sample(self, agent_id: int, k: int, x, w, u, z, y_s, y_d, yhat) -> None:
        """Ground truth (x, w) and the agent's own values (u, z, y_s, y_d, yhat) of step k.
        y_s is not recorded (the agent's measurement; its information is in x and w).
        x = w = None: the plant reports no ground truth (a hardware adapter): y, yhat, u and
        the residual are recorded, e_i and the estimate error are not (an event says so once)."""
        if k % self.record_every:
            return                                # decimated: only every record_every-th step
        with self._guard():
            if self._closed:
                return
            self._seen(k)
            a = self._agents[agent_id]
            i = a.count
            if x is None:
                x, w = a.no_x, a.no_w
                if not a.said_no_truth:
                    a.said_no_truth = True
                    self._at(k)
                    self._rec.log("events", self._rr.TextLog(
                        f"k={k}: agent {agent_id}: its plant reports no ground truth; e_{agent_id} and its "
                        f"estimate error are not available (measured y, yhat, u and residual are recorded)",
                        level="WARN"))
            try:
                np.concatenate((x, w, u, z, y_d, yhat), out=a.rows[i])
            except ValueError:
                got = {n: np.shape(v) for n, v in zip(a.sizes, (x, w, u, z, y_d, yhat))}
                raise ValueError(f"recorder: agent {agent_id} step {k}: sample sizes {got}, "
                                 f"expected {a.sizes}") from None
            a.ks[i] = k
            a.count = i + 1
            self.samples += 1
            if i + 1 == self.batch_steps:
                self._send()

    def add_leader_sample(self, k: int, x0) -> None:
        """The group exosystem state x0 of step k (ground truth; leader/y = C0 x0)."""
        if k % self.record_every:
            return
        with self._guard():
            if self._closed:
                return
            self._seen(k)
            i = self._nl
            row = self._l_x0[i]
            row[:] = x0
            self._l_k[i] = k
            self._nl = i + 1
            self.samples += 1
            x0d = self._x0
            x0d[k] = row.copy()
            if len(x0d) > self.max_pending:
                del x0d[next(iter(x0d))]
            if i + 1 == self.batch_steps:
                self._send()

    # ------------------------------------------------------------------ events
    def topology(self, k: int, graph: str, edges: list[tuple[int, int, float]]) -> None:
        """The communication graph from step k on: (parent, child, weight), node 0 = leader.
        Logged as GraphNodes + directed GraphEdges under `topology`, and as a text entry
        (with the weights) under `events`; call it at every switch and every link fault."""
        with self._guard():
            if self._closed:
                return
            if self._rotation is not None and self._rotation.on:
                # rotated files: each switch goes into the file whose steps it falls in,
                # logged once the data reach it (the coordinator announces them all ahead)
                heapq.heappush(self._topo_pending, (int(k), self._topo_seq, graph, list(edges)))
                self._topo_seq += 1
                self._release_topologies(self._max_k)
            else:
                self._log_topology(k, graph, edges, to=self._rec)

    def _release_topologies(self, upto: int) -> None:
        """Log the pending topologies of steps <= upto (lock held; rotation only)."""
        pend = self._topo_pending
        while pend and pend[0][0] <= upto:
            k, _, graph, edges = heapq.heappop(pend)
            self._last_topology = (k, graph, edges)
            self._log_topology(k, graph, edges, to=self._rec)

    def _seen(self, k: int) -> None:
        """A sample of step k is about to be buffered (lock held): rotate by time if k starts
        a new slot, and release the topologies the data have reached."""
        if self._rotation is None or not self._rotation.on:
            return
        if self._rotation.due_by_time(k):
            self._release_topologies(k - 1)
            self._rotate_by_time(k)
        if k > self._max_k:
            self._max_k = k
            self._release_topologies(k)

    def _log_topology(self, k: int, graph: str, edges, to, note: str = "") -> None:
        log_topology(self._rr, to, k, self.dt, graph, edges, self.agent_ids, note)

    def event(self, k: int, text: str, level: str = "INFO") -> None:
        """A text entry under `events` at step k (switches, faults, detections)."""
        level = level.upper()
        if level not in LEVELS:
            raise ValueError(f"event level {level!r} is not one of {list(LEVELS)}")
        with self._guard():
            if self._closed:
                return
            self._at(k)
            self._rec.log("events", self._rr.TextLog(f"k={k}: {text}", level=level))

    def _at(self, k: int) -> None:
        self._rec.set_time("step", sequence=int(k))
        self._rec.set_time("sim_time", duration=np.timedelta64(int(round(k * self.dt * 1e9)), "ns"))

    # ------------------------------------------------------------------ output
    def _log_static_names(self, only=None) -> None:
        rr, rec = self._rr, (only if only is not None else self._rec)
        rec.log("leader/y", rr.SeriesLines(names=_names("y_d0", self.C0.shape[0])), static=True)
        for i, a in self._agents.items():
            p = a.paths
            rec.log(p["y"], rr.SeriesLines(names=_names(f"y_d{i}", a.sizes["y_d"])), static=True)
            rec.log(p["yhat"], rr.SeriesLines(names=_names(f"yhat_{i}", a.sizes["yhat"])), static=True)
            rec.log(p["e"], rr.SeriesLines(names=_names(f"e_{i}", a.Ds.shape[0])), static=True)
            rec.log(p["u"], rr.SeriesLines(names=_names(f"u_{i}", a.sizes["u"])), static=True)
            rec.log(p["residual"], rr.SeriesLines(names=_names(f"r_{i}", a.sizes["y_d"])), static=True)
            rec.log(p["estimate_error"], rr.SeriesLines(names=[f"agent {i}"]), static=True)
            rec.log(p["estimate_error_components"],
                    rr.SeriesLines(names=_names(f"xbar_{i}-xbarhat_{i}", a.W.shape[0])), static=True)

    def _columns(self, path: str, times: list, values: np.ndarray) -> None:
        if values.ndim == 2 and values.shape[1] == 0:
            return
        self._rec.send_columns(path, indexes=times, columns=self._rr.Scalars.columns(scalars=values))

    def _send(self, rotate: bool = True) -> None:
        """Send every buffer as columns and empty them (lock held). Arrays handed to rerun
        are fresh copies: pyarrow may wrap numpy memory without copying it."""
        rr, dt = self._rr, self.dt
        ks = [int(a.ks[:a.count].max()) for a in self._agents.values() if a.count]
        if self._nl:
            ks.append(int(self._l_k[:self._nl].max()))
        last_k = max(ks, default=-1)
        self._send_buffers(rr, dt)
        if rotate and last_k >= 0:
            self._rotate_by_size(last_k)

    def _send_buffers(self, rr, dt) -> None:
        if self._nl:
            ks = self._l_k[:self._nl].copy()
            self._columns("leader/y", _time_columns(rr, ks, dt), self._l_x0[:self._nl] @ self.C0.T)
            self._nl = 0
        x0d = self._x0
        self._fill_leader_gaps(final=False)
        for a in self._agents.values():
            c, sl = a.count, a.sl
            if c:
                ks, rows = a.ks[:c].copy(), a.rows[:c].copy()
                a.count = 0
                t = _time_columns(rr, ks, dt)
                for name, ent in (("y_d", "y"), ("yhat", "yhat"), ("u", "u")):
                    self._columns(a.paths[ent], t, rows[:, sl[name]].copy())
                self._columns(a.paths["residual"], t, rows[:, sl["y_d"]] - rows[:, sl["yhat"]])
                truth = np.isfinite(rows[:, sl["x"]]).all(axis=1)
                if a.said_no_truth and not truth.all():      # e_i needs ground truth: drop those rows
                    ks, rows = ks[truth], rows[truth]
                    t = _time_columns(rr, ks, dt)
                self._bodies.send(self._rec, rr, a.id, t, rows[:, sl["x"]])
                if len(a.late_k):
                    ks, rows = np.concatenate([a.late_k, ks]), np.concatenate([a.late, rows])
            elif len(a.late_k):
                ks, rows = a.late_k, a.late
            else:
                continue
            # join with the leader's x0 of the same step: e and the estimate error
            found = [x0d.get(k) for k in ks.tolist()]
            have = np.fromiter((v is not None for v in found), bool, len(found))
            if have.any():
                x0 = np.stack([v for v in found if v is not None])
                r = rows[have]
                x, w, z = r[:, sl["x"]], r[:, sl["w"]], r[:, sl["z"]]
                e = tracking_error_rows(a.Ds, a.Dw, a.D0, x, w, x0)
                err = np.concatenate([x, w, x0], axis=1) @ a.W.T - z @ a.E.T
                t = _time_columns(rr, ks[have], dt)
                self._columns(a.paths["e"], t, e)
                self._columns(a.paths["estimate_error"], t, np.linalg.norm(err, axis=1))
                self._columns(a.paths["estimate_error_components"], t, err)
            a.late_k, a.late = ks[~have], rows[~have]
            extra = len(a.late_k) - self.max_pending
            if extra > 0:
                a.late_k, a.late = a.late_k[extra:], a.late[extra:]
                self.dropped += extra

    def _fill_leader_gaps(self, final: bool) -> int:
        """The leader's ground truth where its telemetry is missing (lock held): x0[k] from
        its model and x0(0) (shared.exosystem, bit-identical to the leader process) for the
        agent rows still waiting for a leader sample - every such row at close (`final`),
        else the oldest beyond half the pending bound (the leader is down or its samples
        lost; rows past the bound used to be dropped). Logged as leader samples (leader/y)
        and joined by the send that follows. Returns how many steps were filled."""
        ks = set()
        for a in self._agents.values():
            lk = a.late_k
            if final:
                ks.update(lk.tolist())
            elif len(lk) > self.max_pending // 2:
                ks.update(np.sort(lk)[:len(lk) - self.max_pending // 2].tolist())
        ks = sorted(k for k in ks if k not in self._x0)
        if not ks:
            return 0
        x0s = self._leader_model.states(ks)
        for k, x0 in zip(ks, x0s):
            self._x0[k] = x0
        karr = np.asarray(ks, np.int64)
        self._columns("leader/y", _time_columns(self._rr, karr, self.dt), x0s @ self.C0.T)
        self.leader_computed += len(ks)
        return len(ks)

    def flush(self) -> None:
        """Send what is buffered and wait until the sinks have it."""
        with self._guard():
            if self._closed:
                return
            self._send()
        self._rec.flush()

    def properties(self, name: str, values: dict) -> None:
        """Attach `values` (name -> number, string or boolean) to the recording as its property
        `name` (`rr.send_property` with `rr.AnyValues`; shown in the viewer's recording panel,
        read back by `cornet report`). Used by `cornet sweep` for a job's parameters."""
        with self._guard():
            self._rec.send_property(name, self._rr.AnyValues(**{str(k): [v] for k, v in values.items()}))

    def close(self) -> None:
        """Send what is buffered, finish every sink (the .rrd gets its footer) and stop.
        Idempotent. Agent samples whose leader sample never came are counted and reported
        as a WARN event (their y, yhat and u are recorded; e and the estimate error are not)."""
        with self._guard():
            if self._closed:
                return
            self._closed = True
            try:
                self._send(rotate=False)          # no new (empty) file at the end
                self._fill_leader_gaps(final=True)      # the leader's ground truth is known exactly
                self._send(rotate=False)
                self._release_topologies(2 ** 62)  # rotation: switches the data never reached
                if self.leader_computed:
                    self._rec.log("events", self._rr.TextLog(
                        f"recorder: leader telemetry missing for {self.leader_computed} step(s) (leader down or "
                        f"samples lost): x0 computed from its model (shared.exosystem)", level="INFO"))
                unjoined = sum(len(a.late_k) for a in self._agents.values())
                if unjoined or self.dropped:
                    self._at(max((int(a.late_k.max()) for a in self._agents.values() if len(a.late_k)), default=0))
                    self._rec.log("events", self._rr.TextLog(
                        f"recorder: {unjoined} agent sample(s) without a leader sample at close, "
                        f"{self.dropped} dropped past the pending bound; e not recorded for them",
                        level="WARN"))
                self._rec.flush()
            finally:
                self._rec.disconnect()       # finalises the file sink: footer written
                with contextlib.suppress(Exception):
                    atexit.unregister(self.close)

    @contextlib.contextmanager
    def _guard(self):
        """The lock, inside a section where stop_on_signals defers SIGINT/SIGTERM: a signal
        landing in the middle of a batch being sent must not lose the batch."""
        with _critical(), self._lock:
            yield

    def __enter__(self) -> "FleetRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

def recorder_from_args(fleet, args, run_id: str | None = None) -> FleetRecorder | None:
    """A recorder for the options of `add_arguments`, or None when no sink is asked for."""
    if not (args.rrd or args.rerun_connect or args.rerun_serve):
        return None
    rid = run_id or args.run_id or make_run_id(fleet.scenario.name)
    return FleetRecorder(fleet, rid, rrd=args.rrd, connect=args.rerun_connect, serve=args.rerun_serve,
                         batch_steps=args.batch_steps, serve_port=args.serve_port,
                         record_every=getattr(args, "record_every", 1), rotate_bytes=rotate_bytes_of(args),
                         rotate_seconds=getattr(args, "rotate_seconds", None))
