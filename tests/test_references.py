"""Text that matches the code: every ``nbv.<module>[.<name>]`` the docs and the code's
own comments cite exists, and every relative link of the docs resolves."""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

import pytest

from .conftest import ROOT

TEXTS = sorted([ROOT / "README.md", ROOT / "params.yaml", *(ROOT / "docs").glob("*.md"),
                *(ROOT / "nbv").rglob("*.py"), *(ROOT / "stages").glob("*.py"),
                *(ROOT / "bench").glob("*.py"), *(ROOT / "tests").glob("*.py"),
                *(ROOT / "scripts").glob("*.py")])
# nbv.<package>.<module>[.<name>] (or a package or module alone)
REF = re.compile(r"\bnbv((?:\.[A-Za-z_][A-Za-z0-9_]*)+)")
# a section cited by title: docs/<page>.md "Title" (or README.md "Title")
SECTION = re.compile(r'((?:docs/)?[\w-]+\.md) "([^"]+)"')


@functools.lru_cache(maxsize=None)
def _resolve(dotted: str):
    """(module file, the name after it or None) for ``nbv.a.b.c``: the longest prefix
    that is a module or package of nbv/; (None, None) when none is."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        base = ROOT / "nbv" / Path(*parts[:k])
        for path in (base.with_suffix(".py"), base / "__init__.py"):
            if path.is_file():
                rest = parts[k:]
                return path, (rest[0] if rest else None)
    return None, None


@functools.lru_cache(maxsize=None)
def _top_level_names(path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name):
                        names.add(n.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def test_cited_modules_and_names_exist():
    problems = []
    for path in TEXTS:
        if path.name == "test_references.py":
            continue
        text = path.read_text()
        refs = [m.group(1)[1:] for m in REF.finditer(text)]
        for m in re.finditer(r"from nbv((?:\.\w+)+) import (?:\(([^)]*)\)|([^\n(]+))", text):
            names = (m.group(2) or m.group(3)).split("#")[0]
            refs += [f"{m.group(1)[1:]}.{n.split(' as ')[0].strip()}" for n in names.split(",")
                     if n.strip()]
        for ref in refs:
            mod, name = _resolve(ref)
            where = f"{path.relative_to(ROOT)}: nbv.{ref}"
            if mod is None:
                problems.append(f"{where}: no such module under nbv/")
            elif name and name not in _top_level_names(mod) and name not in ("py",):
                problems.append(f"{where}: {mod.relative_to(ROOT)} defines no {name}")
    assert problems == []


def test_cited_sections_exist():
    """A section a text cites by its title (``docs/parameters.md "Train"``) is a heading
    of that page: README.md, the docs and the comments of params.yaml."""
    problems = []
    for path in [ROOT / "README.md", ROOT / "params.yaml", *sorted((ROOT / "docs").glob("*.md"))]:
        for page, title in SECTION.findall(path.read_text()):
            target = ROOT / page if "/" in page else (
                ROOT / page if page == "README.md" else path.parent / page)
            if not target.is_file():
                problems.append(f"{path.name}: {page} does not exist")
                continue
            headings = [h.lstrip("#").strip() for h in target.read_text().splitlines()
                        if h.startswith("#")]
            if not any(title == h or h.startswith(title) for h in headings):
                problems.append(f'{path.name}: {page} has no section "{title}"')
    assert problems == []


@pytest.mark.parametrize("doc", [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))],
                         ids=lambda p: p.name)
def test_relative_links_resolve(doc):
    missing = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text()):
        if "://" in target:
            continue
        if not (doc.parent / target).exists():
            missing.append(target)
    assert missing == []
