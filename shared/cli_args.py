"""Command-line parsing that reports a bad option as one `ScenarioError` line (the CLI
prints it after ``cornet COMMAND: error:`` and exits 2), and typed option values checked by
argparse itself: finite, positive, in range. Used by every command, the agent and leader
processes included (standard library only)."""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from .errors import ScenarioError


class OneLineParser(argparse.ArgumentParser):
    """argparse that raises ScenarioError(one line) instead of printing usage and exiting."""

    def error(self, message):
        raise ScenarioError(" ".join(message.split()))


def _number(text: str, kind, lo, hi, lo_open: bool, what: str):
    try:
        v = kind(text)
    except (TypeError, ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _number(text, float, 0.0, None, True, "a positive finite number")


def nonneg_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _number(text, float, 0.0, None, False, "a non-negative finite number")


def int_in(lo: int, hi: int):
    """argparse type: an integer in [lo, hi]."""
    def conv(text: str) -> int:
        return _number(text, int, lo, hi, False, f"an integer from {lo} to {hi}")
    conv.__name__ = f"integer in [{lo}, {hi}]"
    return conv


def check_writable(path: str | Path | None, what: str, directory: bool = False, parent_exists: bool = False) -> None:
    """Before any work: `path` can be written as a file (or, `directory`, as a directory)
    without creating anything now. The nearest existing ancestor must be a writable
    directory (`parent_exists`: the parent itself, for writers that do not create it),
    and the path itself must not exist as the other kind."""
    if path is None:
        return
    p = Path(path)
    if str(path) == "" or "\0" in str(path):
        raise ScenarioError(f"{what} {str(path)!r}: not a usable path")
    if p.exists():
        if directory and not p.is_dir():
            raise ScenarioError(f"{what} {p}: exists and is not a directory")
        if not directory and p.is_dir():
            raise ScenarioError(f"{what} {p}: is a directory, expected a file name")
        target = p if directory else p.parent
    else:
        target = p.parent
    anc = target if str(target) else Path(".")
    if parent_exists and not anc.is_dir():
        raise ScenarioError(f"{what} {p}: directory {anc} does not exist")
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise ScenarioError(f"{what} {p}: {anc} is not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ScenarioError(f"{what} {p}: {anc} is not writable")


# --------------------------------------------------------------------------- one flag convention
# Zenoh's flags (-m/--mode, -e/--connect, -l/--listen, -c/--config) mean Zenoh's flags in
# every command; the run mode is --run-mode and the Rerun sink is --rerun-connect /
# --rerun-serve everywhere (run, simulate, coordinator, agent, host, leader).
RERUN_URL_EXAMPLE = "rerun+http://127.0.0.1:9876/proxy"


def add_rerun_sink(g, serve: bool = True, what: str = "the recording") -> None:
    """--rerun-connect URL (and --rerun-serve): the Rerun sinks besides --rrd FILE."""
    g.add_argument("--rerun-connect", metavar="URL", help=f"stream {what} to a running Rerun viewer, "
                   f"e.g. {RERUN_URL_EXAMPLE}")
    if serve:
        g.add_argument("--rerun-serve", action="store_true",
                       help=f"serve {what} over gRPC for Rerun viewers to connect later (URL printed)")


def add_run_mode(p, default: str = "lockstep") -> None:
    p.add_argument("--run-mode", choices=("lockstep", "realtime"), default=default,
                   help="lockstep (deterministic, waits for neighbours; equals cornet simulate) or realtime "
                        "(wall clock, absolute deadlines)")


# old spellings, refused with the new one named (a renamed flag never silently means another thing)
RENAMED = {"--rerun": "--rerun-connect URL", "--serve": "--rerun-serve", "--peer": "-e/--connect ENDPOINT"}


def refuse_renamed(argv, prog: str) -> None:
    """A flag of the old convention is one ScenarioError naming its new spelling: --rerun,
    --serve, --peer, and --mode/--connect given a run mode or a Rerun URL."""
    for a in argv:
        flag, _, value = a.partition("=")
        if flag in RENAMED:
            raise ScenarioError(f"{prog}: {flag} is now {RENAMED[flag]} (one flag convention, README 'Commands')")
    for j, a in enumerate(argv):
        flag, _, value = a.partition("=")
        value = value or (argv[j + 1] if j + 1 < len(argv) else "")
        if flag in ("--mode", "-m") and value in ("lockstep", "realtime"):
            raise ScenarioError(f"{prog}: -m/--mode is Zenoh's session mode (peer|client|router) in every cornet "
                                f"command; the run mode is --run-mode {value}")
        if flag in ("--connect", "-e") and value.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ScenarioError(f"{prog}: -e/--connect is a Zenoh endpoint in every cornet command; a Rerun "
                                f"viewer is --rerun-connect {value}")


def check_rerun_sink(url: str | None) -> None:
    """An agent's --rerun-connect: a Rerun URL or a FILE.rrd."""
    if url and not (url.startswith(("rerun://", "rerun+http://", "rerun+https://")) or url.endswith(".rrd")):
        raise ScenarioError(f"--rerun-connect {url!r}: give a Rerun URL like {RERUN_URL_EXAMPLE} or a FILE.rrd")


def argv_of(parser: argparse.ArgumentParser, **values) -> list[str]:
    """The command line that `parser` parses into `values` (dest -> value): the inverse of
    parse_args, so that a launcher writes a node's command line from the node's own parser and
    no flag is spelled twice. None, False and [] are left out (the parser's defaults); a
    positional comes first, in the parser's order; a list is its flag repeated."""
    actions = {a.dest: a for a in parser._actions if not isinstance(a, argparse._HelpAction)}
    unknown = sorted(set(values) - set(actions))
    if unknown:
        raise ValueError(f"{parser.prog}: no option for {unknown}")
    pos, opt = [], []
    for dest, a in actions.items():
        v = values.get(dest)
        if dest not in values or v is None or v is False or (isinstance(v, (list, tuple)) and not v):
            continue
        if not a.option_strings:
            pos.append(str(v))
            continue
        flag = max(a.option_strings, key=len)              # the long spelling
        if isinstance(a, argparse._StoreTrueAction):
            opt.append(flag)
        elif isinstance(a, argparse._AppendAction):
            for x in v:
                opt += [flag, str(x)]
        else:
            opt += [flag, str(v)]
    return pos + opt
