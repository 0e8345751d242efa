"""The models' inputs (docs/method.md section 9): recipes, and the reader of the dataset.

Input channels (each S x S float32, S = ``samples.input_size``, 64 by default) per
model; depth enters as metres / depth_max_m:

===============  ==========================================================
model            channels
===============  ==========================================================
CNNDepth         depth
CNNUtility       utility
CNN2D            depth, utility
CNN2DScaled      scaled depth, utility
CNN4D            utility in the up, down, left, right triangles (or halves:
                 ``train.partition``)
CNN5D            depth, utility in the four triangles (or halves)
CNN5DVisits      CNN5D's five, then the visits: in each direction's triangle (or
                 half) 1 where the view that move leads to was visited, 0 where it
                 was not or the move does not exist (``visit_bits``; where two
                 partitions overlap, 1 if either move's view was visited)
MLP2D, MLP4D,    as CNN2D, CNN4D, CNN5D, CNN2DScaled, through per-channel
MLP5D,           ResNet101 features and a 4-layer MLP
MLP2DScaled
===============  ==========================================================

``build_inputs`` is the one place where arrays become a model's input channels: the
dataset reader (``ShardDataset``: training and evaluation) and the learned
exploration strategies both call it, with the arrays ``sources(model)`` names.
This module does not import torch at import time (``nbv.common.config`` and the
inspector do not pay for it); a ShardDataset's tensors import it when asked for.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Mapping, Protocol

import numpy as np

from nbv.common import design
from nbv.common.names import MODEL_INPUTS
from nbv.history.utility import partition_masks
from nbv.learn.shards import ShardError, load_shards, read_attrs, shard_paths

# The per-sample array each channel of a recipe reads.
_CHANNEL_SOURCE = {"depth": "depth", "scaled_depth": "scaled_depth", "utility": "utility",
                   "utility4": "utility", "visits": "visits"}

IMPLIED_SPHERE = {"sphere_radius_m": 0.20, "neighbour_radius_m": 0.05}
"""The capture sphere (``base.sphere``) of shards that record none (every shard so far):
the moves of the ``visits`` channel come from it and the shards' ``n_views``
(``shard_graph``), checked against the shards' histories."""


def recipe(model: str) -> tuple[str, ...]:
    """The channel recipe of ``model`` (``nbv.common.names.MODEL_INPUTS``); ValueError naming
    the known models for an unknown one."""
    try:
        return MODEL_INPUTS[model]
    except KeyError:
        raise ValueError(f"unknown model {model!r}; known: {', '.join(MODEL_INPUTS)}") from None


def n_channels(model: str) -> int:
    """Number of input channels of ``model``."""
    return sum(4 if c == "utility4" else 1 for c in recipe(model))


def sources(model: str) -> tuple[str, ...]:
    """The per-sample arrays ``model`` reads, in first-use order: a subset of
    ``depth``, ``scaled_depth`` and ``utility`` (the shard keys of the same names) and
    ``visits`` (``visit_bits``: derived from the view, the visited views and the moves)."""
    return tuple(dict.fromkeys(_CHANNEL_SOURCE[c] for c in recipe(model)))


def uses_partition(model: str) -> bool:
    """Whether ``model`` reads the partitioned utility channels (``train.partition``)."""
    return "utility4" in recipe(model)


def uses_visits(model: str) -> bool:
    """Whether ``model`` reads the visited views (the ``visits`` channel)."""
    return "visits" in recipe(model)


def visit_bits(views, visited: np.ndarray, move: np.ndarray) -> np.ndarray:
    """(N, 4) bool: whether the view each move (up, down, left, right) leads to from
    ``views[i]`` is in sample i's visited set; False where the move does not exist.

    The one definition of the ``visits`` channel's content, for the dataset reader
    (``sample_visit_bits``) and the learned strategies (``Simulator.visited``).

    Args:
        views: (N,) current view ids.
        visited: (N, V) bool, the views integrated (the current one included).
        move: (V, 4) int one-step move targets, -1 = none (``ViewGraph.move``).
    """
    views = np.asarray(views, dtype=np.int64).reshape(-1)
    target = np.asarray(move)[views]                     # (N, 4)
    rows = np.arange(len(views))[:, None]
    return (target >= 0) & np.asarray(visited, dtype=bool)[rows, np.maximum(target, 0)]


