"""The dataset: gather, balance, split and shard the training rooms' samples (docs/method.md §8).

Pure library code (no DVC): ``stages/dataset.py`` is its command line.

1. ``gather``: read every training room's samples file (``<samples>/<room>/samples.h5``),
   drop the samples flagged ``all_zero``, keep provenance (room, row in the room's
   file, view, level, combination, history, gains). Rooms held out for exploration
   are not in ``train_rooms``; ``exclude_rooms`` makes that an error, not a hope.
2. ``balance``: down-sample every class to the rarest (optionally capped).
3. ``split_by_view`` (the default) / ``split_by_room`` / ``split_by_sample``: train /
   val / test, every class balanced in every split. The unit of a split is what never
   appears in two splits: a (room, view) (all 34-42 samples of a view, which share the
   view's depth input), a whole room, or a single sample. ``sample`` is the paper's
   protocol and shares views across splits: the same depth image (and overlapping
   histories) is in train, val and test, so its val/test figures measure memory as
   well as generalisation.
4. ``write_dataset``: HDF5 shards per split (``nbv.learn.shards``) and a manifest.

The same dataset mixed with on-policy samples is ``nbv.learn.mix``; it shares this
module's gather, units, writer and manifest.

Randomness: every draw comes from ``np.random.default_rng([seed, stream, ...])`` with
``seed`` the root seed and ``stream`` the CRC-32 of a fixed name per step
(``dataset/balance``, ``dataset/split``, ``dataset/rooms``, ``dataset/views``) and the
class, room or split it serves, so each step is reproducible on its own. Never global
seeding.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from nbv import __version__
from nbv.common import design
from nbv.common.config import ConfigError
from nbv.common.config import Dataset as DatasetConfig
from nbv.common.io import write_json
from nbv.common.names import DIRECTIONS
from nbv.history.samplefile import SAMPLES_FILE, read_rows, read_samples
from nbv.learn.shards import SCHEMA, SHARD_SCHEMA, SPLITS, write_shard

MANIFEST_FILE = "manifest.json"
LIGHT_KEYS = ("view", "level", "level_index", "combination", "history", "gains", "label",
              "n_tied", "all_zero")
BLOCK_ROWS = 2048  # samples-file rows read at a time when writing shards
SPLIT_UNITS = {"view": "(room, view)", "room": "room", "sample": "sample"}


def _stream(name: str) -> int:
    return zlib.crc32(name.encode())


class DatasetError(ValueError):
    """The samples cannot make a dataset (a class is missing, rooms disagree, ...)."""


# --------------------------------------------------------------------------- #
# Gather
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Pool:
    """Every usable sample of the training rooms (light arrays only, in memory).

    Order: rooms in ``rooms`` order, then rows of each room's samples file.
    """

    rooms: tuple[str, ...]
    paths: tuple[Path, ...]
    """Each room's samples file."""
    room: np.ndarray
    """(M,) int16 index into ``rooms``."""
    row: np.ndarray
    """(M,) int64 row of the sample in its room's samples file."""
    arrays: dict[str, np.ndarray]
    """The samples file's per-sample light keys (``LIGHT_KEYS`` but ``all_zero``), (M, ...)."""
    n_views: int
    levels: tuple[float, ...]
    """Level value of each level index."""
    samples_hash: dict[str, str]
    """Each room's samples ``params_hash`` (provenance of the dataset's hash)."""
    all_zero_dropped: dict[str, int] = field(default_factory=dict)
    settings: dict = field(default_factory=lambda: dict(design.of({})))
    """The rooms' design settings (``nbv.common.design``): the same in every room."""

    @property
    def label(self) -> np.ndarray:
        return self.arrays["label"]

    def __len__(self) -> int:
        return len(self.row)


