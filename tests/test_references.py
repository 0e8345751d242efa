"""Text that matches the code: every ``nbv.<module>[.<name>]`` the docs and the code's
own comments cite exists, and every relative link of the docs resolves."""

from __future__ import annotations

import ast
import re

import pytest

from .conftest import ROOT

TEXTS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
                *(ROOT / "nbv").glob("*.py"), *(ROOT / "stages").glob("*.py"),
                *(ROOT / "bench").glob("*.py"), *(ROOT / "tests").glob("*.py")])
REF = re.compile(r"\bnbv\.([a-z_]+)(?:\.([A-Za-z_][A-Za-z0-9_]*))?")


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
        refs = [(m.group(1), m.group(2)) for m in REF.finditer(text)]
        for m in re.finditer(r"from nbv\.([a-z_]+) import (?:\(([^)]*)\)|([^\n(]+))", text):
            names = (m.group(2) or m.group(3)).split("#")[0]
            refs += [(m.group(1), n.split(" as ")[0].strip()) for n in names.split(",")
                     if n.strip()]
        for module, name in refs:
            mod = ROOT / "nbv" / f"{module}.py"
            where = f"{path.relative_to(ROOT)}: nbv.{module}" + (f".{name}" if name else "")
            if not mod.is_file():
                problems.append(f"{where}: no module nbv/{module}.py")
            elif name and name not in _top_level_names(mod) and name not in ("py",):
                problems.append(f"{where}: nbv/{module}.py defines no {name}")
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
