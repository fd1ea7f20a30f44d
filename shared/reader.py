"""Reading files that come from outside: the checks every reader makes before parsing.

Every file cornet reads on a user's behalf (scenarios, fault plans, switching traces,
bundles, checkpoints) goes through `read_bytes` (exists, is a regular file, not empty
unless allowed, not larger than a stated bound) and, for TOML, `read_toml` (UTF-8, TOML
syntax with the line and column tomllib reports, nesting bounded). Each failure is one
`ScenarioError` naming the file and what was expected and found, so that the CLI prints
one line and exits 2.

`finite_number` and the typed getters are the generic checks of values read from such a
document, with the key path (``[time] duration``, ``agent 2: A[1][0]``) in the message.
"""
from __future__ import annotations

import math
import stat
import tomllib
from pathlib import Path
from typing import Any

from .errors import ScenarioError

MAX_TOML_BYTES = 64 * 1024 * 1024     # 64 MiB: 256 agents with two full 64x64 matrices
                                      # each, 10 characters a number, are ~21 MB of TOML
MAX_BINARY_BYTES = 256 * 1024 * 1024  # bundles and checkpoints


def read_bytes(path: str | Path, what: str, max_bytes: int = MAX_BINARY_BYTES, allow_empty: bool = False) -> bytes:
    """The contents of `path`, or a ScenarioError saying `what` could not be read and why."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ScenarioError(f"{what} not found: {p}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read {what} {p}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ScenarioError(f"{what} {p} is a directory, expected a file")
    if not stat.S_ISREG(st.st_mode):        # a FIFO would block open() until a writer came
        kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a file")
        raise ScenarioError(f"{what} {p} is {kind}, expected a regular file")
    if st.st_size > max_bytes:
        raise ScenarioError(f"{what} {p} is {st.st_size:,} bytes; the limit is {max_bytes:,} bytes")
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)        # also bounds a file that grows while read
    except OSError as exc:
        raise ScenarioError(f"cannot read {what} {p}: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise ScenarioError(f"{what} {p} is larger than the limit of {max_bytes:,} bytes")
    if not data and not allow_empty:
        raise ScenarioError(f"{what} {p} is empty")
    return data


def decode_utf8(data: bytes, where: str) -> str:
    """UTF-8 text (a leading byte-order mark is accepted), or an error with the line and
    column of the first byte that is not UTF-8."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = exc.start
        line = data.count(b"\n", 0, start) + 1
        col = start - (data.rfind(b"\n", 0, start) + 1) + 1
        raise ScenarioError(f"{where}: not UTF-8 text: byte 0x{data[start]:02x} at line {line}, column {col} "
                            f"(save the file as UTF-8)") from None


def loads_toml(text: str, where: str) -> dict[str, Any]:
    """Parse TOML text; errors carry tomllib's '(at line L, column C)'."""
    if "\0" in text:
        line = text.count("\n", 0, text.index("\0")) + 1
        raise ScenarioError(f"{where}: not valid TOML: NUL character at line {line}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: not valid TOML for cornet: arrays or tables nested too deeply") from None


def read_toml(path: str | Path, what: str, max_bytes: int = MAX_TOML_BYTES,
              max_numbers: int | None = None) -> dict[str, Any]:
    """Read, decode and parse a TOML file that a user gave: one ScenarioError otherwise.
    `max_numbers` bounds the array elements before parsing (each one but the last of an
    array is followed by a comma, so the commas bound them; counting them costs ~10 ms
    where parsing 16 million numbers costs ~25 s)."""
    data = read_bytes(path, what, max_bytes)
    if max_numbers is not None:
        commas = data.count(b",")
        if commas > max_numbers:
            raise ScenarioError(f"{what} {path} holds ~{commas:,} array elements; the limits allow at most "
                                f"{max_numbers:,} (docs/scenario.md, Limits)")
    return loads_toml(decode_utf8(data, f"{what} {path}"), f"{what} {path}")


# --------------------------------------------------------------------------- values
def is_finite_number(v: Any) -> bool:
    """A TOML number cornet can compute with: int or float (not bool), finite as a float
    (an integer too large for a float, 10**400, is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def describe(v: Any, limit: int = 60) -> str:
    """A value for an error message: its repr, cut to `limit` characters, with its TOML type."""
    kind = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)
    r = repr(v)
    if len(r) > limit:
        r = r[: limit - 3] + "..."
    return f"{r} ({kind})"


def finite_number(doc: dict, key: str, where: str, default: float | None = None) -> float:
    """doc[key] as a finite float; missing -> `default` (an error when None)."""
    if key not in doc:
        if default is None:
            raise ScenarioError(f"{where}: missing key {key!r}")
        return float(default)
    v = doc[key]
    if not is_finite_number(v):
        raise ScenarioError(f"{where}: {key} = {describe(v)}: expected a finite number")
    return float(v)


def typed(doc: dict, key: str, typ: type | tuple, where: str, default: Any = ...) -> Any:
    """doc[key] checked to be of `typ` (bool is not an int); missing -> `default` or an error."""
    if key not in doc:
        if default is ...:
            raise ScenarioError(f"{where}: missing key {key!r}")
        return default
    v = doc[key]
    types = typ if isinstance(typ, tuple) else (typ,)
    if (isinstance(v, bool) and bool not in types) or not isinstance(v, types):
        names = " or ".join({str: "a string", int: "an integer", float: "a number", bool: "true or false",
                             list: "an array", dict: "a table"}.get(t, t.__name__) for t in types)
        raise ScenarioError(f"{where}: {key} = {describe(v)}: expected {names}")
    return v