def gather(samples_dir: str | Path, rooms: Sequence[str],
           exclude_rooms: Sequence[str] = (), expect: dict | None = None) -> Pool:
    """Read the training rooms' samples (light keys), dropping ``all_zero`` samples.

    Raises ConfigError if a room is also in ``exclude_rooms`` (the exploration
    rooms), SamplesError naming the file for a missing or unreadable samples file or
    one made with design settings other than ``expect`` (``nbv.common.design``; None: the
    first room's), DatasetError if the rooms disagree on the number of views or on
    the levels.
    """
    held_out = sorted(set(rooms) & set(exclude_rooms))
    if held_out:
        raise ConfigError(f"dataset.train_rooms: {held_out[0]!r} is also an exploration "
                          "room; held-out rooms never enter the dataset")
    paths, parts, dropped, hashes = [], [], {}, {}
    n_views, levels = None, {}
    for r, name in enumerate(rooms):
        path = Path(samples_dir) / name / SAMPLES_FILE
        arrays, attrs = read_samples(path, LIGHT_KEYS, expect)
        if expect is None:
            expect = design.of(attrs)
        if str(attrs.get("room", name)) != name:
            raise DatasetError(f"{path}: holds room {attrs.get('room')!r}, expected {name!r}")
        nv = int(attrs["n_views"])
        if n_views is not None and nv != n_views:
            raise DatasetError(f"{path}: {nv} views, other rooms have {n_views}")
        n_views = nv
        for li in np.unique(arrays["level_index"]).tolist():
            values = np.unique(arrays["level"][arrays["level_index"] == li])
            lv = round(float(values[0]), 6)
            if len(values) > 1 or levels.setdefault(li, lv) != lv:
                raise DatasetError(f"{path}: level index {li} is level(s) {values.tolist()} "
                                   f"here, {levels.get(li)} in an earlier room")
        keep = ~arrays.pop("all_zero")
        dropped[name] = int((~keep).sum())
        rows = np.flatnonzero(keep)
        parts.append(({k: v[rows] for k, v in arrays.items()}, rows, r))
        paths.append(path)
        hashes[name] = str(attrs.get("params_hash", ""))
    if sorted(levels) != list(range(len(levels))):
        raise DatasetError(f"{samples_dir}: level indices {sorted(levels)} are not 0..n-1")
    cat = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    return Pool(rooms=tuple(rooms), paths=tuple(paths),
                room=np.concatenate([np.full(len(p[1]), p[2], np.int16) for p in parts]),
                row=np.concatenate([p[1] for p in parts]).astype(np.int64), arrays=cat,
                n_views=int(n_views), levels=tuple(levels[i] for i in range(len(levels))),
                samples_hash=hashes, all_zero_dropped=dropped, settings=dict(expect))


# --------------------------------------------------------------------------- #
# Balance and split
# --------------------------------------------------------------------------- #
def balance(labels: np.ndarray, seed: int, cap_per_class: int | None = None,
            stream: Sequence[int] = ()) -> np.ndarray:
    """Sorted indices of a class-balanced subset: every class down-sampled to the rarest.

    Class c draws its n = min(rarest count, cap) samples without replacement with
    ``default_rng([seed, crc32('dataset/balance'), *stream, c])``. Raises DatasetError
    naming an empty class.
    """
    labels = np.asarray(labels)
    counts = np.bincount(labels.astype(np.int64), minlength=4)[:4]
    if counts.min() == 0:
        raise DatasetError(f"no sample of class {DIRECTIONS[int(counts.argmin())]!r} "
                           f"(counts {dict(zip(DIRECTIONS, counts.tolist()))}): cannot balance")
    n = int(counts.min() if cap_per_class is None else min(counts.min(), cap_per_class))
    return draw_balanced(labels, n, seed, "dataset/balance", stream)


def draw_balanced(labels: np.ndarray, n: int, seed: int, name: str, stream: Sequence[int]) -> np.ndarray:
    """Sorted indices of ``n`` samples of every class, class c drawn without replacement
    with ``default_rng([seed, crc32(name), *stream, c])``."""
    chosen = []
    for c in range(4):
        rng = np.random.default_rng([seed, _stream(name), *stream, c])
        chosen.append(rng.choice(np.flatnonzero(labels == c), size=n, replace=False))
    return np.sort(np.concatenate(chosen))


