"""The benchmark configuration (scripts/benchmark.py): three disjoint room sets of the
kinds the issue asks for, overrides that load, and the summary's figures by hand."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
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
                       ("onpolicy.beta", params.onpolicy.beta)):
        assert f"`{key}: {value}`" in doc, key
    # the default recipe (soft): the rounds' soft targets, the paper-recipe models' labels
    assert params.round_train.target == "soft" and params.train.target == "hard"
    assert params.train.value_horizon == 0 and "`onpolicy.train: {target: soft}`" in doc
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


def _coverage_text(runs):
    """coverage.csv text of runs {(strategy, room, start): [coverage per step]}."""
    from nbv.explore.report import COVERAGE_COLUMNS

    rows = [",".join(COVERAGE_COLUMNS)]
    for (strategy, room, start), cov in runs.items():
        rows += [f"{strategy},{room},{start},{t},0,,0,{c:.6f}" for t, c in enumerate(cov)]
    return "\n".join(rows) + "\n"


def test_runs_read_back_from_coverage_csv():
    text = _coverage_text({("Count", "a", 3): [0.1, 0.4, 0.7], ("X", "b", 0): [0.2, 0.2]})
    runs = benchmark.runs_of_coverage(text)
    assert runs[("Count", "a", 3)] == pytest.approx((0.7, 0.4))
    assert runs[("X", "b", 0)] == pytest.approx((0.2, 0.2))
    with pytest.raises(ValueError, match="columns"):
        benchmark.runs_of_coverage("step,strategy\n0,X\n")


def test_paired_over_seeds_by_hand():
    """Two seeds, each with its own ours; rooms a, b (kind p) and c (kind h), one start
    each: the pooled difference, its room-clustered SE over rooms whose runs span both
    seeds, the seeds' spread, and the targets judged on 2 SE."""
    def seed(ours, finals):
        r = {}
        for room, (f_ours, f_base) in finals.items():
            r[(ours, room, 0)] = (f_ours, f_ours / 2)
            for b in benchmark.HANDMADE:
                r[(b, room, 0)] = (f_base, f_base / 2)
            r[("Other", room, 0)] = (0.0, 0.0)  # not ours in this seed: never paired
        return r
    runs = {"0": seed("M@r1", {"a": (0.8, 0.5), "b": (0.8, 0.6), "c": (0.7, 0.6)}),
            "1": seed("M@r2", {"a": (0.7, 0.5), "b": (0.8, 0.6), "c": (1.0, 0.6)})}
    kinds = {"a": "p", "b": "p", "c": "h"}
    out = benchmark.paired_over_seeds(runs, {"0": "M@r1", "1": "M@r2"}, kinds)
    pooled = out["pooled"]["BaseGain"]
    # differences: seed 0 (0.3, 0.2, 0.1), seed 1 (0.2, 0.2, 0.4); room means 0.25, 0.2, 0.25
    assert pooled["runs"] == 6 and pooled["rooms"] == 3 and pooled["seeds"] == 2
    assert pooled["final_mean"] == pytest.approx(1.4 / 6, abs=1e-6)
    room_means = np.array([0.25, 0.2, 0.25])
    assert pooled["final_se_rooms"] == pytest.approx(room_means.std(ddof=1) / np.sqrt(3),
                                                     abs=1e-6)
    assert pooled["final_seed_std"] == pytest.approx(np.std([0.6 / 3, 0.8 / 3], ddof=1),
                                                     abs=1e-6)
    assert pooled["auc_mean"] == pytest.approx(0.7 / 6, abs=1e-6)
    assert out["h"]["Count"]["runs"] == 2 and out["h"]["Count"]["final_se_rooms"] is None
    t = benchmark.targets(out, train_kinds={"p"})
    assert t["final_above_basegain"]["met"]            # 0.233 > 2 x 0.017
    assert t["auc_at_least_od2"]["pooled"]["met"]
    assert list(t["leave_one_kind_out_above_basegain"]) == ["h"]
    assert not t["leave_one_kind_out_above_basegain"]["h"]["final"]["met"]  # one room: no SE