def visit_channel(bits: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """(N, S, S) float32: ``bits`` (N, 4) painted into the four (4, S, S) partition
    masks; 1 where a covering partition's bit is set (OR where masks overlap)."""
    m = masks.reshape(len(masks), -1).astype(np.float32)
    out = np.minimum(np.asarray(bits, dtype=np.float32) @ m, np.float32(1))
    return out.reshape(len(bits), *masks.shape[1:])


def sample_visit_bits(view: np.ndarray, move: np.ndarray, history: np.ndarray | None = None,
                      packed: np.ndarray | None = None, block: int = 8192) -> np.ndarray:
    """``visit_bits`` of shard samples, whose visited set is the packed ``visited`` mask
    (a dataset mixed with on-policy samples) or else the view and its ``history``
    (as ``nbv.learn.mix`` makes a neighbourhood sample's mask); in blocks of rows."""
    n, n_views = len(view), len(move)
    out = np.empty((n, 4), dtype=bool)
    for lo in range(0, n, block):
        v = np.asarray(view[lo:lo + block], dtype=np.int64)
        if packed is not None:
            vis = np.unpackbits(packed[lo:lo + block], axis=1, count=n_views,
                                bitorder="little").astype(bool)
        else:
            h = history[lo:lo + block]
            vis = np.zeros((len(v), n_views), dtype=bool)
            vis[np.arange(len(v)), v] = True
            r, c = np.nonzero(h >= 0)
            vis[r, h[r, c]] = True
        out[lo:lo + block] = visit_bits(v, vis, move)
    return out


def _subdivisions(n_views: int) -> int:
    """The icosphere subdivisions of ``n_views`` = 10 * 4^s + 2 views."""
    s = 0
    while 10 * 4 ** s + 2 < n_views:
        s += 1
    if 10 * 4 ** s + 2 != n_views:
        raise ValueError(f"{n_views} views is not an icosphere's (10 * 4^s + 2)")
    return s


@lru_cache(maxsize=4)
def sphere_graph(n_views: int, sphere_radius_m: float, neighbour_radius_m: float):
    """The ``nbv.scenes.views.ViewGraph`` of a capture sphere of ``n_views`` views at the
    origin (its moves and neighbours do not depend on the centre); cached."""
    from nbv.scenes.views import make_view_graph

    return make_view_graph((0.0, 0.0, 0.0), sphere_radius_m, neighbour_radius_m,
                           _subdivisions(n_views))


def shard_graph(path, attrs: dict, view: np.ndarray, history: np.ndarray, level: np.ndarray):
    """The capture sphere's ViewGraph of a dataset: the sphere its shards record
    (``sphere_radius_m``, ``neighbour_radius_m``), else ``IMPLIED_SPHERE``, on its
    ``n_views``; ShardError unless every neighbourhood sample's (``level`` >= 0) history
    holds neighbours of its view only, all of them at level 1 (so a ``base.sphere`` other
    than the implied one is an error, not silently other moves)."""
    sphere = {k: float(attrs.get(k, d)) for k, d in IMPLIED_SPHERE.items()}
    try:
        graph = sphere_graph(int(attrs["n_views"]), *sphere.values())
    except ValueError as exc:
        raise ShardError(path, f"the visits channel needs the capture sphere's moves: "
                               f"{sphere} on {attrs['n_views']} views: {exc}") from None
    nb = np.asarray(level) >= 0
    v = np.asarray(view, dtype=np.int64)[nb]
    h = np.asarray(history, dtype=np.int64)[nb]
    is_nb = np.zeros((graph.n_views + 1, graph.n_views + 1), dtype=bool)
    r, c = np.nonzero(graph.neighbours >= 0)
    is_nb[r, graph.neighbours[r, c]] = True
    is_nb[:, -1] = True  # -1 padding
    fits = is_nb[v[:, None], h].all(axis=1)
    full = np.asarray(level)[nb] == 1
    fits &= ~full | ((h >= 0).sum(axis=1) == graph.neighbour_counts()[v])
    if not fits.all():
        raise ShardError(path, f"the histories do not fit the capture sphere {sphere} the "
                               "shards imply (they record none): base.sphere differs; the "
                               "visits channel needs the sphere recorded in the shards")
    return graph


def build_inputs(model: str, arrays: Mapping[str, np.ndarray], depth_max_m: float,
                 partition: str = "triangles") -> np.ndarray:
    """Stack the input channels of ``model``.

    Args:
        arrays: exactly the arrays ``sources(model)`` names, each (N, S, S) float32:
            ``depth`` and ``scaled_depth`` in metres (0 = no return), ``utility`` the
            resized utility map in [0, 1]; but ``visits``: (N, 4) bool ``visit_bits``.
        depth_max_m: the sensor range; depth channels are divided by it.
        partition: ``train.partition``, the masks of the four utility channels of
            CNN4D/CNN5D/MLP4D/MLP5D and of the visits channel: ``triangles`` or
            ``halves`` (``nbv.history.utility``).
    Returns:
        (N, C, S, S) float32.
    """
    want = sources(model)
    if set(arrays) != set(want):
        raise ValueError(f"{model} reads {list(want)}; got arrays {sorted(arrays)}")
    images = {k: a for k, a in arrays.items() if k != "visits"}
    shape = next(iter(images.values())).shape[1:]
    for name, a in images.items():
        assert a.ndim == 3 and a.shape[1:] == shape and shape[0] == shape[1], (name, a.shape)
    if "visits" in arrays:
        v = arrays["visits"]
        assert v.dtype == bool and v.shape == (len(next(iter(images.values()))), 4), v.shape
    parts = []
    for c in recipe(model):
        a = arrays[_CHANNEL_SOURCE[c]][:, None]
        if c in ("depth", "scaled_depth"):
            parts.append(a / np.float32(depth_max_m))
        elif c == "utility":
            parts.append(a)
        elif c == "visits":
            parts.append(visit_channel(arrays["visits"], partition_masks(partition, *shape))[:, None])
        else:  # utility4
            parts.append(np.where(partition_masks(partition, *shape)[None], a, 0))
    return np.concatenate(parts, axis=1).astype(np.float32, copy=False)


# --------------------------------------------------------------------------- #
# What training and evaluation read
# --------------------------------------------------------------------------- #
class Data(Protocol):
    """What training and evaluation read: N samples of one model's inputs.

    ``batch(indices)`` takes a 1-D int64 array of sample indices (any order, no
    repeats) and returns ``(inputs, labels)``, numpy arrays or CPU tensors:
    (len, C, S, S) float32 and (len,) integer labels 0..3 (up, down, left, right).
    ``ShardDataset`` is one. Training with soft targets (``train.target: soft``) also
    reads ``gains``: (N, 4) OracleDepth2 gains, -1 = no move that way.
    """

    n_channels: int

    def __len__(self) -> int: ...

    def batch(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class ArrayData:
    """In-memory :class:`Data` over arrays: inputs (N, C, ...) float32, labels (N,),
    optionally the (N, 4) OracleDepth2 gains (what a soft target is made of)."""

    def __init__(self, inputs: np.ndarray, labels: np.ndarray, gains: np.ndarray | None = None):
        inputs, labels = np.asarray(inputs), np.asarray(labels)
        assert inputs.ndim >= 2 and labels.shape == (len(inputs),), (inputs.shape, labels.shape)
        self.inputs = inputs.astype(np.float32, copy=False)
        self.labels = labels.astype(np.int64, copy=False)
        self.n_channels = int(inputs.shape[1])
        if gains is not None:
            gains = np.asarray(gains)
            assert gains.shape == (len(labels), 4), gains.shape
        self.gains = gains

    def __len__(self) -> int:
        return len(self.labels)

    def batch(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inputs[indices], self.labels[indices]


def find_shards(dataset_dir: str | Path, split: str) -> list[Path]:
    """Sorted HDF5 shards of one split: ``<dataset_dir>/<split>/*.h5``."""
    folder = Path(dataset_dir) / split
    paths = sorted(folder.glob("*.h5"))
    if not paths:
        raise FileNotFoundError(f"{folder}: no *.h5 shards of the {split!r} split "
                                "(run the dataset stage first)")
    return paths


def open_split(dataset_dir: str | Path, split: str, model: str, depth_max_m: float,
               expect: dict | None = None, partition: str = "triangles", graph=None) -> Data:
    """The ``split`` shards of the dataset as ``model``'s inputs (``ShardDataset``)."""
    return ShardDataset(find_shards(dataset_dir, split), model, depth_max_m, expect, partition,
                        graph)


def subset(n: int, cap: int | None, rng: np.random.Generator) -> np.ndarray:
    """Sorted int64 indices of a seeded random subset of ``cap`` of ``n`` samples
    (all of them when ``cap`` is None or not below ``n``)."""
    if cap is None or cap >= n:
        return np.arange(n, dtype=np.int64)
    return np.sort(rng.choice(n, size=cap, replace=False)).astype(np.int64)


class ShardDataset:
    """In-memory samples of some shards, yielding any model's inputs (docs/method.md §9).

    A map-style torch dataset (``__len__``, ``__getitem__``, ``__getitems__``: what
    ``torch.utils.data.DataLoader`` calls). It does not subclass
    ``torch.utils.data.Dataset``, so that this module does not import torch; the
    methods that return tensors import it.

    ``ds[i]`` is ``(inputs, label)``: a (C, S, S) float32 tensor built by
    ``build_inputs`` (depth channels in metres / ``depth_max_m``) and an
    int64 scalar tensor. ``ds.batch(indices)`` builds a whole batch vectorised:
    ((B, C, S, S), (B,)). ``__getitems__`` uses the same path, so a
    ``torch.utils.data.DataLoader`` with automatic batching builds each batch in a
    few vectorised operations; ``iter_batches`` skips the DataLoader altogether.

    Only the arrays the model reads are loaded (plus labels and provenance). A model
    that reads the visits (``uses_visits``) also loads each sample's history (and the
    ``visited`` masks of a dataset mixed with on-policy samples) and keeps only its
    (N, 4) ``visit_bits``, computed once on loading.

    Args:
        paths: shard files and/or folders of shards.
        model: a name of ``nbv.common.names.MODEL_INPUTS``.
        depth_max_m: the sensor range the depth channels are divided by.
        expect: the design settings the shards must have been made with
            (``nbv.common.design.data_settings`` of the parameters; a ShardError naming the
            parameter otherwise); None: whatever the first shard has.
        partition: ``train.partition`` (the CNN4D/CNN5D channels' masks).
        graph: the capture sphere's ``nbv.scenes.views.ViewGraph`` whose moves the
            visits channel reads; None: ``shard_graph`` (the shards' sphere).
    """

    PROVENANCE = ("room", "view", "level", "combination", "gains", "n_tied")

    def __init__(self, paths, model: str, depth_max_m: float, expect: dict | None = None,
                 partition: str = "triangles", graph=None):
        if model not in MODEL_INPUTS:
            raise ShardError(paths, f"unknown model {model!r}; known: "
                                    f"{', '.join(MODEL_INPUTS)}")
        self.paths = shard_paths(paths)
        self.model, self.depth_max_m = model, float(depth_max_m)
        self.partition = partition
        self.n_channels = n_channels(model)
        self.sources = sources(model)
        stored = [k for k in self.sources if k != "visits"]
        extra = []
        if "visits" in self.sources:  # a mixed dataset's shards all have on-policy arrays
            mixed = "policies" in read_attrs(self.paths[0])
            extra = ["history", *(["visited"] if mixed else [])]
        arrays, metas = load_shards(self.paths, [*stored, "label", *self.PROVENANCE, *extra],
                                    expect)
        self.attrs = metas
        self.settings = design.of(metas[0] if metas else {})
        """The shards' data settings (``nbv.common.design``)."""
        self._images = {k: arrays.pop(k) for k in stored}
        if extra:
            history, packed = arrays.pop("history"), arrays.pop("visited", None)
            view, level = arrays["view"], arrays["level"]
            if graph is None:
                graph = shard_graph(self.paths[0], metas[0], view, history, level)
            self._images["visits"] = sample_visit_bits(view, graph.move, history, packed)
        label = arrays.pop("label")
        if len(label) and (label.min() < 0 or label.max() > 3):
            i = int(np.flatnonzero((label < 0) | (label > 3))[0])
            raise ShardError(self._path_of(i, metas), "label outside 0..3 (run inspect --check)")
        self.labels = label.astype(np.int64)
        # One room list across shards: remap each shard's room indices into it.
        self.rooms: list[str] = []
        lo = 0
        for path, meta in zip(self.paths, metas):
            n = int(meta["n_samples"])
            names = list(meta["rooms"])
            rid = arrays["room"][lo:lo + n]
            if len(rid) and (rid.min() < 0 or rid.max() >= len(names)):
                raise ShardError(path, "room index outside the 'rooms' attribute "
                                       "(run inspect --check)")
            lut = np.array([self._room_id(r) for r in names] or [0], dtype=np.int16)
            rid[:] = lut[rid]
            lo += n
        self.provenance = arrays

    def _room_id(self, name: str) -> int:
        if name not in self.rooms:
            self.rooms.append(name)
        return self.rooms.index(name)

    def _path_of(self, i: int, metas) -> Path:
        ends = np.cumsum([int(m["n_samples"]) for m in metas])
        return self.paths[int(np.searchsorted(ends, i, side="right"))]

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def gains(self) -> np.ndarray:
        """(N, 4) int32 OracleDepth2 gains of the samples (-1 = no move that way)."""
        return self.provenance["gains"]

    def class_counts(self) -> np.ndarray:
        """(4,) int64 samples per class (up, down, left, right)."""
        return np.bincount(self.labels, minlength=4)

    def inputs(self, indices) -> np.ndarray:
        """(B, C, S, S) float32 numpy inputs of the samples ``indices``."""
        idx = np.asarray(indices, dtype=np.int64)
        return build_inputs(self.model, {k: a[idx] for k, a in self._images.items()},
                            self.depth_max_m, self.partition)

    def batch(self, indices):
        """((B, C, S, S) float32, (B,) int64) tensors, built vectorised."""
        import torch

        idx = np.asarray(indices, dtype=np.int64)
        return torch.from_numpy(self.inputs(idx)), torch.from_numpy(self.labels[idx])

    def __getitem__(self, i: int):
        import torch

        i = int(i)
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range 0..{len(self) - 1}")
        i %= len(self)
        x = self.inputs([i])[0]
        return torch.from_numpy(x), torch.tensor(self.labels[i])

    def __getitems__(self, indices):
        """A list of (inputs, label) per index, from one vectorised batch (DataLoader)."""
        x, y = self.batch(indices)
        return list(zip(x.unbind(0), y.unbind(0)))

    def iter_batches(self, batch_size: int, rng: np.random.Generator | None = None,
                     drop_last: bool = False):
        """Yield (inputs, labels) batches; shuffled with ``rng`` if given, else in order."""
        order = np.arange(len(self)) if rng is None else rng.permutation(len(self))
        stop = len(order) - (len(order) % batch_size if drop_last else 0)
        for lo in range(0, stop, batch_size):
            yield self.batch(order[lo:lo + batch_size])
