"""Training the models of the paper's ablation (docs/method.md section 9). Library; no DVC.

``train_model`` trains one model with SGD (the paper: learning rate 1e-3, momentum
0.9) on any data object of the :class:`Data` protocol and writes, into ``out_dir``:

================  ============================================================
file              content
================  ============================================================
``model.pt``      the best epoch by validation accuracy (ties: the earlier
                  epoch), a self-describing checkpoint (``nbv.learn.checkpoint``)
``history.csv``   one row per epoch: ``HISTORY_COLUMNS`` (``dvc plots``)
``metrics.json``  best epoch, its losses and accuracies, sizes, seed
                  (``dvc metrics``)
================  ============================================================

Targets (``train.target``): ``hard`` is the paper's cross-entropy against the
OracleDepth2 label; ``soft`` is the cross-entropy against ``soft_targets`` of the
sample's four gains, which keeps how much better the best direction is than the
others; ``value`` is the same distribution of the sample's four move values
(``nbv.explore.values``: the coverage an expert rollout gains over
``train.value_horizon`` moves after each move) where the sample has them (the
on-policy states of rounds made with the horizon) and the label elsewhere (a model
whose data has no values, the paper-recipe ones, trains exactly as with ``hard``).
Either way the best epoch is the one of best validation *accuracy* (argmax
against the label); the losses in ``history.csv`` are the trained objective's. A
hard-target checkpoint records the ``train`` section without ``target`` and
``soft_temperature``, so it is the same file, byte for byte, as before the option
existed; a soft-target one records both (and ``metrics.json`` says so).

No file holds a time: on the CPU the files are a function of the data, the
parameters and the seed (the same bytes in every run). ``train_model`` returns the
timings (``TIMING_KEYS``) with the metrics, for the caller to print.

The checkpoint format is ``nbv.learn.checkpoint``'s.

Randomness: one integer seed per model (``nbv.learn.predict.model_seed``). Weight initialisation and
dropout draw from torch's generator seeded with it inside ``torch.random.fork_rng``
(the caller's generator state is restored afterwards); the training subset and the
per-epoch shuffles from ``np.random.default_rng([seed, ...])``. On the CPU, the same
seed, data and thread count give identical weights.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from nbv.common import design
from nbv.common.config import Train as TrainConfig
from nbv.common.io import atomic_path, write_json
from nbv.common.names import MLP_MODELS, MODEL_INPUTS
from nbv.learn import checkpoint
from nbv.learn.checkpoint import CHECKPOINT_FILE, save_checkpoint
from nbv.learn.inputs import ArrayData, Data, n_channels, subset
from nbv.learn.nets import make_model
from nbv.learn.predict import batches, resolve_device

HISTORY_FILE = "history.csv"
METRICS_FILE = "metrics.json"
HISTORY_COLUMNS = ("epoch", "train_loss", "train_acc", "val_loss", "val_acc")
TIMING_KEYS = ("seconds", "train_samples_per_s")  # returned by train_model, never written


SOFT_KEYS = ("target", "soft_temperature")  # recorded in a checkpoint only for soft targets
RECIPE_DEFAULTS = {"seed": 0, "lr_schedule": "constant", "patience": None, "select": "val_acc",
                   "optimizer": "sgd", "value_horizon": 0}
"""The recipe keys a checkpoint records only where they differ from these (the versions
before they existed trained this way, and their checkpoints stay byte for byte)."""


# --------------------------------------------------------------------------- #
# Targets
# --------------------------------------------------------------------------- #
def soft_targets(gains: np.ndarray, temperature: float) -> np.ndarray:
    """(N, 4) float32 soft targets of (N, 4) OracleDepth2 gains (-1 = no move).

    p_m = exp(g_m / (T * g_max)) / sum over existing directions k of exp(g_k / (T * g_max)),
    with g_max the sample's best gain and T = ``temperature``; p_m = 0 where no move
    exists. Dividing by the best gain makes the target independent of the room's scale
    (a 10-voxel and a 10,000-voxel view with the same ratios get the same target); as
    T -> 0 it becomes the label (ties share it), as T grows it becomes uniform over the
    existing moves. A sample whose gains are all 0 (the dataset drops them) gets the
    uniform distribution over its moves.
    """
    g = np.asarray(gains, dtype=np.float64)
    assert g.ndim == 2 and g.shape[1] == 4, g.shape
    exists = g >= 0
    if not exists.any(axis=1).all():
        i = int(np.flatnonzero(~exists.any(axis=1))[0])
        raise ValueError(f"sample {i}: no direction has a move (gains {g[i].tolist()})")
    best = np.where(exists, g, 0.0).max(axis=1, keepdims=True)
    z = np.where(exists, g / (float(temperature) * np.where(best > 0, best, 1.0)), -np.inf)
    p = np.exp(z - z.max(axis=1, keepdims=True))
    return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)


def target_loss(logits: torch.Tensor, labels: torch.Tensor,
                soft: torch.Tensor | None = None) -> torch.Tensor:
    """Mean cross-entropy of ``logits`` (B, 4) against the labels (B,), or against the
    soft targets (B, 4) when given: -sum_m p_m log softmax(logits)_m."""
    return F.cross_entropy(logits, labels if soft is None else soft)


def _soft_of(data: Data, cfg: TrainConfig, split: str,
             values: np.ndarray | None = None) -> np.ndarray | None:
    """The soft targets of every sample of ``data`` (None for hard targets): of the gains
    (``soft``), or of the values where a sample has them and the label's one-hot elsewhere
    (``value``: a finite row of ``values``; None when no sample has values, so a model
    trained without any is the hard-target model; module docstring)."""
    if cfg.target == "hard":
        return None
    if cfg.target == "value":
        valued = (np.zeros(len(data), bool) if values is None
                  else np.isfinite(values).all(axis=1))
        if not valued.any():  # no sample has values: the hard labels, as the paper
            return None
        soft = np.eye(4, dtype=np.float32)[np.asarray(data.labels, dtype=np.int64)]
        soft[valued] = soft_targets(values[valued], cfg.soft_temperature)
        return soft
    gains = getattr(data, "gains", None)
    if gains is None:
        raise ValueError(f"train.target: {cfg.target} needs the samples' gains; the {split} "
                         "data has none")
    return soft_targets(gains, cfg.soft_temperature)


def value_share(values: np.ndarray | None) -> float:
    """The share of samples whose ``values`` row is finite (``train.target: value``)."""
    if values is None or not len(values):
        return 0.0
    return float(np.isfinite(values).all(axis=1).mean())


def train_record(cfg: TrainConfig) -> dict:
    """The ``train`` section as a checkpoint records it (module docstring: without the
    soft-target keys when the target is hard)."""
    record = dataclasses.asdict(cfg)
    if cfg.target == "hard":
        for k in SOFT_KEYS:
            record.pop(k)
    if cfg.target != "value":
        record.pop("value_horizon")
    for k, default in RECIPE_DEFAULTS.items():
        if record.get(k, default) == default:
            record.pop(k, None)
    return record


def make_optimizer(net: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """``train.optimizer``: SGD with ``lr`` and ``momentum`` (the paper) or Adam with
    ``lr`` and torch's default betas (0.9, 0.999)."""
    if cfg.optimizer == "adam":
        return torch.optim.Adam(net.parameters(), lr=cfg.lr)
    return torch.optim.SGD(net.parameters(), lr=cfg.lr, momentum=cfg.momentum)


