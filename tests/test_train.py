"""Training: it learns, it is reproducible, it keeps the best epoch, checkpoints check."""

import csv
import json
import math
import types

import numpy as np
import pytest
import torch

import nbv.learn.train as train_mod
from nbv.common.config import ConfigError, from_dict
from nbv.common.config import Train as TrainConfig
from nbv.learn.checkpoint import (
    CHECKPOINT_SCHEMA,
    CheckpointError,
    build_model,
    check_channels,
    load_checkpoint,
)
from nbv.learn.inputs import ArrayData, find_shards
from nbv.learn.predict import model_seed, predict, resolve_device
from nbv.learn.resnet import resnet101
from nbv.learn.train import SOFT_KEYS, soft_targets, target_loss, train_model

from .conftest import params_section

torch.set_num_threads(1)

TRAIN = dict(models=["CNNDepth", "CNN2D", "MLP2D"], epochs=3, batch_size=16,
             batch_size_per_model={}, lr=1e-3, momentum=0.9, device="cpu", num_threads=1,
             max_train_samples=None, max_val_samples=None, mlp_weights_path=None,
             mlp_input_size=64, partition="triangles", target="hard", soft_temperature=0.25,
             seed=0, lr_schedule="constant", patience=None, select="val_acc",
             optimizer="sgd")


def config(**changes) -> TrainConfig:
    return from_dict(TrainConfig, {**TRAIN, **changes}, "train")


def quadrant_data(n: int, channels: int, seed: int) -> ArrayData:
    """Label = the quadrant (0..3) of channel 0 that is brighter; other channels noise."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 0.5, size=(n, channels, 64, 64)).astype(np.float32)
    y = rng.integers(0, 4, n)
    for i, q in enumerate(y):
        r, c = divmod(int(q), 2)
        x[i, 0, 32 * r:32 * (r + 1), 32 * c:32 * (c + 1)] += 0.5
    return ArrayData(x, y)


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    out = tmp_path_factory.mktemp("CNNDepth")
    train, val = quadrant_data(160, 1, 0), quadrant_data(64, 1, 1)
    metrics = train_model("CNNDepth", train, val, config(), out, seed=7, progress=False)
    return out, metrics, val


def test_network_learns_a_separable_task(learned):
    """Paper's SGD (lr 1e-3, momentum 0.9), 160 samples, 3 epochs -> > 0.9 accuracy."""
    out, metrics, val = learned
    assert metrics["val_acc"] > 0.9
    ckpt = load_checkpoint(out / "model.pt")
    model = build_model(ckpt)
    pred, true = predict(model, val, np.arange(len(val)), 32)
    assert (pred == true).mean() == pytest.approx(ckpt.metrics["val_acc"])


def test_outputs_history_and_best_epoch(learned):
    out, metrics, _ = learned
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert [r["epoch"] for r in rows] == ["1", "2", "3"]
    assert list(rows[0]) == list(train_mod.HISTORY_COLUMNS)
    val_acc = [float(r["val_acc"]) for r in rows]
    best = int(np.argmax(val_acc)) + 1  # first maximum
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["best_epoch"] == metrics["best_epoch"] == best
    ckpt = load_checkpoint(out / "model.pt")
    assert ckpt.epoch == best and ckpt.model == "CNNDepth" and ckpt.in_channels == 1
    assert ckpt.metrics["val_acc"] == pytest.approx(val_acc[best - 1], abs=1e-6)
    assert ckpt.train_config["lr"] == 1e-3 and ckpt.train_config["momentum"] == 0.9
    assert ckpt.seed == 7 and ckpt.net_config.conv_channels == (32, 64, 128)
    assert metrics["n_train"] == 160 and metrics["n_val"] == 64
    assert not list(out.glob("*.part"))  # atomic writes leave nothing behind


def test_best_epoch_is_kept_not_the_last(tmp_path, monkeypatch):
    """Validation accuracy 0.3, 0.6, 0.5: the checkpoint is epoch 2's."""
    real = train_mod.run_epoch
    scripted = iter([0.3, 0.6, 0.5])

    def fake(net, data, order, batch_size, device, optimizer=None, progress=False, desc="",
             targets=None, lr_at=None):
        if optimizer is not None:
            return real(net, data, order, batch_size, device, optimizer, progress, desc, targets,
                        lr_at)
        return 1.0, next(scripted)

    monkeypatch.setattr(train_mod, "run_epoch", fake)
    data = quadrant_data(32, 1, 2)
    m = train_model("CNNDepth", data, data, config(), tmp_path, seed=1, progress=False)
    assert m["best_epoch"] == 2 and m["val_acc"] == 0.6
    assert load_checkpoint(tmp_path / "model.pt").epoch == 2