def split_counts(n: int, fractions: Sequence[float]) -> tuple[int, int, int]:
    """(train, val, test) sizes of n items: val and test rounded half up, train the rest."""
    val = int(np.floor(n * fractions[1] + 0.5))
    test = int(np.floor(n * fractions[2] + 0.5))
    return n - val - test, val, test


def split_by_sample(labels: np.ndarray, indices: np.ndarray, fractions: Sequence[float],
                    seed: int) -> dict[str, np.ndarray]:
    """Cut each class of ``indices`` (a balanced subset) into train / val / test.

    Class c is permuted with ``default_rng([seed, crc32('dataset/split'), c])`` and cut
    by ``split_counts``: equal class counts give equal class counts in every split.
    Returns each split's sorted indices.
    """
    out = {s: [] for s in SPLITS}
    labels = np.asarray(labels)[indices]
    for c in range(4):
        members = indices[labels == c]
        rng = np.random.default_rng([seed, _stream("dataset/split"), c])
        members = members[rng.permutation(len(members))]
        n_tr, n_va, _ = split_counts(len(members), fractions)
        for s, part in zip(SPLITS, np.split(members, [n_tr, n_tr + n_va])):
            out[s].append(part)
    return {s: np.sort(np.concatenate(p)).astype(np.int64) for s, p in out.items()}


def assign_rooms(rooms: Sequence[str], fractions: Sequence[float],
                 seed: int) -> dict[str, tuple[str, ...]]:
    """Whole rooms to splits: a seeded permutation of the rooms cut by room counts.

    The rooms, in listed order, are permuted with ``default_rng([seed,
    crc32('dataset/rooms')])``; val gets round(R * f_val) rooms and test round(R * f_test)
    (each at least 1 when its fraction is > 0), train the rest (at least 1).
    """
    r = len(rooms)
    want = [0, *(max(1, int(np.floor(r * f + 0.5))) if f > 0 else 0 for f in fractions[1:])]
    want[0] = r - want[1] - want[2]
    if want[0] < 1:
        raise ConfigError(f"dataset.split_by: {r} rooms cannot fill train, val and test "
                          f"by room with fractions {list(fractions)}")
    rng = np.random.default_rng([seed, _stream("dataset/rooms")])
    order = [rooms[i] for i in rng.permutation(r)]
    cuts = np.cumsum(want)[:-1]
    return {s: tuple(sorted(part, key=list(rooms).index))
            for s, part in zip(SPLITS, np.split(np.array(order, dtype=object), cuts))}


def _balance_each(pool: Pool, members: dict[str, np.ndarray], fractions: Sequence[float],
                  seed: int, cap_per_class: int | None, units: dict[str, str]
                  ) -> dict[str, np.ndarray]:
    """Balance each split's candidate pool indices on its own.

    Split s keeps, per class, its own rarest class count, capped at
    round(cap_per_class * f_s) when a cap is given (``balance`` with stream = the
    split's index). ``units`` names each split's units in an error.
    """
    out = {}
    for si, (s, f) in enumerate(zip(SPLITS, fractions)):
        m = members[s]
        if not len(m):
            out[s] = m.astype(np.int64)
            continue
        cap = None if cap_per_class is None else max(1, int(np.floor(cap_per_class * f + 0.5)))
        try:
            sel = balance(pool.label[m], seed, cap, stream=(si,))
        except DatasetError as exc:
            raise DatasetError(f"split {s!r} ({units[s]}): {exc}") from None
        out[s] = m[sel]
    return out


