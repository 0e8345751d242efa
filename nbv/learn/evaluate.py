"""Test-split classification of the trained models: the paper's Table 1 from our data.

Metrics, for the four directions (classes) up, down, left, right:

- confusion matrix ``cm[i, j]`` = number of test samples of true class i predicted j;
- per-direction recall ``cm[i, i] / sum_j cm[i, j]`` and precision
  ``cm[i, i] / sum_j cm[j, i]`` (0 where the denominator is 0, as scikit-learn's
  ``zero_division=0``), F1 = 2 P R / (P + R) (0 where P + R = 0);
- average precision, recall and F1: unweighted means over the four directions
  (scikit-learn's ``average="macro"``; the average F1 is the mean of the per-direction
  F1, not the F1 of the averages);
- accuracy ``trace(cm) / sum(cm)`` (equal to the average recall on a balanced split).

Two sets are scored: the dataset's test split (its protocol is the dataset's
``split_by``, recorded in the manifest) and the samples of the unseen rooms
(``evaluate.unseen_rooms``, by default the exploration rooms), which never entered
the dataset, balanced like a split (``nbv.learn.dataset.held_out_pool``) and read straight
from their samples files with the inputs the shards would hold (``UnseenSamples``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nbv.common.io import pyplot, save_png
from nbv.common.names import DIRECTIONS

# The paper's Table 1 (test set): recall up, down, left, right; average precision,
# recall, F1. CNN rows as docs/method.md section 9, MLP rows from the paper's table.
PAPER_TABLE1: dict[str, tuple[float, float, float, float, float, float, float]] = {
    "CNNDepth": (0.469, 0.58, 0.32, 0.41, 0.446, 0.445, 0.445),
    "CNNUtility": (0.719, 0.830, 0.450, 0.528, 0.651, 0.632, 0.624),
    "CNN4D": (0.668, 0.826, 0.458, 0.608, 0.663, 0.64, 0.635),
    "CNN2DScaled": (0.765, 0.851, 0.379, 0.446, 0.649, 0.61, 0.595),
    "CNN2D": (0.707, 0.861, 0.536, 0.449, 0.666, 0.638, 0.632),
    "CNN5D": (0.617, 0.871, 0.511, 0.576, 0.677, 0.644, 0.642),
    "MLP4D": (0.664, 0.709, 0.58, 0.554, 0.626, 0.627, 0.625),
    "MLP2DScaled": (0.639, 0.691, 0.575, 0.553, 0.616, 0.614, 0.614),
    "MLP2D": (0.622, 0.707, 0.558, 0.553, 0.614, 0.61, 0.610),
    "MLP5D": (0.683, 0.723, 0.618, 0.595, 0.655, 0.654, 0.654),
}
TABLE_KEYS = ("recall_up", "recall_down", "recall_left", "recall_right", "precision",
              "recall", "f1")


# --------------------------------------------------------------------------- #
# Metrics (pure functions)
# --------------------------------------------------------------------------- #
def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int = 4) -> np.ndarray:
    """(n, n) int64 counts: row = true class, column = predicted class."""
    y_true, y_pred = np.asarray(y_true, np.int64), np.asarray(y_pred, np.int64)
    assert y_true.shape == y_pred.shape and y_true.ndim == 1, (y_true.shape, y_pred.shape)
    for name, y in (("y_true", y_true), ("y_pred", y_pred)):
        if len(y) and (y.min() < 0 or y.max() >= n_classes):
            raise ValueError(f"{name}: classes must be 0..{n_classes - 1}, got "
                             f"{y.min()}..{y.max()}")
    return np.bincount(y_true * n_classes + y_pred, minlength=n_classes ** 2).reshape(
        n_classes, n_classes)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def recall_per_class(cm: np.ndarray) -> np.ndarray:
    """(n,) float64 recall of each true class (0 for a class with no samples)."""
    return _ratio(np.diag(cm), cm.sum(axis=1))


def precision_per_class(cm: np.ndarray) -> np.ndarray:
    """(n,) float64 precision of each predicted class (0 for a class never predicted)."""
    return _ratio(np.diag(cm), cm.sum(axis=0))


def f1_per_class(cm: np.ndarray) -> np.ndarray:
    """(n,) float64 F1 = 2 P R / (P + R), 0 where P + R = 0."""
    p, r = precision_per_class(cm), recall_per_class(cm)
    return _ratio(2 * p * r, p + r)


def accuracy(cm: np.ndarray) -> float:
    total = cm.sum()
    return float(np.trace(cm) / total) if total else 0.0


def classification_metrics(cm: np.ndarray) -> dict[str, float]:
    """Accuracy; recall, precision and F1 per direction; their unweighted means."""
    assert cm.shape == (4, 4), cm.shape
    r, p, f = recall_per_class(cm), precision_per_class(cm), f1_per_class(cm)
    out = {"accuracy": accuracy(cm)}
    for name, values in (("recall", r), ("precision", p), ("f1", f)):
        out.update({f"{name}_{d}": float(v) for d, v in zip(DIRECTIONS, values)})
    out.update({"precision": float(p.mean()), "recall": float(r.mean()), "f1": float(f.mean())})
    return out


# --------------------------------------------------------------------------- #
# Running a checkpoint on the test split
# --------------------------------------------------------------------------- #
def evaluate_model(checkpoint, test_data, batch_size: int = 256, device: str = "cpu",
                   weights_path: str | Path | None = None, max_samples: int | None = None,
                   seed: int = 0, progress: bool = False) -> dict:
    """Metrics of one checkpoint (a path or a loaded ``nbv.learn.checkpoint.Checkpoint``) on
    ``test_data`` (``nbv.learn.inputs.Data``). Returns the ``classification_metrics`` plus
    ``model``, ``epoch`` (of the checkpoint), ``n_test`` and ``confusion`` (4 x 4 list).
    Raises CheckpointError for a bad checkpoint or a channel mismatch."""
    from nbv.learn.checkpoint import Checkpoint, build_model, check_channels, load_checkpoint
    from nbv.learn.inputs import subset
    from nbv.learn.nets import ExHistCNN, for_inference
    from nbv.learn.predict import predict

    ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
    check_channels(ckpt, test_data.n_channels)
    model = build_model(ckpt, weights_path, device)
    if isinstance(model, ExHistCNN):  # batch norm folded: 1.35x faster on a CPU
        model = for_inference(model)
    idx = subset(len(test_data), max_samples, np.random.default_rng([seed, 4]))
    pred, true = predict(model, test_data, idx, batch_size, device, progress,
                         desc=f"{ckpt.model} test")
    cm = confusion_matrix(true, pred)
    return {"model": ckpt.model, "epoch": ckpt.epoch, "n_test": int(len(idx)),
            **classification_metrics(cm), "confusion": cm.tolist()}


# --------------------------------------------------------------------------- #
# The unseen rooms' samples
# --------------------------------------------------------------------------- #
class UnseenSamples:
    """The balanced samples of rooms outside the dataset, in memory, model-agnostic.

    Holds what a shard would (``nbv.learn.dataset.write_dataset``): each room's per-view depth
    and scaled depth, and per sample its utility input (clipped to [0, 1], as the shards
    are), label, room and view. ``for_model(m)`` gives ``nbv.learn.inputs.Data`` of m's inputs.
    """

    def __init__(self, samples_dir: str | Path, rooms, dataset_rooms, seed: int,
                 cap_per_class: int | None = None, expect: dict | None = None,
                 partition: str = "triangles"):
        from nbv.history.samplefile import read_samples
        from nbv.learn.dataset import held_out_pool

        pool, idx = held_out_pool(samples_dir, rooms, dataset_rooms, seed, cap_per_class, expect)
        self.partition = partition
        self.rooms = pool.rooms
        self.labels = pool.label[idx].astype(np.int64)
        self.room = pool.room[idx].astype(np.int64)
        self.view = pool.arrays["view"][idx].astype(np.int64)
        size = int(pool.settings["input_size"])
        self.utility = np.empty((len(idx), size, size), np.float32)
        self.depth, self.scaled_depth, offset = [], [], 0
        for r, path in enumerate(pool.paths):
            mine = np.flatnonzero(self.room == r)
            a, _ = read_samples(path, ["utility", "depth", "scaled_depth"])
            self.utility[mine] = np.clip(a["utility"][pool.row[idx[mine]]], 0, 1)
            self.depth.append(a["depth"])
            self.scaled_depth.append(a["scaled_depth"])
            self.view[mine] += offset  # index into the rooms' stacked views
            offset += len(a["depth"])
        self.depth = np.concatenate(self.depth)
        self.scaled_depth = np.concatenate(self.scaled_depth)
        # a visits model's (CNN5DVisits) bits, made on first use (nbv.learn.inputs.visit_bits)
        self._neighbourhood = (pool.paths[0], pool.n_views, pool.arrays["view"][idx],
                               pool.arrays["history"][idx], pool.arrays["level"][idx])
        self._visits = None

    def __len__(self) -> int:
        return len(self.labels)

    def class_counts(self) -> np.ndarray:
        return np.bincount(self.labels, minlength=4)

    def inputs(self, model: str, indices, depth_max_m: float) -> np.ndarray:
        """(B, C, S, S) float32 inputs of ``model`` (``nbv.learn.inputs.build_inputs``)."""
        from nbv.learn.inputs import build_inputs, sources

        idx = np.asarray(indices, np.int64)
        v = self.view[idx]
        get = {"depth": lambda: self.depth[v], "scaled_depth": lambda: self.scaled_depth[v],
               "utility": lambda: self.utility[idx], "visits": lambda: self.visits()[idx]}
        return build_inputs(model, {k: get[k]() for k in sources(model)}, depth_max_m,
                            self.partition)

    def visits(self) -> np.ndarray:
        """(N, 4) bool ``visit_bits`` of the samples (the view and its history visited)."""
        if self._visits is None:
            from nbv.learn.inputs import sample_visit_bits, shard_graph

            path, n_views, view, history, level = self._neighbourhood
            graph = shard_graph(path, {"n_views": n_views}, view, history, level)
            self._visits = sample_visit_bits(view, graph.move, history)
        return self._visits

    def for_model(self, model: str, depth_max_m: float) -> "_ModelView":
        return _ModelView(self, model, float(depth_max_m))


class _ModelView:
    """``nbv.learn.inputs.Data`` of one model's inputs over ``UnseenSamples``."""

    def __init__(self, samples: UnseenSamples, model: str, depth_max_m: float):
        from nbv.learn.inputs import n_channels

        self.samples, self.model, self.depth_max_m = samples, model, depth_max_m
        self.n_channels = n_channels(model)

    def __len__(self) -> int:
        return len(self.samples)

    def batch(self, indices):
        import torch

        idx = np.asarray(indices, np.int64)
        x = self.samples.inputs(self.model, idx, self.depth_max_m)
        return torch.from_numpy(x), torch.from_numpy(self.samples.labels[idx])


