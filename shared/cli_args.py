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