def split_by_room(pool: Pool, fractions: Sequence[float], seed: int,
                  cap_per_class: int | None = None) -> tuple[dict[str, np.ndarray],
                                                             dict[str, tuple[str, ...]]]:
    """Rooms to splits (``assign_rooms``), then each split balanced on its own
    (``_balance_each``). Returns (indices per split, rooms per split)."""
    rooms = assign_rooms(pool.rooms, fractions, seed)
    members = {s: np.flatnonzero(np.isin(pool.room, [pool.rooms.index(r) for r in rooms[s]]))
               for s in SPLITS}
    units = {s: f"rooms {list(rooms[s])}" for s in SPLITS}
    return _balance_each(pool, members, fractions, seed, cap_per_class, units), rooms


def assign_views(pool: Pool, fractions: Sequence[float], seed: int) -> np.ndarray:
    """(M,) int8 split index (0 train, 1 val, 2 test) of every pool sample, by view.

    Room by room, the room's distinct views (sorted) are permuted with
    ``default_rng([seed, crc32('dataset/views'), crc32(room)])`` and cut by
    ``split_counts``: every split gets its share of every room's views, and every
    sample of one (room, view) lands in the same split.
    """
    return assign_view_units(pool.room, pool.arrays["view"], pool.rooms, fractions, seed)


def assign_view_units(room: np.ndarray, view: np.ndarray, rooms: Sequence[str],
                       fractions: Sequence[float], seed: int) -> np.ndarray:
    """``assign_views`` of samples given by their room indices and views."""
    which = np.full(len(room), -1, np.int8)
    for r, name in enumerate(rooms):
        in_room = room == r
        views = np.unique(view[in_room])
        rng = np.random.default_rng([seed, _stream("dataset/views"), _stream(name)])
        views = views[rng.permutation(len(views))]
        n_tr, n_va, _ = split_counts(len(views), fractions)
        for si, part in enumerate(np.split(views, [n_tr, n_tr + n_va])):
            which[in_room & np.isin(view, part)] = si
    return which


def split_by_view(pool: Pool, fractions: Sequence[float], seed: int,
                  cap_per_class: int | None = None) -> tuple[dict[str, np.ndarray],
                                                             dict[str, tuple[str, ...]]]:
    """(room, view) units to splits (``assign_views``), then each split balanced on its
    own (``_balance_each``). Returns (indices per split, rooms per split)."""
    which = assign_views(pool, fractions, seed)
    members = {s: np.flatnonzero(which == si) for si, s in enumerate(SPLITS)}
    units = {s: f"{len(_units(pool, members[s]))} (room, view) units" for s in SPLITS}
    splits = _balance_each(pool, members, fractions, seed, cap_per_class, units)
    return splits, _rooms_of(pool, splits)


def _units(pool: Pool, indices: np.ndarray) -> set[tuple[int, int]]:
    """The distinct (room index, view) pairs of some pool samples."""
    return set(zip(pool.room[indices].tolist(), pool.arrays["view"][indices].tolist()))


def _rooms_of(pool: Pool, splits: dict[str, np.ndarray]) -> dict[str, tuple[str, ...]]:
    return {s: tuple(r for i, r in enumerate(pool.rooms) if (pool.room[v] == i).any())
            for s, v in splits.items()}


def shared_units(pool: Pool, splits: dict[str, np.ndarray]) -> dict[str, int]:
    """How many (room, view) units and rooms two splits share (0 = no leak):
    ``{"views_train_val": .., "views_train_test": .., "views_val_test": .., "rooms_...": ..}``."""
    views = {s: _units(pool, splits[s]) for s in SPLITS}
    rooms = {s: {r for r, _ in views[s]} for s in SPLITS}
    out = {}
    for what, sets in (("views", views), ("rooms", rooms)):
        for i, a in enumerate(SPLITS):
            for b in SPLITS[i + 1:]:
                out[f"{what}_{a}_{b}"] = len(sets[a] & sets[b])
    return out


