"""Where code lives: the module layers of docs/architecture.md, no import cycles, and
DVC stage deps equal to the code each stage runs."""

from __future__ import annotations

import re

import pytest
import yaml

from .conftest import ROOT
from .importgraph import closure, cycles, graph, runs_code, stage_entry

# docs/architecture.md: the phases of the pipeline as packages, in the order data walks
# through them; a module may import modules of its own layer or below. ``nbv.common``
# holds two layers: the leaves, and the configuration that imports only them.
LEAVES = ["nbv.common.camera", "nbv.common.names", "nbv.common.io", "nbv.common.runner",
          "nbv.common.design"]
CONFIG = ["nbv.common.config_data", "nbv.common.config"]
PHASES = {2: "nbv.scenes", 3: "nbv.history", 4: "nbv.learn", 5: "nbv.explore", 6: "nbv.app",
          7: "stages"}


def _layer_of(modules) -> dict[str, int]:
    """{module: layer} for every module that has one (a module of no phase has none)."""
    out = {m: 0 for m in ["nbv", "nbv.common", "nbv.common.h5", *LEAVES]} | {m: 1 for m in CONFIG}
    for m in modules:
        for layer, pkg in PHASES.items():
            if m == pkg or m.startswith(pkg + "."):
                out[m] = layer
    return out


@pytest.fixture(scope="module")
def project():
    return graph(ROOT)


def test_every_module_has_a_layer(project):
    """Every module lives in a phase package (or is a leaf or the configuration)."""
    mods, _ = project
    layer_of = _layer_of(mods)
    assert sorted(set(mods) - set(layer_of)) == [], "put new modules in a phase package"
    assert sorted(set(layer_of) - set(mods)) == []


def test_the_packages_are_the_phases(project):
    mods, _ = project
    packages = sorted(m for m, p in mods.items() if p.name == "__init__.py")
    assert packages == sorted(["nbv", "nbv.common", *PHASES.values()])


def test_no_module_imports_a_higher_layer(project):
    mods, g = project
    layer = _layer_of(mods)
    upward = [f"{m} (layer {layer[m]}) imports {d} (layer {layer[d]})"
              for m in sorted(g) for d in sorted(g[m]) if layer[d] > layer[m]]
    assert upward == []


def test_no_import_cycles(project):
    assert cycles(project[1]) == []


def test_leaves_and_config_import_nothing_of_ours_beyond_the_leaves(project):
    _, g = project
    top = {"nbv", "nbv.common"}
    for m in LEAVES:
        assert g[m] - top == set(), m
    assert g["nbv.common.config_data"] - top <= {"nbv.common.camera"}
    assert g["nbv.common.config"] - top <= {"nbv.common.config_data", "nbv.common.camera",
                                            "nbv.common.names"}


def test_data_stages_do_not_run_the_learning_configuration(project):
    """A new train or explore parameter (nbv/common/config.py) must not rerun render or samples."""
    _, g = project
    for stage in ("stages.scenes", "stages.render", "stages.samples"):
        assert "nbv.common.config" not in closure(g, stage), stage


def test_the_layers_are_documented(project):
    """docs/architecture.md names every package and module (``learn.train``)."""
    mods, _ = project
    text = (ROOT / "docs" / "architecture.md").read_text()
    missing = [m for m in _layer_of(mods) if m.startswith("nbv.")
               and not {f"`{m.removeprefix('nbv.')}`", f"`{m.removeprefix('nbv.')}/`"} & {
                   w for w in re.findall(r"`[^`]+`", text)}]
    assert missing == []


def _stages():
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    for name, st in dvc["stages"].items():
        body = st.get("do", st)
        deps = [d if isinstance(d, str) else next(iter(d)) for d in body.get("deps", [])]
        yield name, body["cmd"], deps


@pytest.mark.parametrize("stage,cmd,deps", list(_stages()), ids=[s[0] for s in _stages()])
def test_stage_deps_are_exactly_the_code_it_runs(project, stage, cmd, deps):
    mods, g = project
    entry = stage_entry(cmd)
    assert entry in mods, f"stage {stage}: cannot find the module its cmd runs: {cmd!r}"
    runs = {mods[m].relative_to(ROOT).as_posix() for m in closure(g, entry)
            if runs_code(mods[m])}
    listed = {d for d in deps if d.endswith(".py")}
    missing, extra = sorted(runs - listed), sorted(listed - runs)
    assert not missing, f"stage {stage}: runs {missing} but dvc.yaml does not list them"
    assert not extra, f"stage {stage}: dvc.yaml lists {extra}, which the stage does not run"
