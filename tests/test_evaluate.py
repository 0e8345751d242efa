"""Test-split metrics against hand-computed examples; the report; the evaluate stage."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from nbv.common.names import DIRECTIONS
from nbv.learn.checkpoint import CheckpointError
from nbv.learn.evaluate import (
    PAPER_TABLE1,
    UnseenSamples,
    accuracy,
    classification_metrics,
    confusion_matrix,
    confusion_png,
    evaluate_model,
    f1_per_class,
    markdown_table,
    precision_per_class,
    recall_per_class,
)
from nbv.learn.train import train_model

from .test_train import config, fake_params, patch_stage, quadrant_data

torch.set_num_threads(1)

# true:      up up down down left right right right
# predicted: up down down down right right right up
Y_TRUE = [0, 0, 1, 1, 2, 3, 3, 3]
Y_PRED = [0, 1, 1, 1, 3, 3, 3, 0]


def test_confusion_matrix_by_hand():
    cm = confusion_matrix(Y_TRUE, Y_PRED)
    assert cm.tolist() == [[1, 1, 0, 0],
                           [0, 2, 0, 0],
                           [0, 0, 0, 1],
                           [1, 0, 0, 2]]
    assert cm.dtype == np.int64


def test_metrics_by_hand():
    cm = confusion_matrix(Y_TRUE, Y_PRED)
    np.testing.assert_allclose(recall_per_class(cm), [1 / 2, 1, 0, 2 / 3])
    # "left" is never predicted: precision 0 (zero_division = 0)
    np.testing.assert_allclose(precision_per_class(cm), [1 / 2, 2 / 3, 0, 2 / 3])
    # F1 = 2PR/(P+R): up 0.5, down 2(2/3)(1)/(5/3) = 0.8, left 0, right 2/3
    np.testing.assert_allclose(f1_per_class(cm), [0.5, 0.8, 0, 2 / 3])
    assert accuracy(cm) == 5 / 8
    m = classification_metrics(cm)
    assert m["accuracy"] == pytest.approx(0.625)
    assert m["recall_up"] == 0.5 and m["recall_down"] == 1.0 and m["recall_left"] == 0.0
    assert m["recall_right"] == pytest.approx(2 / 3)
    assert m["precision"] == pytest.approx((0.5 + 2 / 3 + 0 + 2 / 3) / 4)
    assert m["recall"] == pytest.approx((0.5 + 1 + 0 + 2 / 3) / 4)
    assert m["f1"] == pytest.approx((0.5 + 0.8 + 0 + 2 / 3) / 4)


def test_perfect_and_balanced_cases():
    y = np.repeat(np.arange(4), 5)
    m = classification_metrics(confusion_matrix(y, y))
    assert all(m[k] == 1.0 for k in ("accuracy", "precision", "recall", "f1"))
    # on a balanced split the accuracy is the average recall
    rng = np.random.default_rng(0)
    cm = confusion_matrix(y, rng.integers(0, 4, len(y)))
    m = classification_metrics(cm)
    assert m["accuracy"] == pytest.approx(m["recall"])


def test_bad_labels_raise():
    with pytest.raises(ValueError, match="y_pred: classes must be 0..3"):
        confusion_matrix([0, 1], [0, 4])


def test_paper_table_values():
    assert list(PAPER_TABLE1)[:6] == ["CNNDepth", "CNNUtility", "CNN4D", "CNN2DScaled", "CNN2D",
                                      "CNN5D"]
    assert PAPER_TABLE1["CNN5D"] == (0.617, 0.871, 0.511, 0.576, 0.677, 0.644, 0.642)
    assert PAPER_TABLE1["CNNDepth"][4:] == (0.446, 0.445, 0.445)
    for row in PAPER_TABLE1.values():  # the paper's average recall is the mean of its recalls
        assert np.mean(row[:4]) == pytest.approx(row[5], abs=0.0011)


def test_markdown_table_has_ours_beside_the_papers():
    ours = {"CNN2D": {**classification_metrics(confusion_matrix(Y_TRUE, Y_PRED)), "n_test": 8},
            "MLP2D": {"skipped": True,
                      "reason": "MLP2D: skipped: no ResNet-101 weights; how to get them"}}
    text = markdown_table(ours)
    lines = text.splitlines()
    assert lines[0].startswith("| model | source | recall up | down | left | right |")
    for m in PAPER_TABLE1:
        assert any(line.startswith(f"| {m} | paper |") for line in lines), m
    assert "| CNN2D | paper | 0.707 | 0.861 | 0.536 | 0.449 | 0.666 | 0.638 | 0.632 |" in text
    ours_row = next(line for line in lines if line.startswith("| CNN2D | ours |"))
    assert "| 0.500 | 1.000 | 0.000 | 0.667 |" in ours_row and ours_row.endswith("| 0.625 | 8 |")
    assert lines.index(ours_row) + 1 == lines.index(
        next(line for line in lines if line.startswith("| CNN2D | paper |")))
    assert "| MLP2D | ours | skipped: no ResNet-101 weights |" in text
    assert not any(line.startswith("| CNN5D | ours") for line in lines)


def test_confusion_png(tmp_path):
    path = confusion_png(confusion_matrix(Y_TRUE, Y_PRED), tmp_path / "c" / "CNN2D.png", "CNN2D")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_model_and_channel_mismatch(tmp_path):
    data = quadrant_data(24, 2, 0)
    train_model("CNN2D", data, data, config(epochs=1), tmp_path, seed=0, progress=False)
    r = evaluate_model(tmp_path / "model.pt", data, batch_size=10)
    assert r["model"] == "CNN2D" and r["epoch"] == 1 and r["n_test"] == 24
    assert np.array(r["confusion"]).sum() == 24
    assert set(f"recall_{d}" for d in DIRECTIONS) <= set(r)
    r2 = evaluate_model(tmp_path / "model.pt", data, batch_size=10, max_samples=10)
    assert r2["n_test"] == 10
    with pytest.raises(CheckpointError, match="trained on 2 input channels but the data has 5"):
        evaluate_model(tmp_path / "model.pt", quadrant_data(4, 5, 0))


def _stage_params(unseen_rooms=(), train_rooms=(), **train_changes):
    """fake_params plus what the evaluate stage reads of the dataset and unseen rooms."""
    from types import SimpleNamespace

    params = fake_params(**train_changes)
    params.dataset = SimpleNamespace(train_rooms=tuple(train_rooms), cap_per_class=None)
    params.unseen_rooms = tuple(unseen_rooms)
    return params


def _fake_manifest(folder, split_by="view"):
    folder.mkdir(parents=True, exist_ok=True)
    shared = {f"{w}_{a}_{b}": 0 for w in ("views", "rooms")
              for a, b in (("train", "val"), ("train", "test"), ("val", "test"))}
    (folder / "manifest.json").write_text(json.dumps(
        {"split_by": split_by, "split_unit": "(room, view)", "shared": shared}))
    return folder


def test_evaluate_stage(tmp_path, monkeypatch):
    import stages.evaluate as evaluate_stage
    import stages.train as train_stage

    params = _stage_params(epochs=1, models=["CNNDepth", "CNN2D", "MLP2D"])
    for stage in (train_stage, evaluate_stage):
        patch_stage(monkeypatch, stage, params)
    models = tmp_path / "models"
    for m in params.train.models:
        train_stage.main(["--model", m, "--dataset", "unused", "--out", str(models / m)])
    out = tmp_path / "eval" / "classification"
    dataset = _fake_manifest(tmp_path / "dataset")
    argv = ["--models-dir", str(models), "--dataset", str(dataset), "--samples", "unused",
            "--out", str(out)]
    evaluate_stage.main(argv)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"protocol", "test"}  # no unseen rooms: no "unseen" key
    assert metrics["protocol"]["split_by"] == "view"
    assert set(metrics["test"]) == {"CNNDepth", "CNN2D", "MLP2D"}
    assert metrics["test"]["MLP2D"] == {"skipped": True}
    assert metrics["test"]["CNN2D"]["n_test"] == 24 and 0 <= metrics["test"]["CNN2D"]["f1"] <= 1
    assert sorted(p.name for p in (out / "confusion").iterdir()) == ["CNN2D.png", "CNNDepth.png"]
    table = (out / "table.md").read_text()
    assert "| CNN2D | ours |" in table and "| CNN5D | paper |" in table
    assert "| MLP2D | ours | skipped" in table
    assert "`dataset.split_by: view`" in table and "unseen-room avg F1" not in table
    # a dataset without a manifest is refused, naming the file
    with pytest.raises(SystemExit, match="manifest.json: no readable dataset manifest"):
        evaluate_stage.main([*argv[:3], str(tmp_path / "nodataset"), *argv[4:]])
    # a checkpoint of another model in a model's folder is refused
    (models / "CNN2D" / "model.pt").write_bytes((models / "CNNDepth" / "model.pt").read_bytes())
    with pytest.raises(SystemExit, match="holds CNNDepth, expected CNN2D"):
        evaluate_stage.main(argv)


def test_unseen_samples_give_the_inputs_the_shards_would(tmp_path):
    """A room read by UnseenSamples gives, sample for sample, the same model inputs as
    the same samples written to shards by the dataset stage and read by ShardDataset."""
    from nbv.learn.inputs import ShardDataset

    from .fixtures_samples import build_small_dataset

    rooms = ("room_a", "room_b")
    samples, dataset, manifest = build_small_dataset(tmp_path, rooms, extra_rooms=())
    unseen = UnseenSamples(samples, rooms, dataset_rooms=(), seed=3)
    counts = unseen.class_counts()
    assert len(set(counts.tolist())) == 1 and counts[0] > 0  # balanced
    key = {(unseen.rooms[r], int(v) - 12 * r): i  # 12 views per synthetic room
           for i, (r, v) in enumerate(zip(unseen.room, unseen.view))}
    matched = 0
    for model in ("CNNDepth", "CNN2DScaled", "CNN5D"):
        shards = ShardDataset(dataset / "test", model, 5.5)
        rooms_of = np.asarray(shards.rooms)[shards.provenance["room"]]
        view = shards.provenance["view"]
        for i in range(len(shards)):
            # the depth channels depend on the view only: compare them view by view
            j = key.get((rooms_of[i], int(view[i])))
            if j is None:
                continue
            a = shards.inputs([i])[0]
            b = unseen.inputs(model, [j], 5.5)[0]
            np.testing.assert_array_equal(a[:1], b[:1], err_msg=f"{model} depth channel")
            matched += 1
    assert matched > 20
    # the utility input, sample for sample (matched on view, level and combination)
    from nbv.learn.dataset import held_out_pool

    pool, idx = held_out_pool(samples, rooms, (), seed=3)
    shards = ShardDataset(dataset / "train", "CNN5D", 5.5)
    prov = shards.provenance
    lookup = {(unseen.rooms[pool.room[k]], int(pool.arrays["view"][k]),
               int(pool.arrays["level"][k] * 10), int(pool.arrays["combination"][k])): n
              for n, k in enumerate(idx)}
    hits = 0
    for i in range(len(shards)):
        n = lookup.get((shards.rooms[prov["room"][i]], int(prov["view"][i]),
                        int(prov["level"][i] * 10), int(prov["combination"][i])))
        if n is not None:
            np.testing.assert_array_equal(shards.inputs([i])[0],
                                          unseen.inputs("CNN5D", [n], 5.5)[0])
            assert shards.labels[i] == unseen.labels[n]
            hits += 1
    assert hits > 20


def test_stages_on_real_shards(tmp_path, monkeypatch):
    """train and evaluate read the dataset stage's shards (nbv.learn.inputs.ShardDataset);
    evaluate also scores the held-out room's samples."""
    import stages.evaluate as evaluate_stage
    import stages.train as train_stage

    from .fixtures_samples import build_small_dataset

    samples, dataset, _ = build_small_dataset(tmp_path)
    params = _stage_params(unseen_rooms=["room_x"], train_rooms=["room_a", "room_b", "room_c"],
                           epochs=1, models=["CNN5D"], max_train_samples=64)
    for stage in (train_stage, evaluate_stage):
        monkeypatch.setattr(stage, "load_params", lambda path: params)
    train_stage.main(["--model", "CNN5D", "--dataset", str(dataset),
                      "--out", str(tmp_path / "models" / "CNN5D")])
    out = tmp_path / "eval"
    evaluate_stage.main(["--models-dir", str(tmp_path / "models"), "--dataset", str(dataset),
                         "--samples", str(samples), "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    test = metrics["test"]["CNN5D"]
    assert test["n_test"] == sum(sum(row) for row in test["confusion"])
    unseen = metrics["unseen"]
    assert unseen["rooms"] == "room_x"
    u = unseen["models"]["CNN5D"]
    assert u["n_test"] == unseen["n_samples"] == sum(sum(row) for row in u["confusion"])
    assert len({sum(row) for row in u["confusion"]}) == 1  # balanced: equal true counts
    protocol = metrics["protocol"]  # the real dataset's manifest: split by view, no leak
    assert protocol["split_by"] == "view" and protocol["split_unit"] == "(room, view)"
    assert [protocol[f"views_{a}_{b}"] for a, b in (("train", "val"), ("train", "test"),
                                                     ("val", "test"))] == [0, 0, 0]
    table = (out / "table.md").read_text()
    assert "unseen-room avg F1" in table and f"| {u['f1']:.3f} |" in table
    assert (out / "confusion" / "CNN5D_unseen.png").is_file()
    trained = json.loads((tmp_path / "models" / "CNN5D" / "metrics.json").read_text())
    assert trained["n_train"] == 64
    # evaluate.unseen_per_class caps the unseen set per class, still balanced
    assert unseen["n_samples"] > 4 * 3
    params.evaluate = dataclasses.replace(params.evaluate, unseen_per_class=3)
    evaluate_stage.main(["--models-dir", str(tmp_path / "models"), "--dataset", str(dataset),
                         "--samples", str(samples), "--out", str(out)])
    capped = json.loads((out / "metrics.json").read_text())["unseen"]
    assert capped["n_samples"] == 12
    assert [sum(row) for row in capped["models"]["CNN5D"]["confusion"]] == [3, 3, 3, 3]
    # a training room among the unseen rooms stops the stage, naming the key
    params.unseen_rooms = ("room_x", "room_a")
    with pytest.raises(SystemExit, match="evaluate.unseen_rooms: 'room_a' is a training room"):
        evaluate_stage.main(["--models-dir", str(tmp_path / "models"), "--dataset",
                             str(dataset), "--samples", str(samples), "--out", str(out)])
