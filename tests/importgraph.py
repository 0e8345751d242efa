"""The project's import graph, read from the source with ``ast`` (nothing is imported).

Used by ``test_layers.py``: module layers, cycles, and whether each DVC stage's deps
list exactly the project code the stage runs. Imports at any depth count, function-
local and ``TYPE_CHECKING`` ones included (a stage that may run code must rerun when
it changes).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGES = ("nbv", "stages")


def project_modules(root: Path) -> dict[str, Path]:
    """{dotted name: path} of every module of the project's packages."""
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def imports_of(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Project modules ``name`` imports anywhere in its file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def add(dotted: str) -> None:
        parts = dotted.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in mods:
                found.add(cand)
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            for alias in node.names:
                full = f"{prefix}.{alias.name}"
                add(full if full in mods else prefix)
    found.discard(name)
    return found


def graph(root: Path) -> tuple[dict[str, Path], dict[str, set[str]]]:
    """(modules, {module: the project modules it imports, its parent packages included})."""
    mods = project_modules(root)
    g = {}
    for name, path in mods.items():
        deps = imports_of(name, path, mods)
        parent = name.rpartition(".")[0]
        while parent:  # importing a.b runs a/__init__.py
            deps.add(parent)
            parent = parent.rpartition(".")[0]
        g[name] = deps
    return mods, g


def closure(g: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(g.get(m, ()))
    return seen


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Groups of modules that import each other, directly or through others."""
    out, done = [], set()
    for m in sorted(g):
        if m in done:
            continue
        group = sorted(x for x in closure(g, m) if m in closure(g, x))
        done.update(group)
        if len(group) > 1:
            out.append(group)
    return out


def runs_code(path: Path) -> bool:
    """False for a package ``__init__.py`` of only a docstring and assignments: editing
    it changes no result, so a stage need not depend on it."""
    if path.name != "__init__.py":
        return True
    body = ast.parse(path.read_text()).body
    return not all(isinstance(n, (ast.Expr, ast.Assign, ast.AnnAssign)) for n in body)


def stage_entry(cmd: str) -> str | None:
    """The module a stage command runs (``python -m stages.x``)."""
    m = re.search(r"python3?\s+-m\s+([\w.]+)", cmd)
    return m.group(1) if m else None
