"""The dataset stage: gather, balance, split, shard, manifest (docs/method.md section 8)."""

import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from nbv.common import design
from nbv.common.config import ConfigError, from_dict
from nbv.history.samplefile import SAMPLES_FILE, read_samples
from nbv.learn.dataset import (
    DatasetConfig,
    DatasetError,
    assign_rooms,
    balance,
    gather,
    held_out_pool,
    split_by_sample,
    split_counts,
)
from nbv.learn.shards import SCHEMA, SPLITS, read_shard

from .conftest import params_section
from .fixtures_samples import build_small_dataset

ROOMS = ("room_a", "room_b", "room_c")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(samples_dir, out_dir, manifest) of a by-sample dataset of ROOMS (room_x held out)."""
    return build_small_dataset(tmp_path_factory.mktemp("ds"), ROOMS, split_by="sample")


@pytest.fixture(scope="module")
def built_view(tmp_path_factory):
    """(samples_dir, out_dir, manifest) of a by-view dataset (the default) of ROOMS."""
    return build_small_dataset(tmp_path_factory.mktemp("dsv"), ROOMS)


def _split_arrays(out, manifest, split, keys=None):
    parts = [read_shard(out / s, keys) for s in manifest["shards"][split]]
    arrays = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    return arrays, [p[1] for p in parts]


# --------------------------------------------------------------------------- #
# Configuration
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("change, key", [
    ({"fractions": [0.7, 0.2, 0.2]}, "dataset.fractions: must sum to 1"),
    ({"fractions": [0.0, 0.5, 0.5]}, "dataset.fractions: need train > 0"),
    ({"cap_per_class": 0}, "dataset.cap_per_class"),
    ({"shard_size": 0}, "dataset.shard_size"),
    ({"split_by": "voxel"}, "dataset.split_by: expected one of"),
    ({"compression": "zstd"}, "dataset.compression: expected one of"),
    ({"train_rooms": []}, "dataset.train_rooms"),
    ({"train_rooms": ["a", "a"]}, "dataset.train_rooms: a room is listed twice"),
    ({"train_rooms": ["a", "b"], "split_by": "room"}, "dataset.split_by: 'room' needs"),
    ({"extra": 1}, "dataset.extra: unknown key"),
])
def test_bad_config_names_the_key(change, key):
    raw = {"train_rooms": ["a", "b", "c"], "split_by": "sample", "fractions": [0.7, 0.15, 0.15],
           "cap_per_class": None, "shard_size": 4096, "compression": "gzip", **change}
    with pytest.raises(ConfigError, match=key.replace("(", r"\(")):
        from_dict(DatasetConfig, raw, "dataset")


def test_good_config_loads():
    cfg = from_dict(DatasetConfig, {"train_rooms": ["a", "b", "c"], "split_by": "room",
                                    "fractions": [0.7, 0.15, 0.15], "cap_per_class": 100000,
                                    "shard_size": 4096, "compression": "gzip"}, "dataset")
    assert cfg.fractions == (0.70, 0.15, 0.15) and cfg.cap_per_class == 100000


# --------------------------------------------------------------------------- #
# Balance and split
# --------------------------------------------------------------------------- #
def _skewed_labels(seed=0):
    rng = np.random.default_rng(seed)
    return rng.choice(4, size=2000, p=[0.4, 0.3, 0.2, 0.1]).astype(np.int8)


def test_balance_downsamples_to_the_rarest():
    labels = _skewed_labels()
    rarest = np.bincount(labels).min()
    idx = balance(labels, seed=1)
    assert len(np.unique(idx)) == len(idx)  # without replacement
    assert np.bincount(labels[idx], minlength=4).tolist() == [rarest] * 4
    assert not np.array_equal(idx, balance(labels, seed=2))  # the seed matters
    np.testing.assert_array_equal(idx, balance(labels, seed=1))  # and fixes the choice


def test_balance_cap_and_empty_class():
    labels = _skewed_labels()
    idx = balance(labels, seed=1, cap_per_class=50)
    assert np.bincount(labels[idx], minlength=4).tolist() == [50] * 4
    with pytest.raises(DatasetError, match="'right'"):
        balance(labels[labels != 3], seed=1)


def test_split_by_sample_fractions_and_per_class_balance():
    labels = _skewed_labels()
    idx = balance(labels, seed=3, cap_per_class=100)
    splits = split_by_sample(labels, idx, (0.70, 0.15, 0.15), seed=3)
    for s, n in zip(SPLITS, (70, 15, 15)):
        assert np.bincount(labels[splits[s]], minlength=4).tolist() == [n] * 4, s
    allidx = np.concatenate(list(splits.values()))
    assert len(np.unique(allidx)) == len(allidx) == len(idx)  # disjoint, covering
    assert set(allidx.tolist()) == set(idx.tolist())
    assert split_counts(7, (0.70, 0.15, 0.15)) == (5, 1, 1)
    assert split_counts(1000, (0.7225, 0.1275, 0.15)) == (722, 128, 150)


def test_assign_rooms_counts_and_seed():
    rooms = [f"r{i}" for i in range(10)]
    a = assign_rooms(rooms, (0.7, 0.15, 0.15), seed=5)
    assert [len(a[s]) for s in SPLITS] == [6, 2, 2]  # val, test: round(1.5) = 2 rooms
    assert sorted(sum(a.values(), ())) == sorted(rooms)
    assert assign_rooms(rooms, (0.7, 0.15, 0.15), seed=5) == a
    assert any(assign_rooms(rooms, (0.7, 0.15, 0.15), seed=s) != a for s in range(6, 10))
    assert [len(x) for x in assign_rooms(rooms[:3], (0.7, 0.15, 0.15), 0).values()] == [1, 1, 1]


# --------------------------------------------------------------------------- #
# Gather
# --------------------------------------------------------------------------- #
def test_gather_drops_all_zero_and_keeps_provenance(built):
    samples, _, _ = built
    pool = gather(samples, ROOMS)
    for r, name in enumerate(ROOMS):
        a, _ = read_samples(samples / name / SAMPLES_FILE)
        mine = pool.row[pool.room == r]
        np.testing.assert_array_equal(mine, np.flatnonzero(~a["all_zero"]))
        assert pool.all_zero_dropped[name] == int(a["all_zero"].sum()) > 0
        np.testing.assert_array_equal(pool.arrays["view"][pool.room == r], a["view"][mine])
    assert pool.levels == (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def test_exploration_rooms_are_refused_and_never_included(built):
    samples, out, manifest = built
    with pytest.raises(ConfigError, match="dataset.train_rooms: 'room_c' is also an "
                                          "exploration room"):
        gather(samples, ROOMS, exclude_rooms=("room_c", "room_x"))
    for s in SPLITS:
        assert "room_x" not in manifest["rooms"][s].split(",")
        for shard in manifest["shards"][s]:
            a, attrs = read_shard(out / shard, ["room"])
            assert "room_x" not in attrs["rooms"]
            assert set(np.asarray(attrs["rooms"])[a["room"]]) <= set(ROOMS)


def test_missing_samples_file_names_it(tmp_path):
    from nbv.history.samplefile import SamplesError

    with pytest.raises(SamplesError, match="room_q"):
        gather(tmp_path, ["room_q"])


# --------------------------------------------------------------------------- #
# The written dataset
# --------------------------------------------------------------------------- #
def test_splits_balanced_and_manifest_counts(built):
    _, out, manifest = built
    total = 0
    for s in SPLITS:
        a, metas = _split_arrays(out, manifest, s, ["label"])
        counts = np.bincount(a["label"], minlength=4).tolist()
        assert len(set(counts)) == 1, (s, counts)  # every class equal in every split
        c = manifest["counts"][s]
        assert [c["up"], c["down"], c["left"], c["right"]] == counts and c["total"] == sum(counts)
        sizes = [m["n_samples"] for m in metas]
        assert all(n == 100 for n in sizes[:-1]) and 0 < sizes[-1] <= 100
        assert [m["shard_index"] for m in metas] == list(range(len(metas)))
        assert {m["n_shards"] for m in metas} == {len(metas)} and {m["split"] for m in metas} == {s}
        total += sum(counts)
    # Per class: the rarest class's count, cut 70/15/15.
    rarest = min(manifest["gathered"][d] for d in ("up", "down", "left", "right"))
    assert tuple(manifest["counts"][s]["up"] for s in SPLITS) == split_counts(rarest,
                                                                              (.7, .15, .15))
    assert manifest["n_samples"] == total == 4 * rarest
    assert manifest["gathered"]["all_zero_dropped"] > 0


def test_shards_hold_exactly_their_source_samples(built):
    # Every shard sample equals the samples-file sample its provenance names, with
    # the per-view depth expanded; no sample appears twice across splits.
    samples, out, manifest = built
    src = {r: read_samples(samples / r / SAMPLES_FILE)[0] for r in ROOMS}
    seen = set()
    for s in SPLITS:
        a, metas = _split_arrays(out, manifest, s)
        rooms = metas[0]["rooms"]
        for i in range(len(a["label"])):
            room = rooms[a["room"][i]]
            b = src[room]
            j = np.flatnonzero((b["view"] == a["view"][i])
                               & (b["level_index"] == a["level_index"][i])
                               & (b["combination"] == a["combination"][i]))
            assert len(j) == 1
            j = int(j[0])
            assert (room, j) not in seen
            seen.add((room, j))
            assert not b["all_zero"][j]
            for k in ("label", "gains", "n_tied", "level", "history", "utility_map"):
                np.testing.assert_array_equal(a[k][i], b[k][j], err_msg=k)
            np.testing.assert_allclose(a["utility"][i], b["utility"][j], atol=1e-6)
            np.testing.assert_array_equal(a["depth"][i], b["depth"][b["view"][j]])
            np.testing.assert_array_equal(a["scaled_depth"][i], b["scaled_depth"][b["view"][j]])


def test_two_runs_give_identical_arrays(tmp_path, built):
    samples, out1, m1 = built
    _, out2, m2 = build_small_dataset(samples.parent, ROOMS, name="again", split_by="sample")
    assert m1 == m2
    _, out3, m3 = build_small_dataset(samples.parent, ROOMS, seed=7, name="other_seed",
                                      split_by="sample")
    differs = False
    for s in SPLITS:
        for shard in m1["shards"][s]:
            a1, at1 = read_shard(out1 / shard)
            a2, at2 = read_shard(out2 / shard)
            assert at1 == at2
            for k in SCHEMA:
                np.testing.assert_array_equal(a1[k], a2[k], err_msg=f"{shard}:{k}")
        a1 = _split_arrays(out1, m1, s, ["view", "combination"])[0]
        a3 = _split_arrays(out3, m3, s, ["view", "combination"])[0]
        differs |= not (len(a1["view"]) == len(a3["view"])
                        and np.array_equal(a1["view"], a3["view"])
                        and np.array_equal(a1["combination"], a3["combination"]))
    assert differs  # a different seed selects other samples: the test can fail
    assert m1["params_hash"] != m3["params_hash"]


def test_split_by_room_keeps_rooms_disjoint(tmp_path):
    rooms = ("r0", "r1", "r2", "r3", "r4")
    _, out, manifest = build_small_dataset(tmp_path, rooms, extra_rooms=(), split_by="room",
                                           shard_size=1000)
    seen = {}
    for s in SPLITS:
        assert manifest["rooms"][s] and manifest["n_rooms"][s] >= 1  # every split has rooms
        a, metas = _split_arrays(out, manifest, s, ["room", "label"])
        names = set(np.asarray(metas[0]["rooms"])[a["room"]])
        assert names == set(manifest["rooms"][s].split(","))
        for n in names:
            assert n not in seen, f"{n} in {seen.get(n)} and {s}"
            seen[n] = s
        counts = np.bincount(a["label"], minlength=4)
        assert len(set(counts.tolist())) == 1 and counts[0] > 0, (s, counts)
    assert sorted(seen) == sorted(rooms)
    assert manifest["split_by"] == "room" and manifest["split_unit"] == "room"
    assert all(v == 0 for k, v in manifest["shared"].items()), manifest["shared"]


# --------------------------------------------------------------------------- #
# Leaks: the unit of a split never appears in two splits
# --------------------------------------------------------------------------- #
def _units_per_split(out, manifest):
    """split -> set of (room name, view) of its shards' samples."""
    units = {}
    for s in SPLITS:
        a, metas = _split_arrays(out, manifest, s, ["room", "view"])
        names = np.asarray(metas[0]["rooms"])[a["room"]]
        units[s] = set(zip(names.tolist(), a["view"].tolist()))
    return units


