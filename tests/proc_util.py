"""The children of a process (a `cornet run` launcher): their pids and command lines, read
from pgrep and /proc, for tests that signal one child of a running fleet."""
from __future__ import annotations

import subprocess
from pathlib import Path


def children(parent: int) -> list[tuple[int, list[str]]]:
    """(pid, argv) of every live child of `parent` (a child gone meanwhile is left out)."""
    out = []
    for k in subprocess.run(["pgrep", "-P", str(parent)], capture_output=True, text=True).stdout.split():
        try:
            argv = [a.decode() for a in (Path("/proc") / k / "cmdline").read_bytes().split(b"\0")]
        except OSError:
            continue
        out.append((int(k), argv))
    return out


def child_with(parent: int, words: list[str]) -> int:
    """The pid of the child of `parent` whose command line holds `words` in a row."""
    for pid, args in children(parent):
        if any(args[i:i + len(words)] == words for i in range(len(args))):
            return pid
    raise AssertionError(f"no child of {parent} runs {' '.join(words)}")