def cosine_lr(lr: float, step: int, total: int) -> float:
    """Learning rate at SGD step ``step`` (0-based) of ``total`` under the cosine
    schedule: lr at the first step, decaying to 0 after the last."""
    return lr * 0.5 * (1.0 + math.cos(math.pi * step / max(total, 1)))


def is_better(row: dict, best: dict | None, select: str) -> bool:
    """Whether epoch ``row`` beats ``best`` by ``train.select`` (ties keep the earlier)."""
    if best is None:
        return True
    if select == "val_loss":
        return row["val_loss"] < best["val_loss"]
    return row["val_acc"] > best["val_acc"]


# --------------------------------------------------------------------------- #
# Training
# --------------------------------------------------------------------------- #
def run_epoch(net: nn.Module, data: Data, order: np.ndarray, batch_size: int,
              device: torch.device, optimizer: torch.optim.Optimizer | None = None,
              progress: bool = False, desc: str = "",
              targets: np.ndarray | None = None, lr_at=None) -> tuple[float, float]:
    """One pass over ``data[order]`` in batches: training when ``optimizer`` is given
    (a trailing batch of one sample is dropped: batch norm needs two), else evaluation.
    ``targets`` (len(data), 4): soft targets, indexed like ``data`` (None: the labels).
    ``lr_at(b)``: the learning rate of this epoch's batch b (None: the optimizer's).
    Returns (mean cross-entropy loss, accuracy against the labels)."""
    train = optimizer is not None
    net.train(train)
    total, correct, n = 0.0, 0, 0
    with torch.enable_grad() if train else torch.inference_mode():
        for b, (x, y) in enumerate(batches(data, order, batch_size, device, progress, desc)):
            if train and len(y) < 2:
                continue
            logits = net(x)
            soft = None if targets is None else torch.from_numpy(
                targets[order[b * batch_size:(b + 1) * batch_size]]).to(device)
            loss = target_loss(logits, y, soft)
            if train:
                if lr_at is not None:
                    for group in optimizer.param_groups:
                        group["lr"] = lr_at(b)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            total += float(loss.detach()) * len(y)
            correct += int((logits.argmax(1) == y).sum())
            n += len(y)
    if n == 0:
        raise ValueError(f"{desc or 'epoch'}: no samples to run")
    return total / n, correct / n


