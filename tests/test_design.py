"""The design choices as parameters (nbv.common.design): defaults, geometry, recorded settings,
and the readers that refuse a file made with other settings, naming the parameter."""

import dataclasses

import numpy as np
import pytest
import torch

from nbv.common import design
from nbv.common.config import ConfigError, load_params
from nbv.common.config_data import section_hash
from nbv.history.samplefile import SamplesError, read_samples, write_samples
from nbv.history.utility import (
    DEFAULT_MAP,
    MapGeometry,
    half_masks,
    map_angles_deg,
    partition_masks,
    scaled_depth_box,
    triangle_masks,
)
from nbv.learn.checkpoint import CheckpointError, check_settings, load_checkpoint, save_checkpoint
from nbv.learn.inputs import ShardDataset, build_inputs
from nbv.learn.nets import make_model
from nbv.learn.shards import ShardError, read_attrs, write_shard

from .conftest import params_section, write_params
from .fixtures_samples import DEFAULT_CAMERA, synthetic_room_arrays

ONE_STEP = MapGeometry(82.8, 72.0, 0.9)


def test_the_defaults_are_the_implied_settings(params):
    """At the defaults of params.yaml no file records a setting, so the files are those
    of the versions before the settings were parameters."""
    assert design.settings(params.samples, params.train.partition) == design.IMPLIED
    assert design.recorded(design.settings(params.samples, params.train.partition)) == {}


def test_default_samples_hash_is_the_one_before_the_new_keys(params):
    """The samples files' ``params_hash`` at the defaults: 000dace070a5b696 is what
    ``section_hash(params.samples)`` gave before the design settings were keys of the
    section (computed with that version's code on this params.yaml, whose
    ``samples.jobs`` was 1; the stage hashes ``jobs`` as 1 whatever it is,
    ``stages/samples.py``, tested by test_samples.py's
    test_the_samples_file_does_not_depend_on_the_workers)."""
    samples = dataclasses.replace(params.samples, jobs=1)
    assert section_hash(samples, design.IMPLIED) == "000dace070a5b696"
    one_step = dataclasses.replace(samples, map_fov_deg=(82.8, 72.0))
    assert section_hash(one_step, design.IMPLIED) != "000dace070a5b696"


def test_map_geometry_default_and_one_step():
    assert DEFAULT_MAP.shape == (110, 120) and ONE_STEP.shape == (80, 92)
    az, el = map_angles_deg(DEFAULT_MAP)
    assert az[0, 0] == pytest.approx(-53.55) and el[0, 0] == pytest.approx(49.05)
    assert az[-1, -1] == pytest.approx(53.55) and el[-1, -1] == pytest.approx(-49.05)
    # the one-step map's rays are the two-step map's central 80 x 92 (15 rows and 14
    # columns in from the edges)
    az1, el1 = map_angles_deg(ONE_STEP)
    np.testing.assert_allclose(az1, az[15:95, 14:106], atol=1e-9)
    np.testing.assert_allclose(el1, el[15:95, 14:106], atol=1e-9)
    assert MapGeometry(108.0, 99.0, 1.8).shape == (55, 60)
    with pytest.raises(ValueError, match="multiple of the step"):
        MapGeometry(100.0, 99.0, 0.9)


def test_scaled_depth_box_follows_the_map():
    assert scaled_depth_box(DEFAULT_CAMERA, 64, DEFAULT_MAP) == (15, 46, 14, 51)
    r0, r1, c0, c1 = scaled_depth_box(DEFAULT_CAMERA, 64, ONE_STEP)
    assert c0 < 14 and c1 > 51 and r0 < 15 and r1 > 46  # the frustum fills more of a narrower map
    assert scaled_depth_box(DEFAULT_CAMERA, 32, DEFAULT_MAP) == (7, 23, 7, 26)


