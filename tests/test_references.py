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
# a section cited by title: docs/<page>.md "Title", [page.md](page.md), "Title" or
# README.md "Title", the title possibly wrapped onto a comment's next line
SECTION = re.compile(r'((?:docs/)?[\w-]+\.md)(?:\]\([^)]*\))?,?[ \t]+"([^"]+)"')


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


SECTION_TEXTS = sorted([ROOT / "README.md", ROOT / "params.yaml", ROOT / "dvc.yaml",
                        ROOT / "Makefile", *(ROOT / "docs").glob("*.md"),
                        *(ROOT / "scripts").glob("*.sh"),
                        *(p for p in TEXTS if p.suffix == ".py")])


def _headings(page) -> set[str]:
    return {" ".join(h.lstrip("#").split()) for h in page.read_text().splitlines()
            if h.startswith("#")}


def test_cited_sections_exist():
    """A section a text cites by its title (``docs/parameters.md "Train"``) is a heading
    of that page, the title whole or its start before a parenthesis: the README, the
    docs, params.yaml's and dvc.yaml's comments, the code's docstrings and comments."""
    problems, found = [], 0
    for path in SECTION_TEXTS:
        if path.name == "test_references.py":  # its examples are not citations
            continue
        text = re.sub(r"\n[ \t]*(?:#+[ \t]*)?", " ", path.read_text())  # unwrap lines
        for page, title in SECTION.findall(text):
            title = " ".join(title.split())
            name = page.removeprefix("docs/")
            target = ROOT / "README.md" if page == "README.md" else ROOT / "docs" / name
            if not target.is_file():
                problems.append(f"{path.relative_to(ROOT)}: {page} does not exist")
                continue
            found += 1
            if not any(h == title or h.startswith(title + " (") for h in _headings(target)):
                problems.append(f'{path.relative_to(ROOT)}: {page} has no section "{title}"')
    assert found > 20 and problems == []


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


def test_readme_is_a_first_document():
    """The README stays a user's first document (at most 250 lines: the rest lives in
    docs/), and no user document narrates the project's issues."""
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        assert not re.search(r"\bissue #?\d+", doc.read_text(), re.I), doc.name
