"""The recording options `cornet run`, `cornet simulate` and `cornet coordinator` share,
checked before any work, and the recorder they ask for."""
from __future__ import annotations

import argparse

from agent.rerun_log import DEFAULT_CONNECT_URL, DEFAULT_GRPC_PORT
from shared.cli_args import add_rerun_sink
from shared.errors import ScenarioError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The recording options `cornet run` and `cornet simulate` share."""
    g = parser.add_argument_group("recording (Rerun)")
    g.add_argument("--rrd", metavar="FILE", help="write the run to a Rerun .rrd file (headless)")
    add_rerun_sink(g)
    g.add_argument("--serve-port", metavar="PORT", type=int, default=DEFAULT_GRPC_PORT,
                   help=f"port of --rerun-serve (default {DEFAULT_GRPC_PORT})")
    g.add_argument("--run-id", metavar="ID", help="Rerun recording id (default: a new one); "
                   "agents logging with the same id merge into the same recording")
    g.add_argument("--batch-steps", metavar="N", type=int, default=500,
                   help="steps per send_columns batch (default 500)")
    add_decimation_arguments(g)


def add_decimation_arguments(g) -> None:
    """--record-every, --rotate-mb, --rotate-seconds (the recording of `cornet run`,
    `cornet simulate` and `cornet coordinator`)."""
    g.add_argument("--record-every", metavar="N", type=int, default=1,
                   help="record the samples of every N-th step only (topology and events: always); default 1")
    g.add_argument("--rotate-mb", metavar="MB", type=float, default=None,
                   help="at most MB MiB per .rrd file: a new one (FILE-0000.rrd, FILE-0001.rrd, ...) before the next batch would pass it")
    g.add_argument("--rotate-seconds", metavar="S", type=float, default=None,
                   help="start a new .rrd file every S seconds of the run's time")


def rotate_bytes_of(args) -> int | None:
    """--rotate-mb as bytes (None when not given); a value that is not a positive finite
    number of MiB is a ScenarioError."""
    mb = getattr(args, "rotate_mb", None)
    if mb is None:
        return None
    if not (mb == mb and 0 < mb < float("inf")):
        raise ScenarioError(f"--rotate-mb {mb!r}: expected a positive finite number of MiB")
    return int(mb * 2 ** 20)


def check_recording_options(batch_steps: int = 500, record_every: int = 1, rotate_bytes: int | None = None,
                            rotate_seconds: float | None = None, serve_port: int = DEFAULT_GRPC_PORT,
                            connect: str | None = None) -> None:
    """The recording options, checked before any work (one ScenarioError each)."""
    import math
    if isinstance(batch_steps, bool) or not isinstance(batch_steps, int) or not 1 <= batch_steps <= 10 ** 6:
        raise ScenarioError(f"--batch-steps {batch_steps!r}: expected an integer from 1 to 1000000")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or not 1 <= record_every <= 10 ** 9:
        raise ScenarioError(f"--record-every {record_every!r}: expected an integer from 1 to 1000000000")
    if rotate_bytes is not None and not (isinstance(rotate_bytes, int) and rotate_bytes >= 2 ** 18):
        raise ScenarioError(f"--rotate-mb: {rotate_bytes!r} bytes is too small; at least 0.25 MiB (every file "
                            f"starts with ~90 KB of blueprint and entity names)")
    if rotate_seconds is not None and not (math.isfinite(rotate_seconds) and rotate_seconds > 0):
        raise ScenarioError(f"--rotate-seconds {rotate_seconds!r}: expected a positive finite number of seconds")
    if isinstance(serve_port, bool) or not isinstance(serve_port, int) or not 0 <= serve_port <= 65535:
        raise ScenarioError(f"--serve-port {serve_port!r}: expected a TCP port from 0 to 65535")
    if connect is not None and not connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        raise ScenarioError(f"--rerun-connect {connect!r} is not a Rerun URL like {DEFAULT_CONNECT_URL}")


def check_arguments(args: argparse.Namespace) -> None:
    """The options of `add_arguments`, checked before any work."""
    from coordinator.cliutil import check_writable
    check_writable(args.rrd, "--rrd", parent_exists=True)      # rerun's FileSink creates no directory
    check_recording_options(batch_steps=args.batch_steps, record_every=getattr(args, "record_every", 1),
                            rotate_bytes=rotate_bytes_of(args), rotate_seconds=getattr(args, "rotate_seconds", None),
                            serve_port=args.serve_port, connect=args.rerun_connect)
