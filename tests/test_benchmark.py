"""The benchmark configuration (scripts/benchmark.py): three disjoint room sets of the
kinds the issue asks for, overrides that load, and the summary's figures by hand."""

import shutil
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import benchmark  # noqa: E402


@pytest.fixture(scope="module")
def configured(tmp_path_factory):
    from dvc.utils.hydra import apply_overrides

    from nbv.common.config import load_params

    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    sets = benchmark.room_sets(raw)
    path = tmp_path_factory.mktemp("bench") / "params.yaml"
    shutil.copy(ROOT / "params.yaml", path)
    apply_overrides(str(path), benchmark.overrides(raw, sets, seed=2))
    return sets, load_params(path)


def test_three_disjoint_room_sets_of_three_kinds(configured):
    sets, params = configured
    train, val, test = (set(sets[k]) for k in ("train", "validation", "test"))
    assert not (train & val or train & test or val & test)
    assert len(test) >= 24 and len(val) >= 6
    assert tuple(params.dataset.train_rooms) == tuple(sets["train"])
    assert tuple(params.explore.rooms) == tuple(sets["test"])
    assert tuple(params.explore.validation_rooms) == tuple(sets["validation"])
    kind = {r: params.explore.room_kind(r, params.scenes) for r in [*val, *test, *train]}
    test_kinds = {kind[r] for r in test}
    assert {"procedural", "procedural_house", "mesh_house"} <= test_kinds
    assert {kind[r] for r in val} == {"procedural", "procedural_house"}
    assert {kind[r] for r in train} == {"procedural"}  # the house kinds: left out
    assert all(r in params.rooms for r in [*train, *val, *test])


def test_the_recipe_is_the_one_documented(configured):
    """What docs/results-benchmark.md says the benchmark runs is what it runs."""
    _, params = configured
    doc = (ROOT / "docs" / "results-benchmark.md").read_text()
    for key, value in (("onpolicy.aggregate", params.onpolicy.aggregate),
                       ("onpolicy.beta", params.onpolicy.beta),
                       ("train.target", params.train.target),
                       ("train.value_horizon", params.train.value_horizon)):
        assert f"`{key}: {value}`" in doc, key
    rounds = ", ".join(f"{k}: {v}" for k, v in params.onpolicy.rounds.items())
    assert f"`onpolicy.rounds: {{{rounds}}}`" in doc
    assert params.train.seed == 2 and params.explore.ours is None
    for name in params.explore.strategies:
        assert name.split("@")[0] in doc, name


def test_summary_figures_by_hand():
    report = {
        "quality": {"ours": "CNN5D@r2", "ours_final": 0.9, "ours_auc": 0.7,
                    "ours_chosen_on": "validation", "test_rooms": 3,
                    "room_kinds": {"procedural": 2, "mesh_house": 1}},
        "strategies": {"BaseGain": {"final_mean": 0.8, "auc_mean": 0.6},
                       "CNN5D@r2": {"final_mean": 0.9, "auc_mean": 0.7}},
        "by_kind": {"procedural": {"rooms": ["a", "b"], "strategies": {}},
                    "mesh_house": {"rooms": ["c"], "strategies": {
                        "BaseGain": {"final_mean": 0.5, "auc_mean": 0.4},
                        "CNN5D@r2": {"final_mean": 0.6, "auc_mean": 0.45}}},
                    "pooled": {"rooms": ["a", "b", "c"], "strategies": {}}}}
    paired = {"pooled": {"CNN5D@r2": {"BaseGain": {"final_mean": 0.1}}, "CNN5D": {}}}
    s = benchmark.seed_summary(report, paired, {"ranking": [{"model": "CNN5D@r2"}]},
                               {"procedural"})
    assert s["leave_one_kind_out"] == {"mesh_house": {
        "rooms": 1, "ours_final": 0.6, "ours_auc": 0.45, "basegain_final": 0.5,
        "basegain_auc": 0.4}}
    assert s["ours_vs"] == {"pooled": {"BaseGain": {"final_mean": 0.1}}}
    over = benchmark.over_seeds({"0": {"ours_auc": 0.7}, "1": {"ours_auc": 0.8},
                                 "2": {"ours_auc": 0.9}})
    assert over["ours_auc"]["mean"] == pytest.approx(0.8)
    assert over["ours_auc"]["std"] == pytest.approx(0.1) and over["ours_auc"]["seeds"] == 3