def test_default_split_is_by_view():
    import yaml

    from .conftest import ROOT

    assert yaml.safe_load((ROOT / "params.yaml").read_text())["dataset"]["split_by"] == "view"


def test_split_by_view_puts_no_view_in_two_splits(built_view):
    _, out, manifest = built_view
    units = _units_per_split(out, manifest)
    for i, a in enumerate(SPLITS):
        assert units[a], a
        for b in SPLITS[i + 1:]:
            assert not units[a] & units[b], (a, b, sorted(units[a] & units[b])[:5])
    assert manifest["split_by"] == "view" and manifest["split_unit"] == "(room, view)"
    assert {k: v for k, v in manifest["shared"].items() if k.startswith("views")} == {
        "views_train_val": 0, "views_train_test": 0, "views_val_test": 0}
    assert [manifest["n_views"][s] for s in SPLITS] == [len(units[s]) for s in SPLITS]
    for s in SPLITS:  # every room gives views to every split; each split balanced
        assert {r for r, _ in units[s]} == set(ROOMS), s
        a, _ = _split_arrays(out, manifest, s, ["label"])
        counts = np.bincount(a["label"], minlength=4)
        assert len(set(counts.tolist())) == 1 and counts[0] > 0, (s, counts)
    # 12 views per room cut 70/15/15 (split_counts: 8, 2, 2) before balancing drops some
    assert sum(manifest["n_views"].values()) <= 3 * 12
    assert manifest["n_views"]["val"] <= 3 * 2 and manifest["n_views"]["test"] <= 3 * 2


