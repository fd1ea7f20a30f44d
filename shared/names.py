"""Names that become paths or ids: the one function every such name goes through.

A scenario's ``name``, a ``--run-id``, a fleet name: text from a file or a command line
that someone else may have written. Before any of it becomes a directory under ``runs/``,
a file name, a Rerun recording id or a Zenoh key segment, it goes through `safe_name`:

- only ``A-Z a-z 0-9 . _ -`` are kept; every other run of characters (``/``, ``\\``, NUL,
  spaces, non-ASCII, ``*``, ``?``, ``$``...) becomes one ``-`` (and so does a run of ``-``
  and ``.`` around it: ``x/../y`` gives ``x-y``);
- no leading ``.`` or ``-`` (no hidden files, no ``..``, nothing read as an option), no
  trailing ``.`` or ``-``;
- at most `max_len` characters;
- whenever the text had to be changed (or was empty), ``-`` and 8 hex digits of the SHA-256
  of the original text are appended, so that two different names never map to the same
  result by sanitising (``a/b`` and ``a?b`` both give ``a-b``, with different suffixes).

A name that is already safe is returned unchanged: ``paper-example-1`` stays itself.
"""
from __future__ import annotations

import hashlib
import re

SAFE = re.compile(r"[A-Za-z0-9._-]")
_UNSAFE_RUN = re.compile(r"[^A-Za-z0-9._-]+")
MAX_NAME = 64        # characters, hash suffix included
_HASH = 8


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:_HASH]


def safe_name(text: str, max_len: int = MAX_NAME, fallback: str = "unnamed") -> str:
    """`text` as a single safe path component / id (see the module docstring).

    Parameters
    ----------
    text
        Any string (a scenario name, a run id given on the command line).
    max_len
        Upper bound on the length of the result (at least 16).
    fallback
        The stem used when nothing of `text` survives (it gets the hash suffix).

    Returns
    -------
    str
        Non-empty, at most `max_len` characters of ``[A-Za-z0-9._-]``, never starting
        with ``.`` or ``-``, never ``.`` or ``..``.
    """
    if not isinstance(text, str):
        raise TypeError(f"safe_name expects a str, got {type(text).__name__}")
    if max_len < 16:
        raise ValueError(f"max_len = {max_len} is too short for a name with its hash suffix")
    stem = _UNSAFE_RUN.sub("-", text).strip(".-")
    stem = re.sub(r"[-.]*-[-.]*", "-", stem)       # "/../" -> "-...-" -> "-"
    stem = re.sub(r"\.{2,}", ".", stem)           # no ".." anywhere (a component of its own or not)
    if stem == text and 0 < len(text) <= max_len:
        return text
    stem = (stem or fallback)[: max_len - _HASH - 1].rstrip(".-") or fallback[: max_len - _HASH - 1]
    return f"{stem}-{_digest(text)}"


def run_id(name: str, tag: str | None = None) -> str:
    """A run id (run directory under runs/, Rerun recording id): the sanitised `name`, then
    `tag` or 8 random hex digits. Every run id is made here."""
    import uuid
    tail = safe_name(tag, 40) if tag is not None else uuid.uuid4().hex[:8]
    return f"{safe_name(name, 48)}-{tail}"


def bundle_file(node: int) -> str:
    """File name of node `node`'s bundle (0 = leader): ``leader.bundle``, ``agent-<id>.bundle``."""
    if isinstance(node, bool) or not isinstance(node, int) or node < 0:
        raise ValueError(f"node id {node!r} must be a non-negative integer")
    return "leader.bundle" if node == 0 else f"{safe_name(f'agent-{node}')}.bundle"


def id_ranges(ids) -> list[str]:
    """Agent ids as runs: [1, 2, 3, 7] -> ["1-3", "7"] (cornet host --agents and host node names)."""
    ids = list(ids)
    parts, i = [], 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        parts.append(str(ids[i]) if j == i else f"{ids[i]}-{ids[j]}")
        i = j + 1
    return parts