def _scripted_validation(monkeypatch, val_rows):
    """run_epoch with real training and scripted (loss, accuracy) validation results;
    returns the list of each training epoch's learning rates, batch by batch."""
    real, scripted, lrs = train_mod.run_epoch, iter(val_rows), []

    def fake(net, data, order, batch_size, device, optimizer=None, progress=False, desc="",
             targets=None, lr_at=None):
        if optimizer is None:
            return next(scripted)
        out = real(net, data, order, batch_size, device, optimizer, progress, desc, targets,
                   lr_at)
        n = -(-len(order) // batch_size)
        lrs.append([optimizer.param_groups[0]["lr"] if lr_at is None else lr_at(b)
                    for b in range(n)])
        return out

    monkeypatch.setattr(train_mod, "run_epoch", fake)
    return lrs


def test_select_by_validation_loss_and_early_stopping(tmp_path, monkeypatch):
    """Validation (loss, acc): (1.0, .3) (0.8, .6) (0.7, .5) (0.9, .7) (0.75, .8) ...:
    by accuracy the kept epoch is 5 of 5; by loss it is 3; with patience 2 the run stops
    after epoch 5 (epochs 4 and 5 do not beat 0.7)."""
    rows = [(1.0, .3), (0.8, .6), (0.7, .5), (0.9, .7), (0.75, .8), (0.6, .9)]
    data = quadrant_data(32, 1, 2)
    _scripted_validation(monkeypatch, rows)
    m = train_model("CNNDepth", data, data, config(epochs=5), tmp_path / "acc", seed=1,
                    progress=False)
    assert m["best_epoch"] == 5 and "select" not in m and "epochs_run" not in m
    _scripted_validation(monkeypatch, rows)
    m = train_model("CNNDepth", data, data, config(epochs=5, select="val_loss"),
                    tmp_path / "loss", seed=1, progress=False)
    assert m["best_epoch"] == 3 and m["val_loss"] == 0.7 and m["select"] == "val_loss"
    assert load_checkpoint(tmp_path / "loss" / "model.pt").train_config["select"] == "val_loss"
    _scripted_validation(monkeypatch, rows)
    m = train_model("CNNDepth", data, data, config(epochs=6, patience=2, select="val_loss"),
                    tmp_path / "stop", seed=1, progress=False)
    assert m["epochs_run"] == 5 and m["best_epoch"] == 3 and m["patience"] == 2
    assert len(list(csv.DictReader((tmp_path / "stop" / "history.csv").open()))) == 5


def test_cosine_schedule_decays_to_zero(tmp_path, monkeypatch):
    """32 samples at batch 16 x 3 epochs = 6 steps: lr * (1 + cos(pi t / 6)) / 2."""
    data = quadrant_data(32, 1, 2)
    lrs = _scripted_validation(monkeypatch, [(1.0, 0.5)] * 3)
    train_model("CNNDepth", data, data, config(lr_schedule="cosine"), tmp_path, seed=1,
                progress=False)
    flat = [lr for epoch in lrs for lr in epoch]
    expected = [1e-3 * (1 + math.cos(math.pi * t / 6)) / 2 for t in range(6)]
    assert flat == pytest.approx(expected) and flat[0] == 1e-3
    lrs = _scripted_validation(monkeypatch, [(1.0, 0.5)] * 3)
    train_model("CNNDepth", data, data, config(), tmp_path / "c", seed=1, progress=False)
    assert {lr for epoch in lrs for lr in epoch} == {1e-3}


def test_default_recipe_keys_leave_the_checkpoint_as_before(learned):
    """At their defaults train.seed, lr_schedule, patience, select and optimizer are not
    recorded: checkpoints and metrics.json are the files of the versions before they
    existed."""
    ckpt = load_checkpoint(learned[0] / "model.pt")
    keys = {"seed", "lr_schedule", "patience", "select", "optimizer"}
    assert not keys & set(ckpt.train_config)
    metrics = json.loads((learned[0] / "metrics.json").read_text())
    assert not {"train_seed", "lr_schedule", "patience", "select", "optimizer",
                "epochs_run"} & set(metrics)


def test_adam_optimizer_is_used_and_recorded(tmp_path, monkeypatch):
    """train.optimizer: adam steps with torch's Adam at ``lr`` (momentum unused), gives
    other weights than SGD from the same seed, and the checkpoint and metrics.json say
    so."""
    import nbv.learn.train as nt
    made = []
    real_adam = torch.optim.Adam

    def spy(params, lr):
        made.append(lr)
        return real_adam(params, lr=lr)

    monkeypatch.setattr(nt.torch.optim, "Adam", spy)
    data = quadrant_data(32, 1, 2)
    train_model("CNNDepth", data, data, config(optimizer="adam", epochs=1), tmp_path / "a",
                seed=1, progress=False)
    train_model("CNNDepth", data, data, config(epochs=1), tmp_path / "s", seed=1,
                progress=False)
    assert made == [1e-3]
    adam, sgd = (load_checkpoint(tmp_path / k / "model.pt") for k in ("a", "s"))
    assert adam.train_config["optimizer"] == "adam" and "optimizer" not in sgd.train_config
    assert any(not torch.equal(a, b) for a, b in zip(adam.state_dict.values(),
                                                       sgd.state_dict.values()))
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["optimizer"] == "adam"


def test_warm_start_begins_at_the_checkpoint(learned, tmp_path):
    """``init``: training starts from the checkpoint's weights, not the seed's fresh ones:
    at a learning rate too small to move them, the weights stay the checkpoint's (and
    the task stays learned) where a fresh start stays at chance; metrics.json names the
    file. A checkpoint of another model is refused, naming the file."""
    out, _, val = learned
    init = load_checkpoint(out / "model.pt")
    train = quadrant_data(64, 1, 5)
    cfg = config(epochs=1, lr=1e-12)
    warm = train_model("CNNDepth", train, val, cfg, tmp_path / "warm", seed=3, progress=False,
                       init=init)
    cold = train_model("CNNDepth", train, val, cfg, tmp_path / "cold", seed=3, progress=False)
    w = _state(tmp_path / "warm")
    for k, v in init.state_dict.items():
        if v.dtype.is_floating_point and "running" not in k:  # batch norm's statistics move
            torch.testing.assert_close(w[k], v, rtol=0, atol=1e-6)
    assert warm["val_acc"] > 0.9 > 0.5 > cold["val_acc"]
    assert warm["warm_start"] == (out / "model.pt").as_posix() and "warm_start" not in cold
    with pytest.raises(ValueError, match="model.pt: a warm start of CNN2D needs"):
        train_model("CNN2D", quadrant_data(8, 2, 0), quadrant_data(8, 2, 1), cfg,
                    tmp_path / "x", seed=0, progress=False, init=init)


def _state(out):
    return load_checkpoint(out / "model.pt").state_dict


def test_training_is_deterministic(tmp_path):
    data, val = quadrant_data(48, 2, 3), quadrant_data(16, 2, 4)
    cfg = config(epochs=1, max_train_samples=40)
    outs = [tmp_path / n for n in ("a", "b", "c")]
    for out, seed in zip(outs, (5, 5, 6)):
        train_model("CNN2D", data, val, cfg, out, seed=seed, progress=False)
    a, b, c = map(_state, outs)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_scoped_seeding_leaves_the_global_generator_alone(tmp_path):
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    data = quadrant_data(8, 1, 5)
    train_model("CNNDepth", data, data, config(epochs=1), tmp_path, seed=1, progress=False)
    assert torch.equal(torch.rand(3), expected)


def test_model_seed_is_per_model_and_stable():
    assert model_seed(2020, "CNN2D") == model_seed(2020, "CNN2D")
    assert len({model_seed(2020, m) for m in ("CNN2D", "CNN5D", "CNNDepth")}) == 3
    assert model_seed(2020, "CNN2D") != model_seed(2021, "CNN2D")
    # train.seed: replicate 0 is the seed of the versions before it existed
    assert model_seed(2020, "CNN2D", 0) == model_seed(2020, "CNN2D") == 1019190435
    replicates = {model_seed(2020, "CNN2D", k) for k in range(4)}
    assert len(replicates) == 4


def test_mlp_trains_head_on_frozen_features(tmp_path):
    torch.manual_seed(0)
    weights = tmp_path / "resnet101-random.pth"
    torch.save(resnet101().state_dict(), weights)
    data, val = quadrant_data(12, 2, 6), quadrant_data(6, 2, 7)
    cfg = config(epochs=1, batch_size=6, mlp_weights_path=str(weights))
    m = train_model("MLP2D", data, val, cfg, tmp_path / "MLP2D", seed=3, progress=False)
    assert m["best_epoch"] == 1
    ckpt = load_checkpoint(tmp_path / "MLP2D" / "model.pt")
    assert all(k.startswith("net.") for k in ckpt.state_dict)  # the head only
    assert ckpt.net_config.in_channels == 2 and len(ckpt.net_config.weights_sha256) == 64
    model = build_model(ckpt, weights)
    pred, true = predict(model, val, np.arange(len(val)), 4)
    assert (pred == true).mean() == pytest.approx(ckpt.metrics["val_acc"])


# --------------------------------------------------------------------------- #
# Soft targets (train.target: soft)
# --------------------------------------------------------------------------- #
def test_soft_target_and_its_loss_on_a_hand_computed_case():
    """Gains up 10, down 0, left 5, right: no move; temperature 0.5: the exponents are
    g / (0.5 * 10) = 2, 0, 1 and -inf, so p = (e^2, 1, e, 0) / (e^2 + 1 + e). With logits
    (1, 0, 0, 0), log softmax = (1 - L, -L, -L, -L), L = log(e + 3), so the
    cross-entropy is -(p_up (1 - L) - (p_down + p_left) L) = L - p_up = 1.078427."""
    e = math.e
    z = e ** 2 + 1 + e
    p = soft_targets(np.array([[10, 0, 5, -1]]), 0.5)
    assert p.dtype == np.float32
    np.testing.assert_allclose(p[0], [e ** 2 / z, 1 / z, e / z, 0.0], rtol=1e-6)
    loss = target_loss(torch.tensor([[1.0, 0, 0, 0]]), torch.tensor([0]), torch.from_numpy(p))
    assert float(loss) == pytest.approx(math.log(e + 3) - e ** 2 / z, rel=1e-6)
    assert float(loss) == pytest.approx(1.078427, abs=1e-6)
    # the hard target of the same sample: -log softmax(logits)_up = L - 1
    hard = target_loss(torch.tensor([[1.0, 0, 0, 0]]), torch.tensor([0]))
    assert float(hard) == pytest.approx(math.log(e + 3) - 1, rel=1e-6)


def test_soft_target_limits_and_scale():
    g = np.array([[100, 50, 0, -1], [10, 5, 0, -1], [7, 7, 0, 3], [0, 0, -1, 0]])
    cold, hot = soft_targets(g, 1e-3), soft_targets(g, 1e3)
    np.testing.assert_allclose(cold[0], [1, 0, 0, 0], atol=1e-6)      # -> the label
    np.testing.assert_allclose(cold[2], [0.5, 0.5, 0, 0], atol=1e-6)  # ties share it
    np.testing.assert_allclose(hot[0], [1 / 3, 1 / 3, 1 / 3, 0], atol=1e-3)  # -> uniform
    np.testing.assert_allclose(soft_targets(g, 0.25)[0], soft_targets(g, 0.25)[1])  # scale-free
    np.testing.assert_allclose(soft_targets(g, 0.25)[3], [1 / 3, 1 / 3, 0, 1 / 3])  # all zero
    np.testing.assert_allclose(soft_targets(g, 0.25).sum(axis=1), 1, rtol=1e-6)
    with pytest.raises(ValueError, match="sample 0: no direction has a move"):
        soft_targets(np.array([[-1, -1, -1, -1]]), 0.25)


def _with_gains(data: ArrayData, seed: int) -> ArrayData:
    """The quadrant task with gains whose best direction is the label."""
    rng = np.random.default_rng(seed)
    gains = rng.integers(0, 50, size=(len(data), 4))
    gains[np.arange(len(data)), data.labels] = 100
    return ArrayData(data.inputs, data.labels, gains)


def test_soft_targets_train_and_are_recorded(tmp_path, learned):
    train, val = _with_gains(quadrant_data(160, 1, 0), 0), _with_gains(quadrant_data(64, 1, 1), 1)
    m = train_model("CNNDepth", train, val, config(target="soft"), tmp_path, seed=7,
                    progress=False)
    assert m["val_acc"] > 0.9
    assert m["target"] == "soft" and m["soft_temperature"] == 0.25
    ckpt = load_checkpoint(tmp_path / "model.pt")
    assert ckpt.train_config["target"] == "soft"
    rows = list(csv.DictReader((tmp_path / "history.csv").open()))
    hard_rows = list(csv.DictReader((learned[0] / "history.csv").open()))
    assert rows[0]["train_loss"] != hard_rows[0]["train_loss"]  # another objective
    # a hard-target checkpoint records the train section as before the option existed
    hard = load_checkpoint(learned[0] / "model.pt")
    assert not set(SOFT_KEYS) & set(hard.train_config)
    assert "target" not in json.loads((learned[0] / "metrics.json").read_text())
    with pytest.raises(ValueError, match="train.target: soft needs the samples' gains"):
        data = quadrant_data(8, 1, 0)
        train_model("CNNDepth", data, data, config(target="soft"), tmp_path / "x", seed=0,
                    progress=False)


# --------------------------------------------------------------------------- #
# Bad input
# --------------------------------------------------------------------------- #
def test_checkpoint_errors(learned, tmp_path):
    out, _, _ = learned
    raw = torch.load(out / "model.pt", weights_only=True)

    def saved(name, obj):
        torch.save(obj, tmp_path / name)
        return tmp_path / name

    with pytest.raises(CheckpointError, match="nowhere.pt: checkpoint not found"):
        load_checkpoint(tmp_path / "nowhere.pt")
    (tmp_path / "corrupt.pt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match="corrupt.pt: not a readable checkpoint"):
        load_checkpoint(tmp_path / "corrupt.pt")
    with pytest.raises(CheckpointError, match="other.pt: checkpoint schema 'nbv-checkpoint/0'"):
        load_checkpoint(saved("other.pt", {**raw, "schema": "nbv-checkpoint/0"}))
    with pytest.raises(CheckpointError, match="plain.pt: not an nbv checkpoint"):
        load_checkpoint(saved("plain.pt", raw["state_dict"]))
    with pytest.raises(CheckpointError, match="unknown model 'CNN9D'"):
        load_checkpoint(saved("unknown.pt", {**raw, "model": "CNN9D"}))
    with pytest.raises(CheckpointError, match="does not fit model CNN2D"):
        load_checkpoint(saved("mixed.pt", {**raw, "model": "CNN2D"}))
    bad_cfg = {**raw, "net_config": {**raw["net_config"], "colour": "red"}}
    with pytest.raises(CheckpointError, match="net_config.colour: unknown key"):
        load_checkpoint(saved("badcfg.pt", bad_cfg))
    assert raw["schema"] == CHECKPOINT_SCHEMA


def test_channel_mismatch_names_both_numbers(learned):
    out, _, _ = learned
    ckpt = load_checkpoint(out / "model.pt")
    check_channels(ckpt, 1)
    with pytest.raises(CheckpointError, match="trained on 1 input channels but the data has 5"):
        check_channels(ckpt, 5)
    with pytest.raises(ValueError, match="CNN2D takes 2 input channels but the train data has 1"):
        data = quadrant_data(8, 1, 0)
        train_model("CNN2D", data, data, config(), out / "x", seed=0, progress=False)


def test_unknown_model_and_bad_labels(tmp_path):
    data = quadrant_data(8, 1, 0)
    with pytest.raises(ValueError, match="unknown model 'CNN9D'"):
        train_model("CNN9D", data, data, config(), tmp_path, seed=0, progress=False)
    bad = ArrayData(data.inputs, np.full(8, 4))
    with pytest.raises(ValueError, match="labels must be 0..3"):
        train_model("CNNDepth", bad, bad, config(epochs=1), tmp_path, seed=0, progress=False)


@pytest.mark.parametrize("changes, key", [
    ({"models": ["CNN2D", "CNN3D"]}, "train.models: unknown model 'CNN3D'"),
    ({"models": []}, "train.models: list at least one"),
    ({"models": ["CNN2D", "CNN2D"]}, "train.models: a model is listed twice"),
    ({"batch_size_per_model": {"CNNX": 128}}, "train.batch_size_per_model.CNNX: unknown model"),
    ({"epochs": 0}, "train.epochs: must be >= 1"),
    ({"momentum": 1.0}, "train.momentum: must be in [0, 1)"),
    ({"lr": 0}, "train.lr: must be > 0"),
    ({"device": "tpu"}, "train.device: expected one of"),
    ({"max_train_samples": 1}, "train.max_train_samples"),
    ({"mlp_input_size": 16}, "train.mlp_input_size"),
    ({"target": "fuzzy"}, "train.target: expected one of"),
    ({"soft_temperature": 0.0}, "train.soft_temperature: must be > 0"),
    ({"seed": -1}, "train.seed: must be >= 0"),
    ({"patience": 0}, "train.patience: must be null or >= 1"),
    ({"lr_schedule": "step"}, "train.lr_schedule: expected one of"),
    ({"optimizer": "rmsprop"}, "train.optimizer: expected one of"),
    ({"select": "f1"}, "train.select: expected one of"),
    ({"colour": "red"}, "train.colour: unknown key"),
])
def test_bad_train_config_names_the_key(changes, key):
    with pytest.raises(ConfigError) as info:
        config(**changes)
    assert key in str(info.value)


def test_batch_size_override_and_device():
    cfg = config(batch_size_per_model={"CNNDepth": 128})
    assert cfg.batch_size_for("CNNDepth") == 128 and cfg.batch_size_for("CNN2D") == 16
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="train.device: 'cuda' but torch sees no CUDA"):
            resolve_device("cuda")


def test_find_shards(tmp_path):
    with pytest.raises(FileNotFoundError, match="no \\*.h5 shards of the 'train' split"):
        find_shards(tmp_path, "train")
    (tmp_path / "train").mkdir()
    for name in ("b.h5", "a.h5", "notes.txt"):
        (tmp_path / "train" / name).write_text("")
    assert [p.name for p in find_shards(tmp_path, "train")] == ["a.h5", "b.h5"]


# --------------------------------------------------------------------------- #
# The stage, without DVC (params and shards replaced by in-memory stand-ins)
# --------------------------------------------------------------------------- #
def fake_params(**train_changes):
    from nbv.common.config import Evaluate as EvaluateConfig

    return types.SimpleNamespace(
        base=types.SimpleNamespace(seed=2020, depth_max_m=5.5),
        samples=params_section("samples"),
        train=config(**train_changes),
        evaluate=EvaluateConfig(batch_size=32, device="cpu", num_threads=1,
                                max_test_samples=None, unseen_rooms=None,
                                unseen_per_class=None))


def patch_stage(monkeypatch, module, params, seed=0):
    monkeypatch.setattr(module, "load_params", lambda path: params)
    monkeypatch.setattr(module, "open_split", lambda dataset, split, model, depth_max_m, *_:
                        quadrant_data(24, 1 if model == "CNNDepth" else 2,
                                      seed + ("train", "val", "test").index(split)))


def test_train_stage(tmp_path, monkeypatch, capsys):
    import stages.train as stage

    patch_stage(monkeypatch, stage, fake_params(epochs=1))
    stage.main(["--model", "CNNDepth", "--dataset", "unused", "--out", str(tmp_path / "CNNDepth")])
    assert {p.name for p in (tmp_path / "CNNDepth").iterdir()} == {
        "model.pt", "history.csv", "metrics.json"}
    assert load_checkpoint(tmp_path / "CNNDepth" / "model.pt").seed == model_seed(2020, "CNNDepth")
    patch_stage(monkeypatch, stage, fake_params(epochs=1, seed=2))  # a training replicate
    stage.main(["--model", "CNNDepth", "--dataset", "unused", "--out", str(tmp_path / "r2")])
    assert load_checkpoint(tmp_path / "r2" / "model.pt").seed == model_seed(2020, "CNNDepth", 2)
    patch_stage(monkeypatch, stage, fake_params(epochs=1))
    stage.main(["--model", "MLP2D", "--dataset", "unused", "--out", str(tmp_path / "MLP2D")])
    assert "MLP2D: skipped" in capsys.readouterr().out
    skipped = json.loads((tmp_path / "MLP2D" / "skipped.json").read_text())
    assert skipped["skipped"] is True and "train.mlp_weights_path" in skipped["reason"]
    assert not (tmp_path / "MLP2D" / "model.pt").exists()
    with pytest.raises(SystemExit, match="'CNN5D' is not in train.models"):
        stage.main(["--model", "CNN5D", "--dataset", "unused", "--out", str(tmp_path / "x")])
    patch_stage(monkeypatch, stage, fake_params(mlp_weights_path=str(tmp_path / "none.pth")))
    with pytest.raises(SystemExit, match="none.pth: ResNet-101 weights file not found"):
        stage.main(["--model", "MLP2D", "--dataset", "unused", "--out", str(tmp_path / "y")])


def test_the_same_checkpoint_is_the_same_bytes_in_another_folder(tmp_path):
    """torch.save names its archive's folder after the file it writes; through the
    atomic temporary file that name would be random."""
    from nbv.learn.checkpoint import save_checkpoint
    from nbv.learn.nets import make_model

    torch.manual_seed(0)
    net = make_model("CNNDepth")
    paths = [tmp_path / d / "model.pt" for d in ("a", "b")]
    for p in paths:
        save_checkpoint(p, "CNNDepth", net, net, config(), 0, 1, {"val_acc": 0.5}, 10, 5)
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_train_seed_gives_another_replicate(tmp_path):
    """train.seed k > 0: another model seed (other weights), recorded in the checkpoint's
    train section and as metrics.json's train_seed."""
    data, val = quadrant_data(48, 2, 3), quadrant_data(16, 2, 4)
    outs = {}
    for k in (0, 1):
        cfg = config(epochs=1, max_train_samples=40, seed=k)
        outs[k] = tmp_path / str(k)
        m = train_model("CNN2D", data, val, cfg, outs[k], seed=model_seed(2020, "CNN2D", k),
                        progress=False)
        assert m.get("train_seed") == (k or None)
    a, b = _state(outs[0]), _state(outs[1])
    assert not all(torch.equal(a[key], b[key]) for key in a)
    assert load_checkpoint(outs[1] / "model.pt").train_config["seed"] == 1


def test_weighted_sampling_draws_by_the_weights(tmp_path, monkeypatch):
    """onpolicy.aggregate: all: an epoch is max_train_samples draws by the weights, from
    the whole pool (none left out), the same draws in every run; samples of weight 0
    are never trained on."""
    import nbv.learn.train as train_mod

    data, val = quadrant_data(48, 1, 3), quadrant_data(16, 1, 4)
    w_train = np.where(np.arange(48) % 3 == 0, 0.0, 1.0)
    w_train /= w_train.sum()
    w_val = np.full(16, 1 / 16)
    seen = []
    real = train_mod.run_epoch

    def spy(net, d, order, *args, **kwargs):
        if d is data:
            seen.append(np.asarray(order).copy())
        return real(net, d, order, *args, **kwargs)

    monkeypatch.setattr(train_mod, "run_epoch", spy)
    cfg = config(epochs=2, max_train_samples=30)
    m = train_model("CNNDepth", data, val, cfg, tmp_path / "a", seed=5, progress=False,
                    weights=(w_train, w_val))
    assert (m["n_train"], m["n_train_pool"], m["sampling"]) == (30, 48, "weighted")
    assert [len(o) for o in seen] == [30, 30]
    assert not any((o % 3 == 0).any() for o in seen)  # weight 0: never drawn
    assert not np.array_equal(seen[0], seen[1])  # each epoch its own draws
    train_model("CNNDepth", data, val, cfg, tmp_path / "b", seed=5, progress=False,
                weights=(w_train, w_val))
    np.testing.assert_array_equal(np.concatenate(seen[:2]), np.concatenate(seen[2:]))
    a, b = _state(tmp_path / "a"), _state(tmp_path / "b")
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="train: 47 sampling weights for 48 samples"):
        train_model("CNNDepth", data, val, cfg, tmp_path / "c", seed=5, progress=False,
                    weights=(w_train[:47], w_val))


def test_value_target_without_values_is_the_hard_target(tmp_path):
    """train.target: value on data without values (the paper-recipe models): the hard
    labels' training, weight for weight, and no horizon recorded."""
    data, val = quadrant_data(48, 1, 3), quadrant_data(16, 1, 4)
    hard = train_model("CNNDepth", data, val, config(epochs=1), tmp_path / "h", seed=5,
                       progress=False)
    value = train_model("CNNDepth", data, val, config(epochs=1, target="value",
                                                      value_horizon=7),
                        tmp_path / "v", seed=5, progress=False)
    a, b = _state(tmp_path / "h"), _state(tmp_path / "v")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert "value_horizon" not in value and value["value_share_train"] == 0.0
    assert "value_horizon" not in load_checkpoint(tmp_path / "v" / "model.pt").train_config
    assert hard["val_acc"] == value["val_acc"]