def test_split_by_sample_shares_views_and_says_so(built):
    # The check above can fail: today's protocol puts one view's samples in several splits.
    _, out, manifest = built
    units = _units_per_split(out, manifest)
    shared = len(units["train"] & units["test"])
    assert shared > 0 and manifest["shared"]["views_train_test"] == shared
    assert manifest["split_unit"] == "sample"


def test_split_by_view_is_seeded(tmp_path, built_view):
    samples = built_view[0]
    _, out1, m1 = build_small_dataset(samples.parent, ROOMS, name="v_again")
    _, out2, m2 = build_small_dataset(samples.parent, ROOMS, seed=9, name="v_seed9")
    assert m1 == built_view[2]
    assert _units_per_split(out1, m1) != _units_per_split(out2, m2)


def test_held_out_pool_balanced_and_refuses_training_rooms(built):
    samples = built[0]
    pool, idx = held_out_pool(samples, ["room_x"], ROOMS, seed=1)
    assert pool.rooms == ("room_x",)
    counts = np.bincount(pool.label[idx], minlength=4)
    assert len(set(counts.tolist())) == 1 and counts[0] > 0
    assert counts[0] == np.bincount(pool.label, minlength=4).min()
    with pytest.raises(ConfigError, match="evaluate.unseen_rooms: 'room_b' is a training room"):
        held_out_pool(samples, ["room_x", "room_b"], ROOMS, seed=1)