def test_runs_csv_round_trip():
    """A seed's runs written to runs.csv read back to the same floats; a file of other
    columns is an error naming it."""
    runs = {("Count", "a", 3): (0.7, 1 / 3), ("M@r1", "b", 0): (0.123456789012345, 0.2)}
    assert benchmark.read_runs_csv(benchmark.runs_csv(runs), "x/runs.csv") == runs
    with pytest.raises(ValueError, match="x/runs.csv: columns"):
        benchmark.read_runs_csv("strategy,room\nA,b\n", "x/runs.csv")


def _random_runs(rng, ours, rooms, starts):
    r = {}
    for room in rooms:
        shift = rng.normal(0, 0.05)  # a room's runs correlated: what the clustered SE sees
        for start in starts:
            base = rng.uniform(0.5, 0.9)
            for b in benchmark.HANDMADE:
                r[(b, room, start)] = (base, base * 0.8)
            f = base + shift + rng.normal(0, 0.02)
            r[(ours, room, start)] = (f, f * 0.8 + rng.normal(0, 0.01))
    return r


def test_a_seed_known_only_by_its_paired_figures_folds_into_the_pairing():
    """Three seeds over the same rooms and starts. Seed 0 given by its own paired figures
    (its runs gone) against all three seeds' runs: the mean, the per-run SE and the seeds'
    spread are the same, and the room-clustered SE is the run-weighted mean of the parts'
    SEs, never below the exact one; with three identical seeds the bound is exact."""
    rng = np.random.default_rng(5)
    rooms, starts = ["a", "b", "c", "d"], [0, 1, 2]
    kinds = {"a": "p", "b": "p", "c": "h", "d": "h"}
    ours = {"0": "M@r1", "1": "M@r2", "2": "M@r1"}
    runs = {s: _random_runs(rng, ours[s], rooms, starts) for s in ours}
    exact = benchmark.paired_over_seeds(runs, ours, kinds)
    own0 = benchmark.paired_over_seeds({"0": runs["0"]}, ours, kinds)  # seed 0's paired.json
    rest = benchmark.paired_over_seeds({k: runs[k] for k in ("1", "2")}, ours, kinds)
    folded = benchmark.paired_over_seeds({k: runs[k] for k in ("1", "2")}, ours, kinds,
                                         aggregates={"0": own0})
    assert list(folded) == list(exact) == ["h", "p", "pooled"]
    for kind in exact:
        for b in benchmark.HANDMADE:
            x, f = exact[kind][b], folded[kind][b]
            assert (f["runs"], f["rooms"], f["seeds"]) == (x["runs"], x["rooms"], x["seeds"])
            assert f["se_rooms_bound"] and "se_rooms_bound" not in x
            for m in ("final", "auc"):
                assert f[f"{m}_mean"] == pytest.approx(x[f"{m}_mean"], abs=2e-6)
                assert f[f"{m}_se"] == pytest.approx(x[f"{m}_se"], abs=2e-6)
                assert f[f"{m}_seed_std"] == pytest.approx(x[f"{m}_seed_std"], abs=2e-6)
                bound = (own0[kind][b][f"{m}_se_rooms"] + 2 * rest[kind][b][f"{m}_se_rooms"]) / 3
                assert f[f"{m}_se_rooms"] == pytest.approx(bound, abs=2e-6)
                assert f[f"{m}_se_rooms"] >= x[f"{m}_se_rooms"] - 1e-6
    assert folded["pooled"]["Count"]["auc_se_rooms"] > exact["pooled"]["Count"]["auc_se_rooms"] + 1e-4
    same = {s: runs["0"] for s in ("0", "1", "2")}
    one = {s: "M@r1" for s in same}
    exact = benchmark.paired_over_seeds(same, one, kinds)
    folded = benchmark.paired_over_seeds({k: same[k] for k in ("1", "2")}, one, kinds,
                                         aggregates={"0": own0})
    assert folded["pooled"]["Count"]["auc_se_rooms"] == pytest.approx(
        exact["pooled"]["Count"]["auc_se_rooms"], abs=2e-6)
    short = {kind: {b: {**e, "runs": e["runs"] - 1} for b, e in v.items()} for kind, v in own0.items()}
    with pytest.raises(ValueError, match="different runs"):
        benchmark.paired_over_seeds({k: runs[k] for k in ("1", "2")}, ours, kinds,
                                    aggregates={"0": short})
    with pytest.raises(ValueError, match="different runs"):  # two seeds by their figures
        benchmark.paired_over_seeds({}, ours, kinds, aggregates={"0": own0, "1": short})
    fewer = {"1": {k: v for k, v in runs["1"].items() if k[2] != 2}}  # a start fewer
    with pytest.raises(ValueError, match="different runs"):
        benchmark.paired_over_seeds(fewer, ours, kinds, aggregates={"0": own0})
    no_h = {kind: v for kind, v in own0.items() if kind != "h"}
    with pytest.raises(ValueError, match="h/Random: not every seed"):
        benchmark.paired_over_seeds({k: runs[k] for k in ("1", "2")}, ours, kinds,
                                    aggregates={"0": no_h})