def make_splits(pool: Pool, cfg: DatasetConfig, seed: int) -> tuple[dict[str, np.ndarray],
                                                                      dict[str, tuple[str, ...]]]:
    """Balanced splits as configured: (sorted pool indices per split, rooms per split)."""
    if cfg.split_by == "room":
        return split_by_room(pool, cfg.fractions, seed, cfg.cap_per_class)
    if cfg.split_by == "view":
        return split_by_view(pool, cfg.fractions, seed, cfg.cap_per_class)
    idx = balance(pool.label, seed, cfg.cap_per_class)
    splits = split_by_sample(pool.label, idx, cfg.fractions, seed)
    return splits, _rooms_of(pool, splits)


def held_out_pool(samples_dir: str | Path, rooms: Sequence[str], dataset_rooms: Sequence[str],
                  seed: int, cap_per_class: int | None = None,
                  expect: dict | None = None) -> tuple[Pool, np.ndarray]:
    """The samples of rooms that never entered the dataset, balanced like a split.

    ``gather`` of ``rooms`` (all-zero samples dropped; design settings ``expect``)
    refusing any room of
    ``dataset_rooms``, then every class down-sampled to the rarest over all of them
    (capped at ``cap_per_class``) with ``balance`` on its own stream
    (``dataset/held_out``). Returns (pool, sorted balanced pool indices).
    """
    both = sorted(set(rooms) & set(dataset_rooms))
    if both:
        raise ConfigError(f"evaluate.unseen_rooms: {both[0]!r} is a training room "
                          "(dataset.train_rooms); unseen rooms never enter the dataset")
    pool = gather(samples_dir, rooms, expect=expect)
    try:
        idx = balance(pool.label, seed, cap_per_class, stream=(_stream("dataset/held_out"),))
    except DatasetError as exc:
        raise DatasetError(f"unseen rooms {list(rooms)}: {exc}") from None
    return pool, idx