def test_cap_per_class(tmp_path):
    _, _, manifest = build_small_dataset(tmp_path, ROOMS, cap_per_class=40, split_by="sample")
    assert [manifest["counts"][s]["left"] for s in SPLITS] == list(split_counts(40, (.7, .15, .15)))


def test_stage_writes_dataset_and_manifest(tmp_path, monkeypatch, built):
    import json

    import stages.dataset as stage

    samples = built[0]
    cfg = params_section("dataset", train_rooms=list(ROOMS), shard_size=200)
    params = SimpleNamespace(dataset=cfg, base=SimpleNamespace(seed=2020, depth_max_m=5.5),
                             explore=SimpleNamespace(rooms=("room_x",)),
                             samples=params_section("samples"))
    monkeypatch.setattr("stages.dataset.load_params", lambda path: params)
    stage.main(["--samples", str(samples), "--out", str(tmp_path / "ds"),
                "--manifest", str(tmp_path / "metrics" / "dataset.json")])
    manifest = json.loads((tmp_path / "metrics" / "dataset.json").read_text())
    assert manifest == json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert all((tmp_path / "ds" / p).is_file() for s in SPLITS for p in manifest["shards"][s])
    assert not list(tmp_path.glob(".*.part"))
    # An exploration room among the training rooms stops the stage, naming the key.
    params.explore = SimpleNamespace(rooms=("room_b",))
    with pytest.raises(SystemExit, match="dataset.train_rooms: 'room_b'"):
        stage.main(["--samples", str(samples), "--out", str(tmp_path / "ds2"),
                    "--manifest", str(tmp_path / "m2.json")])
    assert not (tmp_path / "ds2").exists()