def _features(extractor: nn.Module, data: Data, indices: np.ndarray, batch_size: int,
              device: torch.device, progress: bool, desc: str) -> ArrayData:
    """The frozen extractor's features of ``data[indices]`` as in-memory data."""
    extractor.eval()
    feats, labels = [], []
    with torch.inference_mode():
        for x, y in batches(data, indices, batch_size, device, progress, desc):
            feats.append(extractor(x).float().cpu().numpy())
            labels.append(y.cpu().numpy())
    return ArrayData(np.concatenate(feats), np.concatenate(labels))


def write_history(path: Path, rows: list[dict]) -> None:
    """``history.csv`` (HISTORY_COLUMNS), written atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=HISTORY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: f"{r[k]:.6f}" if isinstance(r[k], float) else r[k]
                    for k in HISTORY_COLUMNS})
    with atomic_path(path) as tmp:
        tmp.write_text(buf.getvalue())


def copy_metrics(model_dir: str | Path, dest: str | Path) -> None:
    """Copy a trained (or skipped) model's ``metrics.json`` and ``history.csv`` into the
    folder ``dest``, atomically: the small files git tracks (``cache: false``) so that
    ``dvc metrics diff`` and ``dvc exp show`` compare them."""
    for name in (METRICS_FILE, HISTORY_FILE):
        with atomic_path(Path(dest) / name) as tmp:
            tmp.write_bytes((Path(model_dir) / name).read_bytes())


def train_model(model_name: str, train_data: Data, val_data: Data, cfg: TrainConfig,
                out_dir: str | Path, seed: int, progress: bool = True,
                data_settings: dict | None = None,
                weights: tuple[np.ndarray, np.ndarray] | None = None,
                values: tuple[np.ndarray | None, np.ndarray | None] | None = None,
                init: checkpoint.Checkpoint | None = None) -> dict:
    """Train ``model_name`` and write model.pt, history.csv, metrics.json into ``out_dir``.

    Args:
        train_data, val_data: :class:`Data` with the model's input channels.
        cfg: the ``train`` section (epochs, batch size, SGD, device, subsets, MLP weights).
        seed: this model's seed (``model_seed(params.base.seed, model_name)``).
        data_settings: the data's design settings (``nbv.common.design.data_settings``; None =
            the implied ones), recorded in the checkpoint; ``input_size`` sizes a CNN.
        weights: (train, val) sampling probabilities of every sample (an aggregated
            on-policy dataset, ``nbv.learn.mix.sampling_weights``), or None. With them each
            epoch trains on ``max_train_samples`` (all: the split's size) draws with
            replacement by the train weights, from ``default_rng([seed, 3, epoch])``, and
            validation is one such draw of ``max_val_samples`` from ``[seed, 2]``; no
            sample is left out of the pool. A CNN only.
        values: (train, val) (N, 4) move values (``nbv.learn.mix.split_values``; NaN rows:
            none) for ``train.target: value``; None: the data's own ``values`` if any.
        init: a checkpoint of the same model (and input size) whose weights training
            starts from (a warm start, ``onpolicy.warm_start``) instead of the seed's
            initialisation; metrics.json names its file (``warm_start``). A CNN only.
    Returns:
        The content of metrics.json plus the timings ``TIMING_KEYS`` (not written).
    Raises:
        ValueError for an unknown model or data whose channels do not fit the model,
        nbv.learn.resnet.MissingWeights / WeightsError for an MLP model without usable weights.
    """
    if model_name not in MODEL_INPUTS:
        raise ValueError(f"unknown model {model_name!r}; known: {', '.join(MODEL_INPUTS)}")
    want = n_channels(model_name)
    for split, data in (("train", train_data), ("val", val_data)):
        if data.n_channels != want:
            raise ValueError(f"{model_name} takes {want} input channels but the {split} data "
                             f"has {data.n_channels}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = resolve_device(cfg.device)
    batch_size = cfg.batch_size_for(model_name)
    if weights is None:
        train_idx = subset(len(train_data), cfg.max_train_samples,
                           np.random.default_rng([seed, 1]))
        val_idx = subset(len(val_data), cfg.max_val_samples, np.random.default_rng([seed, 2]))
    else:
        if model_name in MLP_MODELS:
            raise ValueError(f"{model_name}: weighted sampling (onpolicy.aggregate: all) is "
                             "for the CNN models")
        for split, data, w in (("train", train_data, weights[0]), ("val", val_data, weights[1])):
            if len(w) != len(data):
                raise ValueError(f"{split}: {len(w)} sampling weights for {len(data)} samples")
        train_idx = np.arange(len(train_data))
        val_idx = np.sort(draws(weights[1], cfg.max_val_samples, np.random.default_rng([seed, 2])))
    values = values or (getattr(train_data, "values", None), getattr(val_data, "values", None))
    train_soft = _soft_of(train_data, cfg, "train", values[0])
    val_soft = _soft_of(val_data, cfg, "val", values[1])
    if not (cfg.target == "value" and value_share(values[0])):
        cfg = dataclasses.replace(cfg, value_horizon=0)  # no value reached it: not recorded
    shuffle = np.random.default_rng([seed, 3])
    cuda = [device.index or 0] if device.type == "cuda" else []
    t_start = time.perf_counter()
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        size = (data_settings or design.IMPLIED)["input_size"]
        model = make_model(model_name, cfg.mlp_weights_path, cfg.mlp_input_size,
                           size).to(device)
        if init is not None:
            if init.model != model_name or model_name in MLP_MODELS:
                raise ValueError(f"{init.path}: a warm start of {model_name} needs a "
                                 f"checkpoint of the same CNN, not of {init.model}")
            try:
                model.load_state_dict(init.state_dict, strict=True)
            except RuntimeError as exc:
                raise ValueError(f"{init.path}: its weights do not fit {model_name} "
                                 f"(input size {size}): {exc}") from None
        if model_name in MLP_MODELS:  # frozen extractor: compute its features once
            train_data = _features(model.features, train_data, train_idx, batch_size, device,
                                   progress, f"{model_name} features (train)")
            val_data = _features(model.features, val_data, val_idx, batch_size, device,
                                 progress, f"{model_name} features (val)")
            if train_soft is not None:
                train_soft, val_soft = train_soft[train_idx], val_soft[val_idx]
            train_idx, val_idx = np.arange(len(train_data)), np.arange(len(val_data))
            net = model.head
        else:
            net = model.to(memory_format=torch.channels_last)
        optimizer = make_optimizer(net, cfg)
        history: list[dict] = []
        best: dict | None = None
        t_train = 0.0
        n_epoch = len(train_idx) if weights is None else (cfg.max_train_samples or len(train_idx))
        per_epoch = -(-n_epoch // batch_size)  # batches an epoch (the cosine's T)
        since_best_loss, best_loss = 0, math.inf
        for epoch in range(1, cfg.epochs + 1):
            t0 = time.perf_counter()
            tag = f"{model_name} {epoch}/{cfg.epochs}"
            lr_at = None
            if cfg.lr_schedule == "cosine":
                def lr_at(b: int, e: int = epoch) -> float:
                    return cosine_lr(cfg.lr, (e - 1) * per_epoch + b, cfg.epochs * per_epoch)
            order = (shuffle.permutation(train_idx) if weights is None else
                     draws(weights[0], cfg.max_train_samples, np.random.default_rng([seed, 3, epoch])))
            tr_loss, tr_acc = run_epoch(net, train_data, order,
                                        batch_size, device, optimizer, progress, f"{tag} train",
                                        train_soft, lr_at)
            t_train += time.perf_counter() - t0
            va_loss, va_acc = run_epoch(net, val_data, val_idx, batch_size, device, None,
                                        progress, f"{tag} val", val_soft)
            row = {"epoch": epoch, "train_loss": tr_loss, "train_acc": tr_acc,
                   "val_loss": va_loss, "val_acc": va_acc}
            history.append(row)
            write_history(out_dir / HISTORY_FILE, history)
            improved = is_better(row, best, cfg.select)
            if improved:
                best = row
                save_checkpoint(out_dir / CHECKPOINT_FILE, model_name, model, net,
                                train_record(cfg), seed, epoch, row, n_epoch,
                                len(val_idx), data_settings)
            if progress:
                print(f"{tag}: train loss {tr_loss:.4f} acc {tr_acc:.3f} | val loss "
                      f"{va_loss:.4f} acc {va_acc:.3f}{'  (best)' if improved else ''}", flush=True)
            if va_loss < best_loss:
                best_loss, since_best_loss = va_loss, 0
            else:
                since_best_loss += 1
            if cfg.patience is not None and since_best_loss >= cfg.patience:
                if progress:
                    print(f"{model_name}: validation loss {cfg.patience} epochs without "
                          f"improving: stopped after epoch {epoch}", flush=True)
                break
    assert best is not None
    metrics = {
        "model": model_name, "best_epoch": best["epoch"], "val_acc": best["val_acc"],
        "val_loss": best["val_loss"], "train_acc": best["train_acc"],
        "train_loss": best["train_loss"], "epochs": cfg.epochs,
        "n_train": n_epoch,
        "n_val": len(val_idx), "batch_size": batch_size, "seed": seed, "device": str(device),
    }
    if cfg.target != "hard":
        metrics.update(target=cfg.target, soft_temperature=cfg.soft_temperature)
    if cfg.target == "value":  # how much of the data the values reached
        metrics["value_share_train"] = round(value_share(values[0]), 6)
    metrics.update({("train_seed" if k == "seed" else k): getattr(cfg, k)  # "seed": the model's
                    for k, d in RECIPE_DEFAULTS.items() if getattr(cfg, k) != d})
    if cfg.patience is not None:
        metrics["epochs_run"] = len(history)
    if init is not None:
        metrics["warm_start"] = Path(init.path).as_posix()
    if weights is not None:
        metrics.update(sampling="weighted", n_train_pool=len(train_data),
                       n_val_pool=len(val_data))
    write_json(out_dir / METRICS_FILE, metrics)
    return {**metrics, "seconds": time.perf_counter() - t_start,
            "train_samples_per_s": metrics["n_train"] * len(history) / max(t_train, 1e-9)}


def draws(weights: np.ndarray, n: int | None, rng: np.random.Generator) -> np.ndarray:
    """int64 indices of ``n`` draws with replacement by ``weights`` (probabilities summing
    to 1; n None = as many draws as samples)."""
    w = np.asarray(weights, dtype=np.float64)
    k = len(w) if n is None else int(n)
    return rng.choice(len(w), size=k, replace=True, p=w).astype(np.int64)


def write_skipped(out_dir: str | Path, model_name: str, reason: str) -> None:
    """Outputs of a model that is not trained (an MLP model without weights):
    skipped.json, metrics.json saying so, and a history.csv with the header only."""
    out_dir = Path(out_dir)
    record = checkpoint.write_skipped(out_dir, model_name, reason)
    write_json(out_dir / METRICS_FILE, record)
    write_history(out_dir / HISTORY_FILE, [])


