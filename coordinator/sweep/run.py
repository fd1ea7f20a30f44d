"""Running a study's jobs: on Dask (a `distributed.LocalCluster`, or an existing cluster by
its scheduler address), or one after another in this process (`serial`).

- Jobs already finished (DIR/results/KEY.json present) are not run again: re-running a
  study, after an interruption or with new values added, runs only what is missing.
- Jobs go to Dask in chunks of several (`chunks`): a job of Example 1 takes ~0.5-3 s, and a
  Dask task costs some milliseconds of scheduling plus the transfer of its result; a chunk
  is retried as a whole after a lost worker, and its finished jobs are skipped then
  (coordinator/sweep/jobs.py `run_chunk`).
- A worker that dies (killed, out of memory) loses its task; the scheduler gives it to
  another worker (the nanny restarts the dead one), up to ``distributed.scheduler.allowed-
  failures`` times; a job that raises is retried `RETRIES` times (`retries=`).
- The LocalCluster starts in a thread while the caller writes the job files (`start_cluster`),
  with one single-threaded worker process per core and the job modules imported at worker
  start (`PRELOAD`): numpy, scipy and cornet are imported once per worker, not per job.
- Progress: the results written so far (a bar on stderr, rich), polled every POLL seconds.
"""
from __future__ import annotations

import logging
import os
import sys
import threading
import time
from pathlib import Path

from .jobs import RESULTS, load_result, run_chunk

RETRIES = 2
POLL = 0.25                          # s between progress updates
PRELOAD = ["coordinator.sweep.preload"]
START_TIMEOUT = 120.0                # s for a LocalCluster to start on a loaded machine
CONNECT_TIMEOUT = 20.0               # s to reach an existing scheduler (--scheduler)
CLOSE_TIMEOUT = 20.0


def chunks(specs: list[dict], workers: int, most: int = 16) -> list[list[dict]]:
    """`specs` in consecutive chunks: about four per worker (so that a slow chunk at the end
    does not leave the others idle), at most `most` jobs each, at least one."""
    if not specs:
        return []
    size = max(1, min(most, -(-len(specs) // (4 * max(1, workers)))))
    return [specs[i:i + size] for i in range(0, len(specs), size)]


class ClusterStarter:
    """A LocalCluster (or a client of an existing scheduler) started in a thread, so that the
    caller can write the job files meanwhile. `client()` waits for it."""

    def __init__(self, workers: int | None, scheduler: str | None):
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self._cluster = None
        self._client = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._start, name="cornet-sweep-cluster", daemon=True)
        self._thread.start()

    def _start(self) -> None:
        try:
            from distributed import Client, LocalCluster
            if self.scheduler:
                self._client = Client(self.scheduler, timeout=f"{CONNECT_TIMEOUT}s")
            else:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=logging.ERROR,
                                             preload=PRELOAD)
                self._client = Client(self._cluster)
        except BaseException as exc:          # re-raised by client() in the caller's thread
            self._error = exc

    def client(self):
        from shared.errors import ScenarioError
        where = f"the scheduler {self.scheduler}" if self.scheduler else "a LocalCluster"
        limit = CONNECT_TIMEOUT if self.scheduler else START_TIMEOUT
        self._thread.join(limit + 10.0)      # distributed's own timeout first; this bounds the rest
        if self._thread.is_alive():
            raise ScenarioError(f"cannot start Dask ({where}): no answer within {limit:g} s")
        if self._error is not None:
            msg = " ".join(str(self._error).split()) or type(self._error).__name__
            raise ScenarioError(f"cannot start Dask ({where}): {msg}") from None
        return self._client

    def close(self) -> None:
        self._thread.join((CONNECT_TIMEOUT if self.scheduler else START_TIMEOUT) + 10.0)
        for thing in (self._client, self._cluster):
            if thing is None:
                continue
            try:
                thing.close(timeout=CLOSE_TIMEOUT) if thing is self._cluster else thing.close()
            except Exception as exc:           # closing is best effort; say so
                print(f"cornet sweep: closing Dask: {type(exc).__name__}: {exc}", file=sys.stderr)


def _finished(out_dir: Path) -> int:
    try:
        return sum(1 for n in os.listdir(out_dir / RESULTS) if n.endswith(".json"))
    except FileNotFoundError:
        return 0


class Progress:
    """A rich progress bar on stderr of the jobs done (quiet: nothing)."""

    def __init__(self, total: int, done: int, quiet: bool):
        self.total, self.quiet = total, quiet
        self._bar = None
        if not quiet and total:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, TextColumn, \
                TimeElapsedColumn, TimeRemainingColumn
            self._bar = RichProgress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                     TimeRemainingColumn(), console=Console(stderr=True), transient=False)
            self._bar.start()
            self._task = self._bar.add_task("jobs", total=total, completed=done)

    def update(self, done: int) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=min(done, self.total))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def run_serial(specs: list[dict], out_dir: Path, progress: Progress, base_done: int) -> list[dict]:
    """The jobs one after another in this process (the same `run_chunk` as a Dask task)."""
    out = []
    for i, spec in enumerate(specs):
        out += run_chunk([spec], str(out_dir))
        progress.update(base_done + i + 1)
    return out


def run_dask(specs: list[dict], out_dir: Path, starter: ClusterStarter, progress: Progress,
             base_done: int) -> list[dict]:
    """The jobs as chunks on the cluster; results as they come. The results directory is
    polled for the bar (each job writes its result when done); a cluster without a shared
    file system still reports each chunk as it returns."""
    client = starter.client()
    workers = max(1, len(client.scheduler_info().get("workers", {})) or starter.workers)
    futures = [client.submit(run_chunk, c, str(out_dir), retries=RETRIES, pure=False, key=f"cornet-sweep-{c[0]['key']}")
               for c in chunks(specs, workers)]
    results: list[dict] = []
    pending = set(futures)
    returned = 0
    while pending:
        done = {f for f in pending if f.done()}
        if not done:
            time.sleep(POLL)
        pending -= done
        for f in done:
            chunk = f.result()             # a task that failed after its retries raises here
            results += chunk
            returned += len(chunk)
        progress.update(max(_finished(out_dir), base_done + returned))
    return results


def collect(jobs, out_dir: Path) -> list[dict]:
    """Every job's result in job order (None for a job without one)."""
    return [load_result(out_dir, j.key) for j in jobs]


def write_missing(results: list[dict], out_dir: Path) -> None:
    """Results returned by workers that could not write to `out_dir` (no shared file system)."""
    from .jobs import result_path, write_result
    for r in results:
        if not result_path(out_dir, r["key"]).exists():
            write_result(out_dir, r)