def test_export_rebuilds_a_seed_whose_experiment_is_gone(tmp_path):
    """The tracked record alone (summary.json and seed_0/, its experiment commit not in
    this clone): the summary is rebuilt from them, seed 0's pairing is its own paired
    figures, its train kinds are the test kinds it did not leave out."""
    src = ROOT / "eval" / "benchmark" / "soft"
    earlier = json.loads((src / "summary.json").read_text())
    entry = earlier["per_seed"]["0"]
    out = tmp_path / "soft"
    (out / "seed_0").mkdir(parents=True)
    shutil.copytree(src / "seed_0" / "eval", out / "seed_0" / "eval")
    gone = "0" * 40
    sm = benchmark.export("benchmark-soft", [0], gone, out, {"0": 1.0}, {"0": gone}, "soft",
                          {"per_seed": {"0": {**entry, "experiment_commit": gone}}})
    assert sm["runs_missing"] == ["0"]
    assert benchmark.train_kinds_of(entry) == {"procedural"}
    for kind, vs in entry["ours_vs"].items():
        for b in benchmark.HANDMADE:
            got = sm["paired_over_seeds"][kind][b]
            assert got["auc_mean"] == pytest.approx(vs[b]["auc_mean"], abs=1e-6)
            assert got["auc_se_rooms"] == pytest.approx(vs[b]["auc_se_rooms"], abs=1e-6)
    assert set(sm["targets"]["leave_one_kind_out_above_basegain"]) == {"procedural_house",
                                                                      "mesh_house"}
    assert "≤" in (out / "summary.md").read_text()
    # a second rebuilt seed whose runs are tracked (runs.csv) joins by its runs
    report = json.loads((src / "seed_0" / "eval/exploration/metrics.json").read_text())
    rooms = [r for k, e in report["by_kind"].items() if k != "pooled" for r in e["rooms"]]
    runs = {(s, room, start): (0.9 if s == entry["ours"] else 0.8, 0.7)
            for s in (entry["ours"], *benchmark.HANDMADE) for room in rooms
            for start in report["starts"]}
    shutil.copytree(out / "seed_0", out / "seed_1")
    (out / "seed_1" / benchmark.RUNS_CSV).write_text(benchmark.runs_csv(runs))
    sm = benchmark.export("benchmark-soft", [0, 1], gone, out, {}, {"0": gone, "1": gone},
                          "soft", {"per_seed": {"0": entry, "1": entry}})
    assert sm["runs_missing"] == ["0"]
    pooled = sm["paired_over_seeds"]["pooled"]["Count"]
    assert (pooled["runs"], pooled["seeds"]) == (2 * entry["ours_vs"]["pooled"]["Count"]["runs"], 2)
    assert pooled["final_mean"] == pytest.approx(
        (entry["ours_vs"]["pooled"]["Count"]["final_mean"] + 0.1) / 2, abs=1e-6)
    with pytest.raises(SystemExit, match="has no entry"):
        benchmark.export("benchmark-soft", [0], gone, out, {}, {"0": gone}, "soft", {})
