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
4. ``write_dataset``: HDF5 shards per split (``nbv.shards``) and a manifest.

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

from . import __version__, design
from .config import ConfigError
from .config import Dataset as DatasetConfig
from .io import write_json
from .names import DIRECTIONS
from .onpolicyfile import read_onpolicy, read_rounds
from .samplefile import MAX_HISTORY, SAMPLES_FILE, read_rows, read_samples
from .shards import ONPOLICY_FIELDS, SCHEMA, SHARD_SCHEMA, SPLITS, write_shard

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
    """The rooms' design settings (``nbv.design``): the same in every room."""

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
    one made with design settings other than ``expect`` (``nbv.design``; None: the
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
    return _draw(labels, n, seed, "dataset/balance", stream)


def _draw(labels: np.ndarray, n: int, seed: int, name: str, stream: Sequence[int]) -> np.ndarray:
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
    return _assign_view_units(pool.room, pool.arrays["view"], pool.rooms, fractions, seed)


def _assign_view_units(room: np.ndarray, view: np.ndarray, rooms: Sequence[str],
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
    from tqdm import tqdm

    out_dir = Path(out_dir)
    phash = params_hash(cfg, seed, depth_max_m, pool.samples_hash)
    attrs = {"rooms": list(pool.rooms), "levels": list(pool.levels), "n_views": pool.n_views,
             "depth_max_m": float(depth_max_m), "seed": int(seed), "params_hash": phash,
             "split_by": cfg.split_by, **design.recorded(pool.settings)}
    writers = {s: _SplitWriter(out_dir, s, len(splits[s]), cfg, attrs) for s in SPLITS}
    # Pool index of each selected sample -> its split, room by room.
    which = np.full(len(pool), -1, np.int8)
    for si, s in enumerate(SPLITS):
        which[splits[s]] = si
    total = int((which >= 0).sum())
    bar = tqdm(total=total, desc="dataset: write shards", unit="sample", disable=not progress)
    for r in range(len(pool.paths)):
        for s, _, part in _neighbourhood_parts(pool, r, which):
            writers[s].add(part)
            bar.update(len(part["label"]))
    bar.close()
    for w in writers.values():
        w.close()
    manifest = make_manifest(pool, splits, split_rooms, cfg, seed, phash,
                             {s: [str(p.relative_to(out_dir)) for p in w.paths]
                              for s, w in writers.items()})
    write_json(out_dir / MANIFEST_FILE, manifest)
    return manifest


def _neighbourhood_parts(pool: Pool, r: int, which: np.ndarray):
    """(split, pool indices, shard arrays) of room ``r``'s selected samples, in blocks of
    ``BLOCK_ROWS`` rows of its samples file (each file read once)."""
    path = pool.paths[r]
    in_room = np.flatnonzero((pool.room == r) & (which >= 0))
    if not len(in_room):
        return
    views, _ = read_samples(path, ["depth", "scaled_depth"])
    rows = pool.row[in_room]
    for lo in range(0, int(rows.max()) + 1, BLOCK_ROWS):
        sel = in_room[(rows >= lo) & (rows < lo + BLOCK_ROWS)]
        if not len(sel):
            continue
        hi = int(pool.row[sel].max()) + 1
        block = read_rows(path, ("utility", "utility_map"), lo, hi)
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


def _class_counts(labels: np.ndarray) -> dict[str, int]:
    c = np.bincount(labels.astype(np.int64), minlength=4)
    return {"total": int(c.sum()), **{d: int(c[i]) for i, d in enumerate(DIRECTIONS)}}


def make_manifest(pool: Pool, splits: dict[str, np.ndarray],
                  split_rooms: dict[str, tuple[str, ...]], cfg: DatasetConfig, seed: int,
                  phash: str, shards: dict[str, list[str]]) -> dict:
    """The dataset's summary (JSON that ``dvc metrics show`` reads; lists only where
    it need not: the shard files)."""
    total = sum(len(v) for v in splits.values())
    return {
        "schema": SHARD_SCHEMA,
        "params_hash": phash,
        "seed": int(seed),
        "code_version": __version__,
        "split_by": cfg.split_by,
        # The unit that never appears in two splits ("sample": views are shared).
        "split_unit": SPLIT_UNITS[cfg.split_by],
        "n_samples": int(total),
        "counts": {s: _class_counts(pool.label[splits[s]]) for s in SPLITS},
        "fractions": {s: round(len(splits[s]) / total, 6) if total else 0.0 for s in SPLITS},
        "gathered": {**_class_counts(pool.label),
                     "all_zero_dropped": int(sum(pool.all_zero_dropped.values()))},
        # Comma-separated strings, not lists: ``dvc metrics show`` skips lists.
        "rooms": {s: ",".join(split_rooms[s]) for s in SPLITS},
        "n_rooms": {s: len(split_rooms[s]) for s in SPLITS},
        "n_views": {s: len(_units(pool, splits[s])) for s in SPLITS},
        # (room, view) units and rooms found in two splits: 0 unless split_by is sample.
        "shared": shared_units(pool, splits),
        "shards": shards,
        "samples_params_hash": dict(pool.samples_hash),
    }


def build_dataset(samples_dir: str | Path, out_dir: str | Path, cfg: DatasetConfig, seed: int,
                  depth_max_m: float, exclude_rooms: Sequence[str] = (),
                  progress: bool = False, expect: dict | None = None) -> dict:
    """gather (design settings ``expect``) -> balance/split -> write; returns the manifest."""
    pool = gather(samples_dir, cfg.train_rooms, exclude_rooms, expect)
    splits, rooms = make_splits(pool, cfg, seed)
    return write_dataset(pool, splits, rooms, out_dir, cfg, seed, depth_max_m, progress)


# --------------------------------------------------------------------------- #
# Mixed with on-policy samples (nbv.onpolicy)
# --------------------------------------------------------------------------- #
ONPOLICY_LIGHT = ("view", "visited", "n_visited", "policy", "start", "step", "gains", "label",
                  "n_tied", "all_zero")


@dataclass(frozen=True)
class OnpolicyPool:
    """Every usable on-policy sample of an aggregate (light arrays only, in memory).

    Order: rounds in order, then rooms in the dataset's order, then rows of the file.
    """

    rooms: tuple[str, ...]
    """The dataset's rooms (``Pool.rooms``); ``room`` indexes it."""
    paths: tuple[Path, ...]
    """The on-policy files, in order."""
    file: np.ndarray
    """(M,) int16 index into ``paths``."""
    room: np.ndarray
    """(M,) int16 index into ``rooms``."""
    row: np.ndarray
    """(M,) int64 row of the sample in its file."""
    arrays: dict[str, np.ndarray]
    """The files' light keys (``ONPOLICY_LIGHT`` but ``all_zero``); ``policy`` indexes
    ``policies``."""
    policies: tuple[str, ...]
    """Every round's policies as ``<round>/<policy>``."""
    rounds: tuple[str, ...]
    hashes: dict[str, str]
    """Each file's ``params_hash``, by its path relative to the aggregate."""
    all_zero_dropped: int = 0
    duplicates_dropped: int = 0

    @property
    def label(self) -> np.ndarray:
        return self.arrays["label"]

    def __len__(self) -> int:
        return len(self.row)


def gather_onpolicy(folder: str | Path, rooms: Sequence[str], n_views: int,
                    exclude_rooms: Sequence[str] = (), expect: dict | None = None
                    ) -> OnpolicyPool:
    """Read an on-policy aggregate (``rounds.json`` and its files, ``nbv.onpolicy``),
    dropping ``all_zero`` states and states an earlier round already holds (the same
    room, view and visited set: the same sample).

    Raises ConfigError naming ``onpolicy.rooms`` for a room of ``exclude_rooms`` (the
    exploration and unseen rooms) or outside ``rooms`` (the training rooms),
    OnpolicyError naming the file for an unreadable file, DatasetError when a file
    disagrees with the dataset (views, room, round) or was made with design settings
    other than ``expect`` (``nbv.design``, naming the parameter; None: not checked).
    """
    folder = Path(folder)
    meta = read_rounds(folder)
    paths, parts, policies, rounds, hashes = [], [], [], [], {}
    seen: set[tuple[int, int, bytes]] = set()
    zero = dup = 0
    for entry in meta["rounds"]:
        rnd = str(entry["round"])
        offset = len(policies)
        policies += [f"{rnd}/{p}" for p in entry["policies"]]
        rounds.append(rnd)
        for room_name, rel in entry["files"].items():
            if room_name in exclude_rooms:
                raise ConfigError(f"onpolicy.rooms: {room_name!r} ({folder / rel}) is an "
                                  "exploration or unseen room; held-out rooms never enter "
                                  "the dataset")
            if room_name not in rooms:
                raise ConfigError(f"onpolicy.rooms: {room_name!r} ({folder / rel}) is not a "
                                  f"training room (dataset.train_rooms: {list(rooms)})")
        for room_name in [r for r in rooms if r in entry["files"]]:
            path = folder / entry["files"][room_name]
            arrays, attrs = read_onpolicy(path, ONPOLICY_LIGHT)
            for what, got, want in (("room", attrs.get("room"), room_name),
                                    ("round", attrs.get("round"), rnd),
                                    ("n_views", int(attrs.get("n_views", -1)), n_views)):
                if got != want:
                    raise DatasetError(f"{path}: {what} {got!r}, expected {want!r}")
            if expect is not None:
                diff = design.differences(design.of(attrs), expect)
                if diff:
                    raise DatasetError(f"{path}: made with other design settings ({diff[0]}; "
                                       "rerun the onpolicy stages)")
            r = list(rooms).index(room_name)
            keep = []
            for i in np.flatnonzero(~arrays["all_zero"]):
                key = (r, int(arrays["view"][i]), arrays["visited"][i].tobytes())
                if key in seen:
                    dup += 1
                    continue
                seen.add(key)
                keep.append(i)
            zero += int(arrays["all_zero"].sum())
            keep = np.asarray(keep, dtype=np.int64)
            light = {k: arrays[k][keep] for k in ONPOLICY_LIGHT if k != "all_zero"}
            light["policy"] = (light["policy"].astype(np.int64) + offset).astype(np.int8)
            parts.append((light, keep, r, len(paths)))
            paths.append(path)
            hashes[str(path.relative_to(folder))] = str(attrs.get("params_hash", ""))
    if not parts:
        raise DatasetError(f"{folder}: the on-policy aggregate holds no samples "
                           f"(rounds {rounds})")
    cat = {k: np.concatenate([p[0][k] for p in parts]) for k in parts[0][0]}
    return OnpolicyPool(
        rooms=tuple(rooms), paths=tuple(paths),
        file=np.concatenate([np.full(len(p[1]), p[3], np.int16) for p in parts]),
        room=np.concatenate([np.full(len(p[1]), p[2], np.int16) for p in parts]),
        row=np.concatenate([p[1] for p in parts]).astype(np.int64), arrays=cat,
        policies=tuple(policies), rounds=tuple(rounds), hashes=hashes,
        all_zero_dropped=zero, duplicates_dropped=dup)


def mix_counts(n_neighbourhood: np.ndarray, n_onpolicy: np.ndarray, share: float,
               cap: int | None = None) -> tuple[int, int]:
    """(k_N, k_P): samples per class drawn from the neighbourhood and on-policy pools of a
    split, whose per-class counts are given, so that k_P = round(share * T) (half up) and
    k_N = T - k_P with the largest T both pools allow (at most ``cap``). Raises
    DatasetError naming the empty class of a pool the share needs."""
    for name, counts, needed in (("neighbourhood", n_neighbourhood, share < 1),
                                 ("on-policy", n_onpolicy, share > 0)):
        counts = np.asarray(counts)
        if needed and counts.min() == 0:
            raise DatasetError(f"no {name} sample of class {DIRECTIONS[int(counts.argmin())]!r} "
                               f"(counts {dict(zip(DIRECTIONS, counts.tolist()))}): cannot "
                               f"mix at onpolicy.share {share}")
    m_n, m_p = int(np.min(n_neighbourhood)), int(np.min(n_onpolicy))
    if share <= 0:
        total = m_n
    elif share >= 1:
        total = m_p
    else:
        total = int(min(np.floor(m_n / (1 - share)), np.floor(m_p / share)))
    if cap is not None:
        total = min(total, cap)
    while total > 0:
        k_p = int(np.floor(share * total + 0.5))
        if k_p <= m_p and total - k_p <= m_n:
            return total - k_p, k_p
        total -= 1
    return 0, 0


def mixed_splits(pool: Pool, opool: OnpolicyPool, cfg: DatasetConfig, share: float, seed: int
                 ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Both pools' samples to splits, then each split balanced and mixed on its own.

    Units as without on-policy samples, over both pools: under ``split_by: view`` each
    room's views (those of either pool) are permuted and cut as ``assign_views`` does,
    so every sample of one (room, view), neighbourhood or on-policy, lands in one
    split; under ``room`` whole rooms (``assign_rooms``). ``sample`` is refused (it
    shares views between splits). In split s every class then gets k_N neighbourhood
    and k_P on-policy samples (``mix_counts``; the cap is round(cap_per_class * f_s)),
    drawn as ``balance`` draws: the neighbourhood with its stream, the on-policy pool
    with ``dataset/balance_onpolicy``. At share 0 the neighbourhood part is exactly the
    dataset without on-policy samples (when the on-policy views are among the pool's).
    Returns (neighbourhood pool indices, on-policy pool indices) per split.
    """
    if cfg.split_by == "sample":
        raise ConfigError("dataset.split_by: 'sample' shares views between splits; on-policy "
                          "samples are mixed only by view or by room")
    if cfg.split_by == "room":
        rooms = assign_rooms(pool.rooms, cfg.fractions, seed)
        sid = np.full(len(pool.rooms), -1, np.int8)
        for si, s in enumerate(SPLITS):
            sid[[pool.rooms.index(r) for r in rooms[s]]] = si
        which_n, which_p = sid[pool.room], sid[opool.room]
    else:
        both = _assign_view_units(np.concatenate([pool.room, opool.room]),
                                  np.concatenate([pool.arrays["view"], opool.arrays["view"]]),
                                  pool.rooms, cfg.fractions, seed)
        which_n, which_p = both[:len(pool)], both[len(pool):]
    out_n, out_p = {}, {}
    for si, (s, f) in enumerate(zip(SPLITS, cfg.fractions)):
        m_n, m_p = np.flatnonzero(which_n == si), np.flatnonzero(which_p == si)
        if not len(m_n) and not len(m_p):
            out_n[s] = out_p[s] = np.zeros(0, np.int64)
            continue
        cap = None if cfg.cap_per_class is None else max(1, int(np.floor(cfg.cap_per_class * f + 0.5)))
        ln, lp = pool.label[m_n], opool.label[m_p]
        try:
            k_n, k_p = mix_counts(np.bincount(ln.astype(np.int64), minlength=4)[:4],
                                  np.bincount(lp.astype(np.int64), minlength=4)[:4], share, cap)
        except DatasetError as exc:
            raise DatasetError(f"split {s!r}: {exc}") from None
        out_n[s] = m_n[_draw(ln, k_n, seed, "dataset/balance", (si,))]
        out_p[s] = m_p[_draw(lp, k_p, seed, "dataset/balance_onpolicy", (si,))]
    return out_n, out_p


def _neighbourhood_extra(pool: Pool, mine: np.ndarray) -> dict[str, np.ndarray]:
    """The on-policy arrays of neighbourhood samples: source 0, the view and its
    history as the visited mask, -1 for the run's provenance."""
    n = len(mine)
    view, hist = pool.arrays["view"][mine].astype(np.int64), pool.arrays["history"][mine]
    bits = np.zeros((n, pool.n_views), bool)
    bits[np.arange(n), view] = True
    r, c = np.nonzero(hist >= 0)
    bits[r, hist[r, c]] = True
    return {"source": np.zeros(n, np.int8),
            "visited": np.packbits(bits, axis=1, bitorder="little").reshape(n, -1),
            "n_visited": bits.sum(axis=1).astype(np.int16), "policy": np.full(n, -1, np.int8),
            "start": np.full(n, -1, np.int16), "step": np.full(n, -1, np.int16)}


def _onpolicy_parts(opool: OnpolicyPool, fi: int, which: np.ndarray, views_n: dict):
    """(split, shard arrays) of on-policy file ``fi``'s selected samples, in blocks."""
    path = opool.paths[fi]
    in_file = np.flatnonzero((opool.file == fi) & (which >= 0))
    if not len(in_file):
        return
    views, _ = read_onpolicy(path, ["depth", "scaled_depth"])
    for k in ("depth", "scaled_depth"):
        if not np.array_equal(views[k], views_n[k]):
            raise DatasetError(f"{path}: the views' {k} input differs from the room's samples "
                               "file (stale on-policy samples: rerun the onpolicy stages)")
    rows = opool.row[in_file]
    for lo in range(0, int(rows.max()) + 1, BLOCK_ROWS):
        sel = in_file[(rows >= lo) & (rows < lo + BLOCK_ROWS)]
        if not len(sel):
            continue
        hi = int(opool.row[sel].max()) + 1
        block = read_rows(path, ("utility", "utility_map"), lo, hi)
        for si, s in enumerate(SPLITS):
            mine = sel[which[sel] == si]
            n, local = len(mine), opool.row[mine] - lo
            view = opool.arrays["view"][mine]
            part = {k: opool.arrays[k][mine] for k in
                    ("label", "gains", "n_tied", "view", "visited", "n_visited", "policy",
                     "start", "step")}
            part.update(room=opool.room[mine], level=np.full(n, -1, np.float32),
                        level_index=np.full(n, -1, np.int8),
                        combination=np.full(n, -1, np.int16),
                        history=np.full((n, MAX_HISTORY), -1, np.int16),
                        source=np.ones(n, np.int8),
                        utility=np.clip(block["utility"][local], 0, 1),
                        utility_map=block["utility_map"][local],
                        depth=views["depth"][view], scaled_depth=views["scaled_depth"][view])
            yield s, part


def write_mixed_dataset(pool: Pool, opool: OnpolicyPool, splits_n: dict[str, np.ndarray],
                        splits_p: dict[str, np.ndarray], out_dir: str | Path,
                        cfg: DatasetConfig, share: float, seed: int, depth_max_m: float,
                        progress: bool = False) -> dict:
    """``write_dataset`` of both pools' selected samples, with the on-policy arrays
    (``nbv.shards.ONPOLICY_FIELDS``) in every shard. A split's samples are stored room by
    room (the dataset's order): the neighbourhood samples (row order), then the
    on-policy ones (file order, row order). Returns the manifest."""
    from tqdm import tqdm

    out_dir = Path(out_dir)
    hashes = {**pool.samples_hash, **{f"onpolicy/{k}": v for k, v in opool.hashes.items()},
              "onpolicy/share": repr(float(share))}
    phash = params_hash(cfg, seed, depth_max_m, hashes)
    attrs = {"rooms": list(pool.rooms), "levels": list(pool.levels), "n_views": pool.n_views,
             "depth_max_m": float(depth_max_m), "seed": int(seed), "params_hash": phash,
             "split_by": cfg.split_by, "policies": list(opool.policies),
             **design.recorded(pool.settings)}
    keys = (*SCHEMA, *ONPOLICY_FIELDS)
    total = {s: len(splits_n[s]) + len(splits_p[s]) for s in SPLITS}
    writers = {s: _SplitWriter(out_dir, s, total[s], cfg, attrs, keys) for s in SPLITS}
    which_n = np.full(len(pool), -1, np.int8)
    which_p = np.full(len(opool), -1, np.int8)
    for si, s in enumerate(SPLITS):
        which_n[splits_n[s]] = si
        which_p[splits_p[s]] = si
    bar = tqdm(total=sum(total.values()), desc="dataset: write shards", unit="sample",
               disable=not progress)
    for r in range(len(pool.paths)):
        for s, mine, part in _neighbourhood_parts(pool, r, which_n):
            writers[s].add({**part, **_neighbourhood_extra(pool, mine)})
            bar.update(len(mine))
        files = [fi for fi, p in enumerate(opool.paths) if (opool.room[opool.file == fi] == r).any()]
        views_n = read_samples(pool.paths[r], ["depth", "scaled_depth"])[0] if files else None
        for fi in files:
            for s, part in _onpolicy_parts(opool, fi, which_p, views_n):
                writers[s].add(part)
                bar.update(len(part["label"]))
    bar.close()
    for w in writers.values():
        w.close()
    shards = {s: [str(p.relative_to(out_dir)) for p in w.paths] for s, w in writers.items()}
    manifest = make_mixed_manifest(pool, opool, splits_n, splits_p, cfg, share, seed, phash,
                                   shards)
    write_json(out_dir / MANIFEST_FILE, manifest)
    return manifest


def make_mixed_manifest(pool: Pool, opool: OnpolicyPool, splits_n: dict[str, np.ndarray],
                        splits_p: dict[str, np.ndarray], cfg: DatasetConfig, share: float,
                        seed: int, phash: str, shards: dict[str, list[str]]) -> dict:
    """``make_manifest`` of a mixed dataset: counts, units and rooms over both pools, and
    an ``onpolicy`` section (share asked and got, per split and source, the rounds and
    policies, what the gather dropped)."""
    labels = {s: np.concatenate([pool.label[splits_n[s]], opool.label[splits_p[s]]])
              for s in SPLITS}
    units = {s: (set(zip(pool.room[splits_n[s]].tolist(), pool.arrays["view"][splits_n[s]].tolist()))
                 | set(zip(opool.room[splits_p[s]].tolist(),
                           opool.arrays["view"][splits_p[s]].tolist()))) for s in SPLITS}
    rooms = {s: tuple(r for i, r in enumerate(pool.rooms) if any(u[0] == i for u in units[s]))
             for s in SPLITS}
    shared = {}
    for what, sets in (("views", units), ("rooms", {s: {r for r, _ in units[s]} for s in SPLITS})):
        for i, a in enumerate(SPLITS):
            for b in SPLITS[i + 1:]:
                shared[f"{what}_{a}_{b}"] = len(sets[a] & sets[b])
    total = sum(len(v) for v in labels.values())
    return {
        "schema": SHARD_SCHEMA, "params_hash": phash, "seed": int(seed),
        "code_version": __version__, "split_by": cfg.split_by,
        "split_unit": SPLIT_UNITS[cfg.split_by], "n_samples": int(total),
        "counts": {s: _class_counts(labels[s]) for s in SPLITS},
        "fractions": {s: round(len(labels[s]) / total, 6) if total else 0.0 for s in SPLITS},
        "gathered": {**_class_counts(pool.label),
                     "all_zero_dropped": int(sum(pool.all_zero_dropped.values()))},
        "rooms": {s: ",".join(rooms[s]) for s in SPLITS},
        "n_rooms": {s: len(rooms[s]) for s in SPLITS},
        "n_views": {s: len(units[s]) for s in SPLITS},
        "shared": shared,
        "shards": shards,
        "samples_params_hash": dict(pool.samples_hash),
        "onpolicy": {
            "share": float(share),
            "rounds": ",".join(opool.rounds),
            "policies": ",".join(opool.policies),
            "counts": {s: {"neighbourhood": int(len(splits_n[s])),
                           "onpolicy": int(len(splits_p[s])),
                           "share": round(len(splits_p[s]) / len(labels[s]), 6)
                           if len(labels[s]) else 0.0} for s in SPLITS},
            "gathered": {**_class_counts(opool.label),
                         "all_zero_dropped": int(opool.all_zero_dropped),
                         "duplicates_dropped": int(opool.duplicates_dropped)},
            "params_hash": dict(opool.hashes),
        },
    }


def build_mixed_dataset(samples_dir: str | Path, onpolicy_dir: str | Path,
                        out_dir: str | Path, cfg: DatasetConfig, share: float, seed: int,
                        depth_max_m: float, exclude_rooms: Sequence[str] = (),
                        progress: bool = False, expect: dict | None = None) -> dict:
    """The dataset of the training rooms' neighbourhood samples mixed with an on-policy
    aggregate's samples (``onpolicy.share``): gather both -> ``mixed_splits`` -> write.
    ``exclude_rooms``: the exploration and unseen rooms, refused in either pool;
    ``expect``: the design settings both must have been made with (None: the first
    samples file's)."""
    pool = gather(samples_dir, cfg.train_rooms, exclude_rooms, expect)
    opool = gather_onpolicy(onpolicy_dir, pool.rooms, pool.n_views, exclude_rooms,
                            pool.settings)
    splits_n, splits_p = mixed_splits(pool, opool, cfg, share, seed)
    return write_mixed_dataset(pool, opool, splits_n, splits_p, out_dir, cfg, share, seed,
                               depth_max_m, progress)
