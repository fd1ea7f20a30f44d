"""Command-line parsing that reports a bad option as one `ScenarioError` line (the CLI
prints it after ``cornet COMMAND: error:`` and exits 2), and typed option values checked by
argparse itself: finite, positive, in range. Used by every command, the agent and leader
processes included (standard library only)."""
from __future__ import annotations

import argparse
import math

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
