"""Test-split metrics against hand-computed examples; the report; the evaluate stage."""

import json

import numpy as np
import pytest
import torch

from nbv.checkpoint import CheckpointError
from nbv.evaluate import (
    PAPER_TABLE1,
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
from nbv.names import DIRECTIONS
from nbv.train import train_model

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


def test_evaluate_stage(tmp_path, monkeypatch):
    import stages.evaluate as evaluate_stage
    import stages.train as train_stage

    params = fake_params(epochs=1, models=["CNNDepth", "CNN2D", "MLP2D"])
    for stage in (train_stage, evaluate_stage):
        patch_stage(monkeypatch, stage, params)
    models = tmp_path / "models"
    for m in params.train.models:
        train_stage.main(["--model", m, "--dataset", "unused", "--out", str(models / m)])
    out = tmp_path / "eval" / "classification"
    evaluate_stage.main(["--models-dir", str(models), "--dataset", "unused", "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"CNNDepth", "CNN2D", "MLP2D"}
    assert metrics["MLP2D"] == {"skipped": True}
    assert metrics["CNN2D"]["n_test"] == 24 and 0 <= metrics["CNN2D"]["f1"] <= 1
    assert sorted(p.name for p in (out / "confusion").iterdir()) == ["CNN2D.png", "CNNDepth.png"]
    table = (out / "table.md").read_text()
    assert "| CNN2D | ours |" in table and "| CNN5D | paper |" in table
    assert "| MLP2D | ours | skipped" in table
    # a checkpoint of another model in a model's folder is refused
    (models / "CNN2D" / "model.pt").write_bytes((models / "CNNDepth" / "model.pt").read_bytes())
    with pytest.raises(SystemExit, match="holds CNNDepth, expected CNN2D"):
        evaluate_stage.main(["--models-dir", str(models), "--dataset", "unused", "--out",
                             str(out)])


def test_stages_on_real_shards(tmp_path, monkeypatch):
    """train and evaluate read the dataset stage's shards (nbv.inputs.ShardDataset)."""
    import stages.evaluate as evaluate_stage
    import stages.train as train_stage

    from .fixtures_samples import build_small_dataset

    _, dataset, _ = build_small_dataset(tmp_path)
    params = fake_params(epochs=1, models=["CNN5D"], max_train_samples=64)
    for stage in (train_stage, evaluate_stage):
        monkeypatch.setattr("stages._common.load_params", lambda path: params)
    train_stage.main(["--model", "CNN5D", "--dataset", str(dataset),
                      "--out", str(tmp_path / "models" / "CNN5D")])
    out = tmp_path / "eval"
    evaluate_stage.main(["--models-dir", str(tmp_path / "models"), "--dataset", str(dataset),
                         "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["CNN5D"]["n_test"] == sum(sum(row) for row in metrics["CNN5D"]["confusion"])
    trained = json.loads((tmp_path / "models" / "CNN5D" / "metrics.json").read_text())
    assert trained["n_train"] == 64
