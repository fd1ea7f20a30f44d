"""The shape of the tree (README, "The shape we keep"): shared/ imports nothing above it,
agent/ nothing of coordinator/, no import circle anywhere (imports inside functions count),
and every module of coordinator/ fits in 500 lines (one job per module)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("shared", "agent", "coordinator")
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = f
    return out


def _imports(name: str, f: Path, known: set[str]) -> set[str]:
    """The package modules `name` imports anywhere in its body (module-level or inside a
    function), resolved to the modules of this tree."""
    tree = ast.parse(f.read_text())
    pkg = name if f.name == "__init__.py" else name.rsplit(".", 1)[0]
    got = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = ".".join(pkg.split(".")[:len(pkg.split(".")) - (n.level - 1)])
                mod = f"{base}.{n.module}" if n.module else base
            else:
                mod = n.module or ""
            cands = [mod] + [f"{mod}.{a.name}" for a in n.names]
        elif isinstance(n, ast.Import):
            cands = [a.name for a in n.names]
        else:
            continue
        got |= {c for c in cands if c in known and c != name}
    return got


def _graph():
    mods = _modules()
    return mods, {m: _imports(m, f, set(mods)) for m, f in mods.items()}


def test_layers_import_downwards_only():
    _, g = _graph()
    for m, deps in g.items():
        top = m.split(".")[0]
        above = {"shared": ("agent", "coordinator"), "agent": ("coordinator",), "coordinator": ()}[top]
        bad = sorted(d for d in deps if d.split(".")[0] in above)
        assert not bad, f"{m} imports {bad}: {top}/ imports nothing above it"


def test_no_import_circle():
    _, g = _graph()
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):                                   # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))
    for v in sorted(g):
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


def test_every_coordinator_module_has_one_job_and_fits_in_500_lines():
    mods = _modules()
    long = {m: n for m, f in mods.items() if m.startswith("coordinator")
            if (n := len(f.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"
