"""Running a model: its seed, the device, batches of a dataset as tensors, and the
predicted labels. Shared by training (``nbv.learn.train``) and evaluation
(``nbv.learn.evaluate``); the checkpoint format is ``nbv.learn.checkpoint``.
"""

from __future__ import annotations

import zlib
from typing import Iterator

import numpy as np
import torch
from torch import nn

from nbv.common.config import ConfigError
from nbv.learn.inputs import Data


def model_seed(base_seed: int, model: str, replicate: int = 0) -> int:
    """The seed of one model's training, from the root seed and the model's name (adding
    a model to the list changes no other model's seed); ``replicate`` (``train.seed``)
    k > 0 gives the k-th other seed, 0 the seed of the versions before it existed."""
    ss = np.random.SeedSequence([base_seed, zlib.crc32(model.encode())]
                                + ([int(replicate)] if replicate else []))
    return int(ss.generate_state(1)[0])


def resolve_device(device: str, key: str = "train.device") -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without a GPU is an error."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"{key}: 'cuda' but torch sees no CUDA device "
                          f"(torch {torch.__version__}); use auto or cpu")
    if device not in ("cpu", "cuda"):
        raise ConfigError(f"{key}: expected one of ['auto', 'cpu', 'cuda'], got {device!r}")
    return torch.device(device)


def _tensors(batch, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """A (inputs, labels) batch of numpy arrays or CPU tensors on ``device``: float32
    inputs (channels-last when 4-D) and int64 labels."""
    x, y = batch
    x = torch.as_tensor(x, dtype=torch.float32).to(device)
    y = torch.as_tensor(y, dtype=torch.int64).to(device)
    if x.ndim == 4:
        x = x.contiguous(memory_format=torch.channels_last)
    return x, y


def _check_labels(y: torch.Tensor) -> None:
    if len(y) and (int(y.min()) < 0 or int(y.max()) > 3):
        raise ValueError(f"labels must be 0..3 (up, down, left, right), got "
                         f"{int(y.min())}..{int(y.max())}")


def batches(data: Data, indices: np.ndarray, batch_size: int, device: torch.device,
            progress: bool = False, desc: str = "") -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(inputs, labels) tensors on ``device`` of ``data[indices]`` in consecutive
    batches of ``batch_size``, labels checked to be 0..3; a tqdm bar when ``progress``."""
    from tqdm.auto import tqdm

    for s in tqdm(range(0, len(indices), batch_size), desc=desc, leave=False,
                  disable=not progress, unit="batch"):
        x, y = _tensors(data.batch(indices[s:s + batch_size]), device)
        _check_labels(y)
        yield x, y


def predict(model: nn.Module, data: Data, indices: np.ndarray, batch_size: int,
            device: str | torch.device = "cpu", progress: bool = False,
            desc: str = "predict") -> tuple[np.ndarray, np.ndarray]:
    """(predicted labels, true labels) of ``data[indices]``, both (len,) int64."""
    device = torch.device(device)
    model.eval()
    preds, labels = [], []
    with torch.inference_mode():
        for x, y in batches(data, indices, batch_size, device, progress, desc):
            preds.append(model(x).argmax(1).cpu().numpy())
            labels.append(y.cpu().numpy())
    if not preds:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(preds).astype(np.int64), np.concatenate(labels).astype(np.int64)