# --------------------------------------------------------------------------- #
# Mixed with on-policy samples (nbv.explore.onpolicy)
# --------------------------------------------------------------------------- #
def _mixed(root, share, name, rounds=("r1",), aggregate="balanced", **cfg_kwargs):
    """Synthetic samples of ROOMS (room_x held out), an on-policy aggregate of theirs and
    a mixed dataset at ``share``: (samples, onpolicy folder, out, manifest)."""
    from nbv.learn.mix import build_mixed_dataset

    from .fixtures_samples import write_onpolicy_tree

    root = Path(root)
    samples = root / "samples"
    if not samples.exists():
        build_small_dataset(root, ROOMS)
    onpolicy = root / ("onpolicy_" + "_".join(rounds))
    if not onpolicy.exists():
        write_onpolicy_tree(onpolicy, {r: read_samples(samples / r / SAMPLES_FILE)[0]
                                       for r in ROOMS}, rounds)
    cfg = params_section("dataset", **{"train_rooms": list(ROOMS), "shard_size": 100,
                                       **cfg_kwargs})
    out = root / name
    manifest = build_mixed_dataset(samples, onpolicy, out, cfg, share, 2020, 5.5,
                                   exclude_rooms=("room_x",), aggregate=aggregate)
    return samples, onpolicy, out, manifest


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    return _mixed(tmp_path_factory.mktemp("mix"), 0.25, "mix25")


def test_mix_counts_hold_the_share_exactly():
    from nbv.learn.mix import mix_counts

    assert mix_counts(np.array([50, 40, 60, 45]), np.array([30, 12, 20, 25]), 0.25) == (36, 12)
    assert mix_counts(np.array([50, 40, 60, 45]), np.array([30, 12, 20, 25]), 0.5) == (12, 12)
    assert mix_counts(np.array([50, 40, 60, 45]), np.array([30, 12, 20, 25]), 0.0) == (40, 0)
    assert mix_counts(np.array([50, 40, 60, 45]), np.array([30, 12, 20, 25]), 1.0) == (0, 12)
    assert mix_counts(np.array([50, 40, 60, 45]), np.array([30, 12, 20, 25]), 0.25, cap=8) == (6, 2)
    assert mix_counts(np.array([5, 5, 5, 5]), np.array([0, 3, 3, 3]), 0.0) == (5, 0)
    with pytest.raises(DatasetError, match="no on-policy sample of class 'up'"):
        mix_counts(np.array([5, 5, 5, 5]), np.array([0, 3, 3, 3]), 0.5)