# --------------------------------------------------------------------------- #
# Reports
# --------------------------------------------------------------------------- #
def confusion_png(cm: np.ndarray, path: str | Path, title: str,
                  truth: str = "OracleDepth2") -> Path:
    """PNG of a 4 x 4 confusion matrix: colour = fraction of the true class (row),
    text = count and fraction; ``truth`` names the labels (OracleDepthK of
    ``samples.lookahead``). Written atomically."""
    plt = pyplot()

    cm = np.asarray(cm)
    frac = _ratio(cm, cm.sum(axis=1, keepdims=True))
    fig, ax = plt.subplots(figsize=(4.6, 4.0), dpi=120)
    im = ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{cm[i, j]}\n{frac[i, j]:.2f}", ha="center", va="center", fontsize=8,
                    color="white" if frac[i, j] > 0.5 else "black")
    ax.set_xticks(range(4), DIRECTIONS)
    ax.set_yticks(range(4), DIRECTIONS)
    ax.set_xlabel("predicted")
    ax.set_ylabel(f"true ({truth})")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="fraction of true class")
    fig.tight_layout()
    return save_png(fig, path, bbox_inches="tight")


def _fmt(v: float) -> str:
    return f"{v:.3f}"


def markdown_table(results: dict[str, dict], unseen: dict[str, dict] | None = None) -> str:
    """Our test metrics beside the paper's Table 1, one markdown table.

    ``results``: model -> ``evaluate_model`` output, or ``{"skipped": True, "reason":
    ...}``. Rows in the paper's order (then any other model), each model's row of ours
    followed by the paper's; models absent from ``results`` show the paper's row only.
    ``unseen``: model -> ``evaluate_model`` output on the unseen rooms: three more
    columns (avg F1, accuracy, samples) on our rows; None = no such columns.
    """
    head = ("| model | source | recall up | down | left | right | avg precision | avg recall "
            "| avg F1 | accuracy | test samples |")
    extra = 3 if unseen is not None else 0
    if extra:
        head += " unseen-room avg F1 | unseen-room accuracy | unseen-room samples |"
    lines = [head, "|" + "---|" * (11 + extra)]
    order = list(PAPER_TABLE1) + [m for m in results if m not in PAPER_TABLE1]
    for m in order:
        r = results.get(m)
        if r is not None and r.get("skipped"):
            why = r.get("reason", "").split(";")[0].split("skipped: ")[-1]
            lines.append(f"| {m} | ours | skipped: {why} | | | | | | | | |" + " |" * extra)
        elif r is not None:
            cells = " | ".join(_fmt(r[k]) for k in TABLE_KEYS)
            row = f"| {m} | ours | {cells} | {_fmt(r['accuracy'])} | {r['n_test']} |"
            if extra:
                u = unseen.get(m)
                row += (f" {_fmt(u['f1'])} | {_fmt(u['accuracy'])} | {u['n_test']} |"
                        if u else " | | |")
            lines.append(row)
        if m in PAPER_TABLE1:
            cells = " | ".join(f"{v:g}" for v in PAPER_TABLE1[m])
            lines.append(f"| {m} | paper | {cells} | | |" + " |" * extra)
    return "\n".join(lines) + "\n"
