"""The agent side of the run's Rerun recording: what `cornet agent --rerun-connect URL` logs from
the agent's own process (entities agents/<id>/agent/...), and the recording constants the
fleet recorder (coordinator/record/recorder.py) shares with it.

Rerun itself is imported only when a logger is made (`_rerun`): importing this module, or
the agent process, loads no rerun (tests/test_runtime_lockstep.py checks the agent).
"""
from __future__ import annotations

import atexit
import contextlib

import numpy as np

from shared.errors import ScenarioError
from shared.names import safe_name

APPLICATION_ID = "cornet"
DEFAULT_GRPC_PORT = 9876
DEFAULT_CONNECT_URL = f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"

def _rerun():
    import rerun as rr
    import rerun.blueprint as rrb
    return rr, rrb


def _time_columns(rr, ks: np.ndarray, dt: float | None) -> list:
    """`step` (sequence) and `sim_time` (duration k*dt; omitted when dt is None) for the steps ks.

    sim_time is given as integer nanoseconds: float seconds would be truncated by rerun's
    seconds -> ns conversion (0.29 s * 1e9 = 289999999.99999997 -> 289999999 ns)."""
    cols = [rr.TimeColumn("step", sequence=ks)]
    if dt is not None:
        ns = np.rint(ks * (dt * 1e9)).astype(np.int64).astype("timedelta64[ns]")
        cols.append(rr.TimeColumn("sim_time", duration=ns))
    return cols



class AgentSideLogger:
    """What `cornet agent --rerun-connect URL` logs from the agent's own process into the run's
    recording (same application id and recording id, so the viewer merges it).

    Entities go under ``agents/<id>/agent/<name>``, apart from the recorder's. `url` is a
    viewer or server URL (``rerun+http://HOST:PORT/proxy``) or, on a headless host, a path
    ending in ``.rrd`` (merge later with ``rerun recorder.rrd agent-2.rrd``). Scalars are
    buffered and sent as columns every `batch_steps` steps. Import this class lazily, only
    when --rerun-connect is given: the agent process otherwise never loads rerun.

        log = AgentSideLogger(agent_id, run_id, url)
        log.scalar(k, "r", step.r); log.scalar(k, "degree", degree)
        log.text(k, "lost neighbour 3", "WARN")
        log.close()
    """

    def __init__(self, agent_id: int, run_id: str, url: str, dt: float | None = None, batch_steps: int = 500):
        rr, _ = _rerun()
        self._rr = rr
        self.agent_id = int(agent_id)
        self.dt = None if dt is None else float(dt)     # None: no sim_time, `step` only
        self.batch_steps = int(batch_steps)
        self.base = f"agents/{self.agent_id}/agent"
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=safe_name(str(run_id)), send_properties=False)
        rec.set_log_tick_enabled(False)
        rec.set_log_time_enabled(False)
        if url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            rec.set_sinks(rr.GrpcSink(url))
        elif url.endswith(".rrd"):
            rec.set_sinks(rr.FileSink(url))
        else:
            raise ScenarioError(f"--rerun-connect {url!r}: give a Rerun URL like {DEFAULT_CONNECT_URL} or a FILE.rrd")
        self._rec = rec
        self._buf: dict[str, tuple[list[int], list[np.ndarray]]] = {}
        self._n = 0
        self._closed = False
        atexit.register(self.close)

    def scalar(self, k: int, name: str, values) -> None:
        """Buffer the scalar(s) `values` of step k under agents/<id>/agent/<name>."""
        ks, vs = self._buf.setdefault(name, ([], []))
        ks.append(int(k))
        vs.append(np.array(values, float).reshape(-1))
        self._n = max(self._n, len(ks))
        if self._n >= self.batch_steps:
            self.flush()

    def text(self, k: int, text: str, level: str = "INFO") -> None:
        self._rec.set_time("step", sequence=int(k))
        if self.dt is not None:
            self._rec.set_time("sim_time", duration=np.timedelta64(int(round(k * self.dt * 1e9)), "ns"))
        self._rec.log(f"{self.base}/events", self._rr.TextLog(f"k={k}: agent {self.agent_id}: {text}", level=level))

    def flush(self) -> None:
        rr = self._rr
        for name, (ks, vs) in self._buf.items():
            if ks:
                self._rec.send_columns(f"{self.base}/{name}", indexes=_time_columns(rr, np.array(ks), self.dt),
                                       columns=rr.Scalars.columns(scalars=np.stack(vs)))
        self._buf.clear()
        self._n = 0
        self._rec.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
        finally:
            self._rec.disconnect()
            with contextlib.suppress(Exception):
                atexit.unregister(self.close)