def test_mixed_dataset_holds_the_share_in_every_split_and_class(mixed):
    _, _, out, manifest = mixed
    for s in SPLITS:
        a, metas = _split_arrays(out, manifest, s, ["label", "source"])
        per = np.stack([np.bincount(a["label"][a["source"] == k], minlength=4) for k in (0, 1)])
        assert (per == per[:, :1]).all(), (s, per)  # every class: the same k_N and k_P
        k_n, k_p = per[:, 0]
        assert k_p > 0 and k_p == int(np.floor(0.25 * (k_n + k_p) + 0.5)), (s, k_n, k_p)
        got = manifest["onpolicy"]["counts"][s]
        assert (got["neighbourhood"], got["onpolicy"]) == (4 * k_n, 4 * k_p)
        assert got["share"] == pytest.approx(k_p / (k_n + k_p), abs=1e-6)
        assert all(m["policies"] == ["r1/OracleDepth2", "r1/CNN5D@r0"] for m in metas)


def test_aggregate_all_keeps_every_sample_and_weighs_by_the_share(mixed):
    """onpolicy.aggregate: all (DAgger's aggregate): every usable sample of both pools is
    in the dataset, each in its view's split; the sampling weights give every class 1/4
    and the on-policy samples ``share`` of each class."""
    from nbv.learn.dataset import gather
    from nbv.learn.mix import gather_onpolicy, split_sampling_weights

    samples, onpolicy, _, _ = mixed
    _, _, out, manifest = _mixed(mixed[0].parent, 0.25, "mix_all", aggregate="all")
    pool = gather(samples, ROOMS, ("room_x",))
    opool = gather_onpolicy(onpolicy, pool.rooms, pool.n_views, ("room_x",))
    assert manifest["n_samples"] == len(pool) + len(opool)  # none left out
    assert manifest["onpolicy"]["aggregate"] == "all"
    assert sum(manifest["onpolicy"]["counts"][s]["onpolicy"] for s in SPLITS) == len(opool)
    units = {}
    for s in SPLITS:
        a, _ = _split_arrays(out, manifest, s, ["label", "source", "room", "view"])
        units[s] = set(zip(a["room"].tolist(), a["view"].tolist()))
        w = split_sampling_weights(out, s, 0.25)
        assert w.shape == a["label"].shape and w.sum() == pytest.approx(1.0)
        for c in range(4):
            mine = a["label"] == c
            assert w[mine].sum() == pytest.approx(0.25)
            assert w[mine & (a["source"] == 1)].sum() == pytest.approx(0.25 * 0.25)
    for i, x in enumerate(SPLITS):
        for y in SPLITS[i + 1:]:
            assert not units[x] & units[y], (x, y)


def test_sampling_weights_by_hand():
    from nbv.learn.mix import sampling_weights

    source = np.array([0, 0, 1, 0, 1, 1, 0])
    label = np.array([0, 0, 0, 1, 1, 1, 2])
    w = sampling_weights(source, label, 0.4)
    third = 1 / 3  # three classes present
    np.testing.assert_allclose(w, [0.3 * third, 0.3 * third, 0.4 * third,   # class 0
                                   0.6 * third, 0.2 * third, 0.2 * third,   # class 1
                                   third])                                  # class 2: no on-policy
    np.testing.assert_allclose(sampling_weights(source, label, 0.0)[[2, 4, 5]], 0.0)
    np.testing.assert_allclose(sampling_weights(source, label, 1.0)[[0, 1, 3]], 0.0)


def test_mixed_dataset_puts_no_view_in_two_splits(mixed):
    """The (room, view) split unit holds across both sources: an on-policy state at a
    view lands in that view's split, whatever its history."""
    _, _, out, manifest = mixed
    units = {}
    for s in SPLITS:
        a, _ = _split_arrays(out, manifest, s, ["room", "view", "source"])
        units[s] = set(zip(a["room"].tolist(), a["view"].tolist()))
        assert set(a["source"].tolist()) == {0, 1}
    for i, x in enumerate(SPLITS):
        for y in SPLITS[i + 1:]:
            assert not units[x] & units[y], (x, y)
    assert {k: v for k, v in manifest["shared"].items() if k.startswith("views")} == {
        "views_train_val": 0, "views_train_test": 0, "views_val_test": 0}