@pytest.mark.parametrize("mutate, key", [
    (lambda r: r["samples"].update(map_fov_deg=[100.0, 99.0]), "samples.map_fov_deg[0]"),
    (lambda r: r["samples"].update(map_fov_deg=[108.0, 190.0]), "samples.map_fov_deg[1]"),
    (lambda r: r["samples"].update(map_fov_deg=[108.0]), "samples.map_fov_deg: expected 2"),
    (lambda r: r["samples"].update(map_step_deg=0), "samples.map_step_deg: must be > 0"),
    (lambda r: r["samples"].update(lookahead=4), "samples.lookahead: must be 1, 2 or 3"),
    (lambda r: r["samples"].update(input_size=4), "samples.input_size: must be >= 8"),
    (lambda r: r["train"].update(partition="squares"), "train.partition: expected one of"),
    (lambda r: r["samples"].pop("lookahead"), "samples.lookahead: missing key"),
])
def test_bad_design_params_name_the_key(tmp_path, mutate, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_params(write_params(tmp_path, mutate))


def test_recorded_settings_round_trip():
    one = {**design.IMPLIED, "map_fov_deg": (82.8, 72.0), "partition": "halves"}
    rec = design.recorded(one)
    assert rec == {"map_fov_deg": [82.8, 72.0], "partition": "halves"}
    assert design.of(rec, design.IMPLIED) == one
    assert design.of({}, design.IMPLIED) == design.IMPLIED
    assert design.differences(design.of(rec, design.IMPLIED), design.IMPLIED) == [
        "samples.map_fov_deg: [82.8, 72.0] in the file, [108.0, 99.0] in the parameters",
        "train.partition: halves in the file, triangles in the parameters"]


def test_partitions_of_the_cnn4d_inputs():
    assert partition_masks("triangles", 64, 64) is triangle_masks(64, 64)
    assert partition_masks("halves", 32, 32) is half_masks(32, 32)
    with pytest.raises(ValueError, match="train.partition"):
        partition_masks("squares", 64, 64)
    u = np.random.default_rng(0).random((3, 32, 32)).astype(np.float32)
    tri = build_inputs("CNN4D", {"utility": u}, 5.5, "triangles")
    half = build_inputs("CNN4D", {"utility": u}, 5.5, "halves")
    assert tri.shape == half.shape == (3, 4, 32, 32)
    np.testing.assert_array_equal(half[:, 0, :16], u[:, :16])   # up = the top half
    np.testing.assert_array_equal(half[:, 0, 16:], 0)
    assert not np.array_equal(tri, half)
    # models without the partitioned channels do not depend on it
    np.testing.assert_array_equal(build_inputs("CNNUtility", {"utility": u}, 5.5, "halves"),
                                  build_inputs("CNNUtility", {"utility": u}, 5.5, "triangles"))


# --------------------------------------------------------------------------- #
# Files record their settings; readers refuse others
# --------------------------------------------------------------------------- #
def _resized(arrays: dict, size: int) -> dict:
    import cv2

    out = dict(arrays)
    for k in ("utility", "depth", "scaled_depth"):
        out[k] = np.stack([cv2.resize(a, (size, size), interpolation=cv2.INTER_AREA)
                           for a in arrays[k]])
    return out


def test_samples_file_records_and_refuses_settings(tmp_path):
    arrays = _resized(synthetic_room_arrays("room_a"), 32)
    attrs = {"room": "room_a", "n_views": 12, "lookahead": 3, "input_size": 32}
    write_samples(tmp_path / "samples.h5", arrays, attrs)
    made = {**design.of({}), "lookahead": 3, "input_size": 32}
    back, got = read_samples(tmp_path / "samples.h5", expect=made)
    assert back["utility"].shape[1:] == (32, 32) and design.of(got) == made
    with pytest.raises(SamplesError, match="samples.lookahead: 3 in the file, 2 in the param"):
        read_samples(tmp_path / "samples.h5", expect=design.of({}))
    # a file that records nothing has the implied settings
    write_samples(tmp_path / "default.h5", synthetic_room_arrays("room_a"),
                  {"room": "room_a", "n_views": 12})
    _, got = read_samples(tmp_path / "default.h5", [], expect=design.of({}))
    assert not set(design.IMPLIED) & set(got)
    with pytest.raises(SamplesError, match="samples.lookahead: 2 in the file, 3 in the param"):
        read_samples(tmp_path / "default.h5", [], expect=made)
    # shapes follow the recorded settings: a 64 x 64 utility input in a 32 file is refused
    with pytest.raises(AssertionError):
        write_samples(tmp_path / "bad.h5", synthetic_room_arrays("room_a"), attrs)


def _shard_arrays(n: int, size: int, map_shape) -> dict:
    rng = np.random.default_rng(0)
    gains = rng.integers(1, 50, (n, 4)).astype(np.int32)
    label = gains.argmax(1).astype(np.int8)
    return {"depth": rng.random((n, size, size), np.float32),
            "scaled_depth": rng.random((n, size, size), np.float32),
            "utility": rng.random((n, size, size), np.float32),
            "utility_map": (rng.random((n, *map_shape)) > 0.5).astype(np.uint8),
            "label": label, "gains": gains,
            "n_tied": (gains == gains.max(1, keepdims=True)).sum(1).astype(np.int8),
            "room": np.zeros(n, np.int16), "view": np.arange(n, dtype=np.int16),
            "level": np.zeros(n, np.float32), "level_index": np.zeros(n, np.int8),
            "combination": np.zeros(n, np.int16), "history": np.full((n, 10), -1, np.int16)}


SHARD_ATTRS = {"split": "train", "shard_index": 0, "n_shards": 1, "rooms": ["room_a"],
               "levels": [0.0], "n_views": 16, "depth_max_m": 5.5, "seed": 1,
               "params_hash": "x", "split_by": "view"}


def test_shard_records_and_refuses_settings(tmp_path):
    made = {**design.of({}), "map_fov_deg": (82.8, 72.0), "input_size": 32}
    path = write_shard(tmp_path / "shard_00000.h5", _shard_arrays(16, 32, (80, 92)),
                       {**SHARD_ATTRS, **design.recorded(made)})
    assert design.of(read_attrs(path)) == made
    ds = ShardDataset(path, "CNN5D", 5.5, made, "halves")
    assert ds.inputs([0, 1]).shape == (2, 5, 32, 32) and ds.settings == made
    with pytest.raises(ShardError, match=r"samples.map_fov_deg: \[82.8, 72.0\] in the file"):
        ShardDataset(path, "CNN5D", 5.5, design.of({}))
    # the writer never records an implied value (default files stay as they were)
    with pytest.raises(AssertionError, match="implied value recorded"):
        write_shard(tmp_path / "other.h5", _shard_arrays(16, 64, (110, 120)),
                    {**SHARD_ATTRS, "lookahead": 2})


def test_checkpoint_records_and_refuses_settings(tmp_path):
    cfg = params_section("train", partition="halves")
    data = {**design.of({}), "input_size": 32}
    for name in ("CNN5D", "CNN2D"):
        torch.manual_seed(0)
        net = make_model(name, input_size=32)
        save_checkpoint(tmp_path / f"{name}.pt", name, net, net, cfg, 1, 1, {"val_acc": 0.5},
                        10, 10, data)
    five, two = load_checkpoint(tmp_path / "CNN5D.pt"), load_checkpoint(tmp_path / "CNN2D.pt")
    assert five.settings == {**data, "partition": "halves"}
    assert two.settings == {**data, "partition": "triangles"}  # CNN2D reads no partition
    assert five.net_config.input_size == 32
    check_settings(five, data, "halves")
    check_settings(two, data, "triangles")
    with pytest.raises(CheckpointError, match="train.partition: halves in the file, triangles"):
        check_settings(five, data, "triangles")
    with pytest.raises(CheckpointError, match="samples.input_size: 32 in the file, 64"):
        check_settings(two, design.of({}), "triangles")
    # at the implied settings the checkpoint has no 'design' entry (the earlier format)
    net = make_model("CNN5D")
    save_checkpoint(tmp_path / "plain.pt", "CNN5D", net, net, params_section("train"), 1, 1,
                    {"val_acc": 0.5}, 10, 10, design.of({}))
    raw = torch.load(tmp_path / "plain.pt", weights_only=True)
    assert "design" not in raw and "partition" not in raw["train_config"]
    assert "design" in torch.load(tmp_path / "CNN5D.pt", weights_only=True)


def test_basegain_and_learned_strategies_follow_the_partition():
    from nbv.explore.strategies import build_strategies

    cfg = params_section("explore")
    for partition, halves in (("triangles", False), ("halves", True)):
        (base, rec, cnn), skipped = build_strategies(
            ["BaseGain", "BaseGainRec", "CNN5D"], cfg, None, networks={"CNN5D": object()},
            partition=partition)
        assert (base.name, base.halves, rec.name, rec.halves) == ("BaseGain", halves,
                                                                  "BaseGainRec", True)
        assert cnn.partition == partition and skipped == {}


# --------------------------------------------------------------------------- #
# The ablation report from dvc exp show --json (nbv.app.ablations)
# --------------------------------------------------------------------------- #
def _exp_data(f1, final, auc, base_auc, **params):
    p = {"samples": {"map_fov_deg": [108.0, 99.0], "map_step_deg": 0.9, "lookahead": 2,
                     "input_size": 64}, "train": {"partition": "triangles"}}
    for key, value in params.items():
        section, name = key.split("__")
        p[section][name] = value
    strategies = {"CNN5D": {"final_mean": final, "final_std": 0.01, "auc_mean": auc},
                  "BaseGain": {"final_mean": 0.5, "final_std": 0.02, "auc_mean": base_auc}}
    return {"params": {"params.yaml": {"data": p}},
            "metrics": {"eval/classification/metrics.json": {"data": {
                "test": {"CNN5D": {"f1": f1}}, "unseen": {"models": {"CNN5D": {"f1": f1 - 0.1}}}}},
                "eval/exploration/metrics.json": {"data": {"strategies": strategies}}}}


def test_ablation_report_from_exp_show(tmp_path):
    from nbv.app.ablations import ABLATIONS, figure, markdown, queue_command, report

    default = _exp_data(0.6, 0.7, 0.5, 0.4)
    default["metrics"]["eval/exploration/metrics.json"]["data"]["strategies"].update(
        BaseGainRec={"final_mean": 0.45, "auc_mean": 0.35})
    show = [{"rev": "workspace", "name": None, "data": default, "experiments": None},
            {"rev": "abc", "name": "main", "data": default, "experiments": [
                {"name": "partition-halves", "revs": [{"rev": "e2", "name": "partition-halves",
                 "data": _exp_data(0.55, 0.65, 0.45, 0.35, train__partition="halves")}]},
                {"name": "fov-one-step", "revs": [{"rev": "e1", "name": "fov-one-step",
                 "data": _exp_data(0.5, 0.6, 0.4, 0.45, samples__map_fov_deg=[82.8, 72.0])}]},
                {"name": "queued", "revs": [{"rev": "e3", "name": "queued", "data": {}}]}]}]
    rep = report(show, "CNN5D", list(ABLATIONS))
    assert [r["name"] for r in rep["rows"]] == ["default", "fov-one-step", "partition-halves"]
    fov = rep["rows"][1]
    assert fov["changed"] == {"samples.map_fov_deg": [82.8, 72.0]}
    assert (fov["test_f1"], fov["unseen_f1"], fov["model_auc"]) == (0.5, 0.4, 0.4)
    text = markdown(rep, {"fov-one-step": 61.0})
    assert "| fov-one-step | `map_fov_deg: [82.8, 72.0]` | 0.500 | 0.400 | 0.600 ± 0.010 |" in text
    assert "| 61 s |" in text and "| BaseGainRec | 0.450 | 0.350 |" in text
    assert ("Two-step field of view better than one-step (CNN5D): AUC 0.500 (default) "
            "against 0.400 (fov-one-step): holds.") in text
    assert "(BaseGain): AUC 0.400 (default) against 0.450 (fov-one-step): does not hold" in text
    assert figure(rep, tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    cmd = queue_command("lookahead-3")
    assert cmd[:6] == ["dvc", "exp", "run", "--queue", "-n", "lookahead-3"]
    sets = cmd[7::2]
    assert set(cmd[6::2]) == {"-S"} and {"train.models=[CNN5D]", "~onpolicy.rounds",
                                         "+onpolicy.rounds={}",
                                         "explore.strategies=[BaseGain,CNN5D]",
                                         "samples.lookahead=3"} == set(sets)
    assert sets.index("~onpolicy.rounds") + 1 == sets.index("+onpolicy.rounds={}")
    with pytest.raises(ValueError, match="no default run"):
        report([{"rev": "workspace", "data": {}}])
