"""Where code lives: the module layers of docs/architecture.md, no import cycles, and
DVC stage deps equal to the code each stage runs."""

from __future__ import annotations

import pytest
import yaml

from .conftest import ROOT
from .importgraph import closure, cycles, graph, runs_code, stage_entry

# docs/architecture.md: a module may import modules of its own layer or below.
LAYERS = {
    0: ["nbv", "nbv.camera", "nbv.names", "nbv.io", "nbv.runner", "nbv.design"],
    1: ["nbv.config_data", "nbv.config"],
    2: ["nbv.views", "nbv.scenefile", "nbv.scenes", "nbv.procedural", "nbv.render",
        "nbv.houses"],
    3: ["nbv.volume", "nbv.utility", "nbv.oracle", "nbv.room_volume"],
    4: ["nbv.frames", "nbv.samplefile", "nbv.samples", "nbv.onpolicyfile", "nbv.shards",
        "nbv.dataset", "nbv.inputs"],
    5: ["nbv.nets", "nbv.resnet", "nbv.checkpoint", "nbv.train", "nbv.evaluate"],
    6: ["nbv.explore_room", "nbv.strategies", "nbv.explore", "nbv.explore_report",
        "nbv.compare", "nbv.onpolicy"],
    7: ["nbv.cli", "nbv.inspect_cmd", "nbv.viz", "nbv.ablations"],
    8: ["stages", "stages._common", "stages.scenes", "stages.houses", "stages.house_room",
        "stages.render", "stages.samples",
        "stages.dataset", "stages.train", "stages.evaluate", "stages.explore",
        "stages.compare", "stages.onpolicy_start", "stages.onpolicy", "stages.dataset_onpolicy",
        "stages.train_onpolicy"],
}
LAYER_OF = {m: k for k, ms in LAYERS.items() for m in ms}
LEAVES = ["nbv.camera", "nbv.names", "nbv.io", "nbv.runner", "nbv.design"]


@pytest.fixture(scope="module")
def project():
    return graph(ROOT)


def test_every_module_has_a_layer(project):
    mods, _ = project
    assert sorted(set(mods) - set(LAYER_OF)) == [], "add new modules to LAYERS and the doc"
    assert sorted(set(LAYER_OF) - set(mods)) == []


def test_no_module_imports_a_higher_layer(project):
    _, g = project
    upward = [f"{m} (layer {LAYER_OF[m]}) imports {d} (layer {LAYER_OF[d]})"
              for m in sorted(g) for d in sorted(g[m]) if LAYER_OF[d] > LAYER_OF[m]]
    assert upward == []


def test_no_import_cycles(project):
    assert cycles(project[1]) == []


def test_leaves_and_config_import_nothing_of_ours_beyond_the_leaves(project):
    _, g = project
    for m in LEAVES:
        assert g[m] - {"nbv"} == set(), m
    assert g["nbv.config_data"] - {"nbv"} <= {"nbv.camera"}
    assert g["nbv.config"] - {"nbv"} <= {"nbv.config_data", "nbv.camera", "nbv.names"}


def test_data_stages_do_not_run_the_learning_configuration(project):
    """A new train or explore parameter (nbv/config.py) must not rerun render or samples."""
    _, g = project
    for stage in ("stages.scenes", "stages.render", "stages.samples"):
        assert "nbv.config" not in closure(g, stage), stage


def test_the_layers_are_documented():
    text = (ROOT / "docs" / "architecture.md").read_text()
    for m in LAYER_OF:
        if m.startswith("nbv."):
            assert f"`{m.removeprefix('nbv.')}`" in text, m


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
