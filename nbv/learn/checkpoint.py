"""Trained models on disk: the checkpoint format and its checks (running a model, its
seed, device and batches: ``nbv.learn.predict``).

Checkpoint (``model.pt``; ``torch.save`` of a dict of plain Python values and tensors,
read with ``weights_only=True``): ``schema`` (``CHECKPOINT_SCHEMA``), ``model``,
``net_config`` (``kind`` "cnn" or "mlp" + the fields of ``nbv.learn.nets.NetConfig`` /
``MLPConfig``), ``train_config`` (the ``train`` section as used, but ``partition``),
``seed``, ``epoch`` (1-based), ``metrics`` (that epoch's history row), ``n_train``,
``n_val``, ``code_version`` and ``state_dict`` (CPU tensors; for an MLP model the
head's only: its frozen ResNet-101 comes from the weights named in ``net_config``);
and ``design`` where it is not empty: the design settings (``nbv.common.design``) of the
data the model was trained on, and ``train.partition`` for the models that read the
partitioned utility channels, each where it differs from its implied value.
``check_settings`` refuses a model whose settings differ from the parameters.

``torch.save`` writes a zip archive whose members carry CRC-32 checksums that
``torch.load`` does not verify; ``load_checkpoint`` checks every member's CRC first,
so a truncated or corrupted file is a CheckpointError naming it, never weights.

A model that training skipped (an MLP model without ImageNet weights) has a
``skipped.json`` instead; ``load_trained`` is the one check of a model folder that
evaluation and exploration share.

Written by ``nbv.learn.train``; read by ``nbv.learn.evaluate`` and ``nbv.explore.strategies``, which
therefore do not depend on the training loop.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from nbv import __version__
from nbv.common import design
from nbv.common.config import ConfigError, from_dict
from nbv.common.config import Train as TrainConfig
from nbv.common.io import atomic_path, write_json
from nbv.common.names import CNN_MODELS, MODEL_INPUTS
from nbv.learn.inputs import n_channels, uses_partition
from nbv.learn.nets import MLPConfig, NetConfig, config_to_dict, model_from_config

CHECKPOINT_SCHEMA = "nbv-checkpoint/1"
CHECKPOINT_FILE = "model.pt"
SKIPPED_FILE = "skipped.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, of another schema or does not fit the data."""


class ModelSkipped(Exception):
    """Training skipped this model (``skipped.json``); ``str()`` says why."""


# --------------------------------------------------------------------------- #
# Writing
# --------------------------------------------------------------------------- #
def _plain(obj: Any) -> Any:
    """JSON-compatible copy (tuples -> lists) of a dataclass or dict."""
    if dataclasses.is_dataclass(obj):
        obj = dataclasses.asdict(obj)
    return json.loads(json.dumps(obj))


def model_settings(model: str, data_settings: dict, partition: str) -> dict:
    """The design settings a model depends on: its data's, and ``partition`` when it
    reads the partitioned utility channels."""
    return {**data_settings, **({"partition": partition} if uses_partition(model) else {})}


def save_checkpoint(path: Path, model_name: str, model: nn.Module, net: nn.Module,
                     cfg: TrainConfig | dict, seed: int, epoch: int, row: dict, n_train: int,
                     n_val: int, data_settings: dict | None = None) -> None:
    """Write ``model.pt``. ``cfg``: the ``train`` section, or the record of it that the
    checkpoint keeps (``nbv.learn.train.train_record``); its ``partition`` is kept as a design
    setting. ``data_settings``: the design settings of the training data (``nbv.common.design``;
    None = the implied ones)."""
    train_config = _plain(cfg)
    partition = train_config.pop("partition")
    settings = design.recorded(model_settings(model_name, dict(data_settings or {}),
                                              partition))
    ckpt = {
        "schema": CHECKPOINT_SCHEMA,
        "model": model_name,
        "net_config": config_to_dict(model.cfg),
        "train_config": train_config,
        "seed": seed,
        "epoch": epoch,
        "metrics": dict(row),
        "n_train": n_train,
        "n_val": n_val,
        "code_version": __version__,
        "state_dict": {k: v.detach().to("cpu", copy=True).contiguous()
                       for k, v in net.state_dict().items()},
    }
    if settings:
        ckpt["design"] = settings
    with atomic_path(path) as tmp:
        # A file object, not the path: torch.save names the archive's folder after the
        # file it writes, and the temporary file's name is random; from a file object
        # it is always "archive", so the same checkpoint gives the same bytes.
        with open(tmp, "wb") as f:
            torch.save(ckpt, f)


def write_skipped(out_dir: str | Path, model_name: str, reason: str) -> dict:
    """``skipped.json`` of a model that training did not train; returns the record."""
    record = {"model": model_name, "skipped": True, "reason": reason}
    write_json(Path(out_dir) / SKIPPED_FILE, record)
    return record


# --------------------------------------------------------------------------- #
# Reading
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Checkpoint:
    """A loaded, checked checkpoint (see the module docstring for the fields)."""

    path: Path
    model: str
    net_config: NetConfig | MLPConfig
    train_config: dict
    seed: int
    epoch: int
    metrics: dict
    state_dict: dict
    settings: dict = dataclasses.field(default_factory=lambda: design.of({}, design.IMPLIED))
    """Its design settings (``nbv.common.design``): recorded ones, else the implied values."""

    @property
    def in_channels(self) -> int:
        return self.net_config.in_channels