def test_mixed_shards_check_and_load(mixed):
    from nbv.learn.inputs import ShardDataset
    from nbv.learn.onpolicyfile import unpack_views
    from nbv.learn.shards import check_shard

    _, onpolicy, out, manifest = mixed
    for s in SPLITS:
        for shard in manifest["shards"][s]:
            assert check_shard(out / shard) == [], shard
    a, metas = _split_arrays(out, manifest, "train")
    n_views = metas[0]["n_views"]
    nb = np.flatnonzero(a["source"] == 0)[0]  # a neighbourhood sample: its view + history
    hist = a["history"][nb]
    assert unpack_views(a["visited"][nb], n_views).tolist() == sorted(
        [int(a["view"][nb]), *hist[hist >= 0].tolist()])
    op = np.flatnonzero(a["source"] == 1)
    assert (a["level"][op] == -1).all() and (a["history"][op] == -1).all()
    ds = ShardDataset(out / "train", "CNN5D", 5.5)
    assert ds.gains.shape == (len(ds), 4) and len(ds) == manifest["counts"]["train"]["total"]
    # a damaged on-policy provenance is found
    from nbv.learn.shards import read_shard, value_problems

    arrays, attrs = read_shard(out / manifest["shards"]["train"][0])
    arrays["n_visited"] = arrays["n_visited"] + 1
    assert any(p.startswith("n_visited:") for p in value_problems(arrays, attrs))


def test_mixed_share_zero_is_the_dataset_without_onpolicy_samples(tmp_path, mixed, built_view):
    samples, _, out0, m0 = _mixed(mixed[0].parent, 0.0, "mix0")
    _, out, manifest = built_view
    assert manifest["counts"] == m0["counts"]
    for s in SPLITS:
        plain, _ = _split_arrays(out, manifest, s)
        mix, _ = _split_arrays(out0, m0, s)
        assert set(mix) == set(SCHEMA) | {"source", "visited", "n_visited", "policy", "start",
                                          "step"}
        for k in SCHEMA:
            np.testing.assert_array_equal(plain[k], mix[k], err_msg=f"{s}/{k}")


def test_mixed_dataset_split_by_room_keeps_rooms_disjoint(tmp_path):
    """Under ``split_by: room`` each room, with its on-policy states, lands in one split:
    the other splits take none of its samples (the larger configuration's case)."""
    _, _, out, manifest = _mixed(tmp_path, 0.5, "mixroom", split_by="room")
    seen = {}
    for s in SPLITS:
        a, metas = _split_arrays(out, manifest, s, ["room", "source"])
        names = set(np.asarray(metas[0]["rooms"])[a["room"]])
        assert names == set(manifest["rooms"][s].split(",")) and len(names) == 1
        assert set(a["source"].tolist()) == {0, 1}
        for n in names:
            assert n not in seen, f"{n} in {seen.get(n)} and {s}"
            seen[n] = s


def test_mixed_refuses_held_out_rooms_and_sample_split(tmp_path, mixed):
    import json

    from nbv.learn.mix import build_mixed_dataset, gather_onpolicy

    samples, onpolicy, _, _ = mixed
    rounds = json.loads((onpolicy / "rounds.json").read_text())
    rounds["rounds"][0]["files"]["room_x"] = rounds["rounds"][0]["files"]["room_a"]
    bad = tmp_path / "bad"
    shutil.copytree(onpolicy, bad)
    (bad / "rounds.json").write_text(json.dumps(rounds))
    with pytest.raises(ConfigError, match="onpolicy.rooms: 'room_x'"):
        gather_onpolicy(bad, ROOMS, 12, exclude_rooms=("room_x",))
    with pytest.raises(ConfigError, match="onpolicy.rooms: 'room_x'.*not a training room"):
        gather_onpolicy(bad, ROOMS, 12)
    cfg = params_section("dataset", train_rooms=list(ROOMS), split_by="sample")
    with pytest.raises(ConfigError, match="dataset.split_by: 'sample'"):
        build_mixed_dataset(samples, onpolicy, tmp_path / "x", cfg, 0.5, 2020, 5.5)


