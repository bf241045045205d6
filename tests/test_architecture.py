"""The package's layout rules (docs/architecture.md), read from the source with ``ast``.

Data flows one way through floors: the ground floor of shared vocabulary, the file formats,
the stages side by side (flow, ident, synthesis), analysis, problems, report, the command
line. A module imports only from its own floor or below; the stages do not import each
other; there is no import circle; no private name is imported from another module; a
mackopt module is imported inside a function only where an optional dependency needs it;
CasADi appears only in :mod:`mackopt.synthesis`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "mackopt"

# (module prefix, floor): the longest matching prefix decides; higher floors sit above.
FLOORS: tuple[tuple[str, float], ...] = (
    ("mackopt._version", 0),
    ("mackopt.errors", 0),
    ("mackopt.jsonio", 0),
    ("mackopt.lti", 0),
    ("mackopt._npz", 0),
    ("mackopt._plot", 0),
    ("mackopt._env", 0),
    ("mackopt._dask", 0),
    ("mackopt._progress", 0),
    ("mackopt.records", 0),
    ("mackopt.formats", 1),
    # the stages, side by side; inside flow: its root < stability theory < NS solver
    ("mackopt.flow", 2.0),
    ("mackopt.flow.models", 2.1),
    ("mackopt.flow.stability", 2.1),
    ("mackopt.flow.ns", 2.2),
    ("mackopt.ident", 2.0),
    ("mackopt.synthesis", 2.0),
    ("mackopt.analysis", 3),
    ("mackopt.problems", 4),
    ("mackopt.report", 5),
    ("mackopt", 6),  # the package's public API (mackopt/__init__.py)
    ("mackopt.cli", 7),
    ("mackopt.__main__", 7),
)
STAGES = ("mackopt.flow", "mackopt.ident", "mackopt.synthesis")

# Function-level imports of mackopt modules allowed, with the optional dependency that needs
# them: (importing module, imported module).
LAZY_ALLOWED: frozenset[tuple[str, str]] = frozenset()


def _modules() -> dict[str, Path]:
    mods = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


MODULES = _modules()


def floor(mod: str) -> float:
    best = max((p for p, _ in FLOORS if mod == p or mod.startswith(p + ".")), key=len)
    return dict(FLOORS)[best]


def stage(mod: str) -> str | None:
    return next((s for s in STAGES if mod == s or mod.startswith(s + ".")), None)


def _imports(mod: str) -> list[tuple[str, str | None, bool, int]]:
    """``(imported module, imported name or None, at function level, line)`` of ``mod``."""
    path = MODULES[mod]
    tree = ast.parse(path.read_text())
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    for n in tree.body:  # imports under a top-level ``if``/``try`` count as module level
        if isinstance(n, (ast.If, ast.Try)):
            top |= {id(c) for c in ast.walk(n)}
    out = []
    for n in ast.walk(tree):
        lazy = id(n) not in top
        if isinstance(n, ast.Import):
            out += [(a.name, None, lazy, n.lineno) for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - n.level + 1])
                target = base + ("." + n.module if n.module else "")
            else:
                target = n.module or ""
            for a in n.names:
                if f"{target}.{a.name}" in MODULES:
                    out.append((f"{target}.{a.name}", None, lazy, n.lineno))
                else:
                    out.append((target, a.name, lazy, n.lineno))
    return out


def _edges() -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for target, _, _, _ in _imports(m):
            if target in MODULES and target != m:
                g[m].add(target)
    return g


def test_every_module_has_a_floor():
    assert len(MODULES) > 50
    for m in MODULES:
        floor(m)


def test_no_import_circles():
    g = _edges()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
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
    assert circles == []


def test_no_import_from_a_higher_floor_and_stages_side_by_side():
    bad = []
    for m in MODULES:
        for target, _, _, line in _imports(m):
            if not target.startswith("mackopt") or target not in MODULES:
                continue
            if target == m or (MODULES[m].name == "__init__.py" and target.startswith(m + ".")):
                continue  # a package exporting its own modules
            if floor(target) > floor(m):
                bad.append(f"{m}:{line} imports {target} (floor {floor(target)} > {floor(m)})")
            s, t = stage(m), stage(target)
            if s and t and s != t:
                bad.append(f"{m}:{line} imports {target}: stages talk through mackopt.formats")
    assert bad == []


def test_no_private_name_imported_from_another_module():
    bad = [
        f"{m}:{line} imports {name} from {target}"
        for m in MODULES
        for target, name, _, line in _imports(m)
        if target.startswith("mackopt") and name and name.startswith("_") and name != "__version__"
    ]
    assert bad == []


def test_no_function_level_import_of_a_mackopt_module():
    bad = [
        f"{m}:{line} imports {target} inside a function"
        for m in MODULES
        for target, _, lazy, line in _imports(m)
        if lazy and target.startswith("mackopt") and (m, target) not in LAZY_ALLOWED
    ]
    assert bad == []


def test_casadi_only_in_synthesis():
    bad = [
        f"{m}:{line}"
        for m in MODULES
        for target, _, _, line in _imports(m)
        if target.split(".")[0] == "casadi" and stage(m) != "mackopt.synthesis"
    ]
    assert bad == []


@pytest.mark.parametrize(
    ("mod", "expected"),
    [("mackopt.flow.ns.steady", 2.2), ("mackopt.cli.flow", 7), ("mackopt", 6), ("mackopt.lti", 0)],
)
def test_floor_lookup(mod, expected):
    assert floor(mod) == expected