_REQUIRED = ("schema", "model", "net_config", "train_config", "seed", "epoch", "metrics",
             "state_dict")


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and check a checkpoint; CheckpointError (naming the file) when it is missing,
    unreadable, of another schema, of an unknown model or inconsistent."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()  # reads every member, checking its CRC-32
        if bad is not None:
            raise CheckpointError(f"{path}: corrupt checkpoint (member {bad!r} fails its "
                                  f"CRC-32 check)")
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - corrupt or foreign files all land here
        raise CheckpointError(f"{path}: not a readable checkpoint "
                              f"({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict) or "schema" not in raw:
        raise CheckpointError(f"{path}: not an nbv checkpoint (no 'schema'; expected "
                              f"{CHECKPOINT_SCHEMA!r})")
    if raw["schema"] != CHECKPOINT_SCHEMA:
        raise CheckpointError(f"{path}: checkpoint schema {raw['schema']!r}, this code reads "
                              f"{CHECKPOINT_SCHEMA!r}; retrain the model")
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {missing}")
    model = raw["model"]
    if model not in MODEL_INPUTS:
        raise CheckpointError(f"{path}: unknown model {model!r}; known: {', '.join(MODEL_INPUTS)}")
    conf = dict(raw["net_config"])
    kind = conf.pop("kind", None)
    want_kind = "cnn" if model in CNN_MODELS else "mlp"
    if kind != want_kind:
        raise CheckpointError(f"{path}: net_config kind {kind!r} does not fit model {model} "
                              f"({want_kind!r})")
    try:
        net_cfg = from_dict(NetConfig if kind == "cnn" else MLPConfig, conf, "net_config")
    except ConfigError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    if net_cfg.model != model or net_cfg.in_channels != n_channels(model):
        raise CheckpointError(f"{path}: net_config ({net_cfg.model}, {net_cfg.in_channels} "
                              f"channels) does not fit model {model} "
                              f"({n_channels(model)} channels)")
    recorded = raw.get("design", {})
    if not isinstance(recorded, dict) or set(recorded) - set(design.IMPLIED):
        raise CheckpointError(f"{path}: 'design' is not a mapping of the settings "
                              f"{', '.join(design.IMPLIED)}: {recorded!r}")
    try:
        settings = design.of(recorded, design.IMPLIED)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: unreadable 'design' {recorded!r} ({exc})") from None
    return Checkpoint(path=path, model=model, net_config=net_cfg,
                      train_config=raw["train_config"], seed=int(raw["seed"]),
                      epoch=int(raw["epoch"]), metrics=dict(raw["metrics"]),
                      state_dict=raw["state_dict"], settings=settings)


def load_trained(folder: str | Path, model: str) -> Checkpoint:
    """The checkpoint of ``model`` in its folder (``models/<model>``). Raises
    ModelSkipped when training skipped it (``skipped.json``) and CheckpointError when
    the checkpoint is missing, unusable or holds another model."""
    folder = Path(folder)
    if (folder / SKIPPED_FILE).is_file():
        reason = json.loads((folder / SKIPPED_FILE).read_text()).get("reason", "")
        raise ModelSkipped(f"{folder}: skipped by training ({reason})")
    ckpt = load_checkpoint(folder / CHECKPOINT_FILE)
    if ckpt.model != model:
        raise CheckpointError(f"{ckpt.path}: holds {ckpt.model}, expected {model}")
    return ckpt


def check_settings(ckpt: Checkpoint, data_settings: dict, partition: str) -> None:
    """CheckpointError naming the parameter when the model was trained with design
    settings (``nbv.common.design``) other than the parameters' ``data_settings`` and
    ``partition`` (the latter only for the models that read it)."""
    diff = design.differences(ckpt.settings, model_settings(ckpt.model, data_settings, partition))
    if diff:
        raise CheckpointError(f"{ckpt.path}: {ckpt.model} was trained with other settings: "
                              f"{diff[0]} (retrain it)")


def check_channels(ckpt: Checkpoint, n_channels: int) -> None:
    """CheckpointError when the data's channel count differs from the checkpoint's."""
    if ckpt.in_channels != n_channels:
        raise CheckpointError(f"{ckpt.path}: {ckpt.model} was trained on {ckpt.in_channels} "
                              f"input channels but the data has {n_channels}")


def build_model(ckpt: Checkpoint, weights_path: str | Path | None = None,
                device: str | torch.device = "cpu") -> nn.Module:
    """The trained network of ``ckpt`` in eval mode on ``device``. MLP models need the
    ResNet-101 weights file they were trained with (checked by sha256)."""
    model = model_from_config(ckpt.net_config, weights_path)
    target = model.head if isinstance(ckpt.net_config, MLPConfig) else model
    try:
        target.load_state_dict(ckpt.state_dict, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{ckpt.path}: state_dict does not fit {ckpt.model}: {exc}") from None
    model = model.to(device).eval()
    if isinstance(ckpt.net_config, NetConfig):
        model = model.to(memory_format=torch.channels_last)
    return model