def test_mixed_refuses_onpolicy_samples_of_other_design_settings(tmp_path, mixed):
    """An on-policy file labelled with another look-ahead than the samples' is refused
    naming the file and the parameter (the files record it as samples files do)."""
    import h5py

    from nbv.learn.mix import build_mixed_dataset, gather_onpolicy

    samples, onpolicy, _, _ = mixed
    bad = tmp_path / "bad"
    shutil.copytree(onpolicy, bad)
    path = bad / "r1" / "room_a" / "onpolicy.h5"
    with h5py.File(path, "a") as f:
        f.attrs["lookahead"] = 3
    cfg = params_section("dataset", train_rooms=list(ROOMS), split_by="view")
    with pytest.raises(DatasetError, match=r"room_a/onpolicy.h5: made with other design "
                                           r"settings \(samples.lookahead: 3 in the file, 2"):
        build_mixed_dataset(samples, bad, tmp_path / "x", cfg, 0.5, 2020, 5.5)
    assert not (tmp_path / "x").exists()
    gather_onpolicy(bad, ROOMS, 12)  # no expectation: not checked
    with pytest.raises(DatasetError, match="samples.lookahead"):
        gather_onpolicy(bad, ROOMS, 12, expect=design.of({}))


def test_mixed_rounds_aggregate_without_repeating_a_state(tmp_path, mixed):
    """Two rounds that reached the same states (the same synthetic draw): the second
    round's files add its policies but no sample; each state enters once."""
    from nbv.learn.mix import gather_onpolicy

    from .fixtures_samples import write_onpolicy_tree

    samples = mixed[0]
    arrays = {r: read_samples(samples / r / SAMPLES_FILE)[0] for r in ROOMS}
    write_onpolicy_tree(tmp_path / "one", arrays, ("r1",))
    write_onpolicy_tree(tmp_path / "same", arrays, ("r1", "r2"), seeds=(0, 0))
    write_onpolicy_tree(tmp_path / "new", arrays, ("r1", "r2"))
    one, same, new = (gather_onpolicy(tmp_path / n, ROOMS, 12) for n in ("one", "same", "new"))
    assert same.rounds == ("r1", "r2") and len(same.policies) == 4
    assert len(same) == len(one) and same.duplicates_dropped == len(one)
    assert len(new) > len(one)  # another draw: new states
    keys = set(zip(new.room.tolist(), new.arrays["view"].tolist(),
                   map(bytes, new.arrays["visited"])))
    assert len(keys) == len(new)
    assert set(new.arrays["policy"][new.file >= len(ROOMS)].tolist()) <= {2, 3}  # r2's


def test_docs_cover_the_onpolicy_arrays_and_attribute(mixed):
    import h5py

    from nbv.learn.shards import ATTRS, ONPOLICY_ATTRS, ONPOLICY_FIELDS

    from .test_shards import DOC, _doc_rows

    _, _, out, manifest = mixed
    rows = _doc_rows()
    with h5py.File(out / manifest["shards"]["train"][0]) as f:
        keys, attrs = set(f), set(f.attrs)
    assert keys == set(SCHEMA) | set(ONPOLICY_FIELDS)
    assert attrs == set(ATTRS) | set(ONPOLICY_ATTRS)
    from nbv.learn.shards import VALUE_FIELDS

    for k, fld in {**ONPOLICY_FIELDS, **VALUE_FIELDS}.items():
        assert k in rows, f"{k} not documented in {DOC}"
        shape, dtype, unit = rows[k][:3]
        want = "(N, ceil(n_views / 8))" if fld.shape == (-1,) else \
            f"({', '.join(['N', *map(str, fld.shape)])})".replace(",)", ")")
        assert shape.replace(",)", ")") == want, (k, shape)
        assert dtype == np.dtype(fld.dtype).name and unit == fld.unit, (k, dtype, unit)
    assert "policies" in rows and "nbv-onpolicy/1" in DOC.read_text()