# --------------------------------------------------------------------------- #
# Write
# --------------------------------------------------------------------------- #
def params_hash(cfg: DatasetConfig, seed: int, depth_max_m: float,
                samples_hash: dict[str, str]) -> str:
    """Short hash of everything the dataset's content depends on."""
    blob = json.dumps({"dataset": dataclasses.asdict(cfg), "seed": seed,
                       "depth_max_m": depth_max_m, "samples": samples_hash},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class _SplitWriter:
    """Buffers one split's samples in order and writes a shard every ``shard_size``."""

    def __init__(self, out_dir: Path, split: str, total: int, cfg: DatasetConfig, attrs: dict,
                 keys=tuple(SCHEMA)):
        self.dir, self.split, self.cfg, self.attrs = out_dir / split, split, cfg, attrs
        self.keys = keys
        self.n_shards = -(-total // cfg.shard_size)
        self.parts: list[dict[str, np.ndarray]] = []
        self.buffered = 0
        self.paths: list[Path] = []

    def add(self, part: dict[str, np.ndarray]) -> None:
        if len(part["label"]):
            self.parts.append(part)
            self.buffered += len(part["label"])
        while self.buffered >= self.cfg.shard_size:
            self._flush(self.cfg.shard_size)

    def close(self) -> None:
        if self.buffered:
            self._flush(self.buffered)
        assert len(self.paths) == self.n_shards, (self.split, len(self.paths), self.n_shards)

    def _flush(self, n: int) -> None:
        cat = {k: np.concatenate([p[k] for p in self.parts]) for k in self.keys}
        rest = {k: v[n:] for k, v in cat.items()}
        self.parts, self.buffered = ([rest] if len(rest["label"]) else []), len(rest["label"])
        path = self.dir / f"shard_{len(self.paths):05d}.h5"
        write_shard(path, {k: v[:n] for k, v in cat.items()},
                    {**self.attrs, "split": self.split, "shard_index": len(self.paths),
                     "n_shards": self.n_shards}, compression=self.cfg.compression)
        self.paths.append(path)


def split_index(n: int, splits: dict[str, np.ndarray]) -> np.ndarray:
    """(n,) int8: the index in ``SPLITS`` of each pool sample's split, -1 for none."""
    which = np.full(n, -1, np.int8)
    for si, s in enumerate(SPLITS):
        which[splits[s]] = si
    return which


def shard_attrs(pool: Pool, cfg: DatasetConfig, seed: int, depth_max_m: float, phash: str,
                **extra) -> dict:
    """The attributes every shard of a dataset carries (``extra`` before the design
    settings, in this order: the order is part of the file's bytes)."""
    return {"rooms": list(pool.rooms), "levels": list(pool.levels), "n_views": pool.n_views,
            "depth_max_m": float(depth_max_m), "seed": int(seed), "params_hash": phash,
            "split_by": cfg.split_by, **extra, **design.recorded(pool.settings)}


def write_splits(out_dir: Path, cfg: DatasetConfig, attrs: dict, keys: Sequence[str],
                 totals: dict[str, int], parts, progress: bool = False) -> dict[str, list[str]]:
    """Write the (split, shard arrays) of ``parts``, in order, as each split's shards of
    ``cfg.shard_size`` samples (``totals``: the samples of each split); returns the shard
    files of each split, relative to ``out_dir``."""
    from tqdm import tqdm

    writers = {s: _SplitWriter(out_dir, s, totals[s], cfg, attrs, keys) for s in SPLITS}
    bar = tqdm(total=sum(totals.values()), desc="dataset: write shards", unit="sample",
               disable=not progress)
    for s, part in parts:
        writers[s].add(part)
        bar.update(len(part["label"]))
    bar.close()
    for w in writers.values():
        w.close()
    return {s: [str(p.relative_to(out_dir)) for p in w.paths] for s, w in writers.items()}


def write_dataset(pool: Pool, splits: dict[str, np.ndarray],
                  split_rooms: dict[str, tuple[str, ...]], out_dir: str | Path,
                  cfg: DatasetConfig, seed: int, depth_max_m: float,
                  progress: bool = False) -> dict:
    """Write ``out_dir/<split>/shard_NNNNN.h5`` and ``out_dir/manifest.json``.

    Shards hold each split's samples in pool order (room, then row in the room's
    samples file: view, level, combination); per-view depth is expanded per sample.
    Each room's samples file is read once, in blocks of ``BLOCK_ROWS`` rows. Returns
    the manifest.
    """
    out_dir = Path(out_dir)
    phash = params_hash(cfg, seed, depth_max_m, pool.samples_hash)
    which = split_index(len(pool), splits)
    parts = ((s, part) for r in range(len(pool.paths))
             for s, _, part in neighbourhood_parts(pool, r, which))
    shards = write_splits(out_dir, cfg, shard_attrs(pool, cfg, seed, depth_max_m, phash),
                          SCHEMA, {s: len(splits[s]) for s in SPLITS}, parts, progress)
    manifest = make_manifest(pool, splits, split_rooms, cfg, seed, phash, shards)
    write_json(out_dir / MANIFEST_FILE, manifest)
    return manifest


def row_blocks(path: Path, row: np.ndarray, selected: np.ndarray):
    """(the selected indices whose file rows fall in the block, the block's first row,
    the block's maps) for each block of ``BLOCK_ROWS`` rows of the samples or on-policy
    file ``path`` that holds a selected row (``row[i]``: the file row of index i); the
    file is read once, in row order."""
    rows = row[selected]
    for lo in range(0, int(rows.max()) + 1, BLOCK_ROWS):
        sel = selected[(rows >= lo) & (rows < lo + BLOCK_ROWS)]
        if not len(sel):
            continue
        hi = int(row[sel].max()) + 1
        yield sel, lo, read_rows(path, ("utility", "utility_map"), lo, hi)


def neighbourhood_parts(pool: Pool, r: int, which: np.ndarray):
    """(split, pool indices, shard arrays) of room ``r``'s selected samples, in blocks of
    ``BLOCK_ROWS`` rows of its samples file (each file read once)."""
    path = pool.paths[r]
    in_room = np.flatnonzero((pool.room == r) & (which >= 0))
    if not len(in_room):
        return
    views, _ = read_samples(path, ["depth", "scaled_depth"])
    for sel, lo, block in row_blocks(path, pool.row, in_room):
        for si, s in enumerate(SPLITS):
            mine = sel[which[sel] == si]
            if not len(mine):  # under split_by: room a room's samples are in one split
                continue
            local = pool.row[mine] - lo
            view = pool.arrays["view"][mine]
            part = {k: pool.arrays[k][mine] for k in
                    ("label", "gains", "n_tied", "view", "level", "level_index",
                     "combination", "history")}
            # INTER_AREA can round a full pixel to 1 + 1e-7: clip to the documented range.
            part.update(room=pool.room[mine], utility=np.clip(block["utility"][local], 0, 1),
                        utility_map=block["utility_map"][local],
                        depth=views["depth"][view], scaled_depth=views["scaled_depth"][view])
            yield s, mine, part


def class_counts(labels: np.ndarray) -> dict[str, int]:
    c = np.bincount(labels.astype(np.int64), minlength=4)
    return {"total": int(c.sum()), **{d: int(c[i]) for i, d in enumerate(DIRECTIONS)}}


def manifest_of(pool: Pool, labels: dict[str, np.ndarray],
                split_rooms: dict[str, tuple[str, ...]], n_views: dict[str, int],
                shared: dict[str, int], cfg: DatasetConfig, seed: int, phash: str,
                shards: dict[str, list[str]]) -> dict:
    """The dataset's summary (JSON that ``dvc metrics show`` reads; lists only where it
    need not: the shard files) from each split's labels, rooms, (room, view) units and
    the units shared between splits."""
    total = sum(len(v) for v in labels.values())
    return {
        "schema": SHARD_SCHEMA,
        "params_hash": phash,
        "seed": int(seed),
        "code_version": __version__,
        "split_by": cfg.split_by,
        # The unit that never appears in two splits ("sample": views are shared).
        "split_unit": SPLIT_UNITS[cfg.split_by],
        "n_samples": int(total),
        "counts": {s: class_counts(labels[s]) for s in SPLITS},
        "fractions": {s: round(len(labels[s]) / total, 6) if total else 0.0 for s in SPLITS},
        "gathered": {**class_counts(pool.label),
                     "all_zero_dropped": int(sum(pool.all_zero_dropped.values()))},
        # Comma-separated strings, not lists: ``dvc metrics show`` skips lists.
        "rooms": {s: ",".join(split_rooms[s]) for s in SPLITS},
        "n_rooms": {s: len(split_rooms[s]) for s in SPLITS},
        "n_views": n_views,
        # (room, view) units and rooms found in two splits: 0 unless split_by is sample.
        "shared": shared,
        "shards": shards,
        "samples_params_hash": dict(pool.samples_hash),
    }


def make_manifest(pool: Pool, splits: dict[str, np.ndarray],
                  split_rooms: dict[str, tuple[str, ...]], cfg: DatasetConfig, seed: int,
                  phash: str, shards: dict[str, list[str]]) -> dict:
    """``manifest_of`` the neighbourhood dataset's splits."""
    return manifest_of(pool, {s: pool.label[splits[s]] for s in SPLITS}, split_rooms,
                       {s: len(_units(pool, splits[s])) for s in SPLITS},
                       shared_units(pool, splits), cfg, seed, phash, shards)


def build_dataset(samples_dir: str | Path, out_dir: str | Path, cfg: DatasetConfig, seed: int,
                  depth_max_m: float, exclude_rooms: Sequence[str] = (),
                  progress: bool = False, expect: dict | None = None) -> dict:
    """gather (design settings ``expect``) -> balance/split -> write; returns the manifest."""
    pool = gather(samples_dir, cfg.train_rooms, exclude_rooms, expect)
    splits, rooms = make_splits(pool, cfg, seed)
    return write_dataset(pool, splits, rooms, out_dir, cfg, seed, depth_max_m, progress)
