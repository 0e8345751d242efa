"""The dataset mixed with on-policy samples (docs/method.md, on-policy rounds): the
training rooms' neighbourhood samples (``nbv.learn.dataset``) and the states an
on-policy aggregate holds (``nbv.explore.onpolicy``, files of ``nbv.learn.onpolicyfile``),
split by the same units, balanced per split and mixed at ``onpolicy.share``.

Pure library code (no DVC): ``stages/dataset_onpolicy.py`` is its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from nbv.common import design
from nbv.common.config import ConfigError
from nbv.common.config import Dataset as DatasetConfig
from nbv.common.io import write_json
from nbv.common.names import DIRECTIONS
from nbv.history.samplefile import MAX_HISTORY, read_samples
from nbv.learn.dataset import (
    MANIFEST_FILE,
    DatasetError,
    Pool,
    assign_rooms,
    assign_view_units,
    class_counts,
    draw_balanced,
    gather,
    manifest_of,
    neighbourhood_parts,
    params_hash,
    row_blocks,
    shard_attrs,
    split_index,
    write_splits,
)
from nbv.learn.inputs import find_shards
from nbv.learn.onpolicyfile import VALUE_KEYS, read_onpolicy, read_rounds
from nbv.learn.shards import (
    ONPOLICY_FIELDS,
    SCHEMA,
    SPLITS,
    VALUE_FIELDS,
    load_shards,
    shard_keys,
)

ONPOLICY_LIGHT = ("view", "visited", "n_visited", "policy", "start", "step", "gains", "label",
                  "n_tied", "all_zero")


def relabel_by_value(arrays: dict[str, np.ndarray], keep: bool) -> np.ndarray:
    """The ``all_zero`` flags of an on-policy file's arrays once values count: with
    ``keep``, an all-zero state with a positive best value is no longer all zero, and
    its ``label`` and ``n_tied`` (changed in place) become its best value's."""
    flags = arrays["all_zero"].copy()
    if not keep:
        return flags
    v = arrays["values"]
    best = v.max(axis=1)
    rescued = flags & (best > 0)
    if rescued.any():
        arrays["label"][rescued] = v[rescued].argmax(axis=1)
        arrays["n_tied"][rescued] = (v[rescued] == best[rescued, None]).sum(axis=1)
        flags[rescued] = False
    return flags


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
                    exclude_rooms: Sequence[str] = (), expect: dict | None = None,
                    all_zero: str = "drop") -> OnpolicyPool:
    """Read an on-policy aggregate (``rounds.json`` and its files, ``nbv.explore.onpolicy``),
    dropping ``all_zero`` states and states an earlier round already holds (the same
    room, view and visited set: the same sample). Files with values (rounds made with
    ``train.value_horizon``) give the pool their ``values`` too; ``all_zero="by_value"``
    (``train.target: value``) keeps an all-zero state whose best value is positive,
    labelled by its best value (ties: the first; ``n_tied`` counted on the values).

    Raises ConfigError naming ``onpolicy.rooms`` for a room of ``exclude_rooms`` (the
    exploration and unseen rooms) or outside ``rooms`` (the training rooms),
    OnpolicyError naming the file for an unreadable file, DatasetError when a file
    disagrees with the dataset (views, room, round) or was made with design settings
    other than ``expect`` (``nbv.common.design``, naming the parameter; None: not checked).
    """
    folder = Path(folder)
    meta = read_rounds(folder)
    paths, parts, policies, rounds, hashes = [], [], [], [], {}
    seen: set[tuple[int, int, bytes]] = set()
    zero = dup = 0
    valued: set[int | None] = set()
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
            valued.add(attrs.get("value_horizon"))
            if len(valued) > 1:
                raise DatasetError(f"{path}: the aggregate mixes rounds made with other "
                                   f"train.value_horizon values ({sorted(map(str, valued))}; "
                                   "rerun the onpolicy stages)")
            if "value_horizon" in attrs:
                arrays["values"] = read_onpolicy(path, ["values"])[0]["values"]
                arrays["all_zero"] = relabel_by_value(arrays, all_zero == "by_value")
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
            light = {k: arrays[k][keep] for k in (*ONPOLICY_LIGHT, *VALUE_KEYS)
                     if k in arrays and k != "all_zero"}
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


def mixed_splits(pool: Pool, opool: OnpolicyPool, cfg: DatasetConfig, share: float, seed: int,
                 aggregate: str = "balanced"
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
    ``aggregate: all`` (``onpolicy.aggregate``, DAgger's aggregate) keeps every sample of
    both pools in its split instead (``share`` weighs them in training:
    ``sampling_weights``). Returns (neighbourhood pool indices, on-policy pool indices)
    per split.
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
        both = assign_view_units(np.concatenate([pool.room, opool.room]),
                                  np.concatenate([pool.arrays["view"], opool.arrays["view"]]),
                                  pool.rooms, cfg.fractions, seed)
        which_n, which_p = both[:len(pool)], both[len(pool):]
    out_n, out_p = {}, {}
    for si, (s, f) in enumerate(zip(SPLITS, cfg.fractions)):
        m_n, m_p = np.flatnonzero(which_n == si), np.flatnonzero(which_p == si)
        if aggregate == "all":
            out_n[s], out_p[s] = m_n, m_p
            continue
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
        out_n[s] = m_n[draw_balanced(ln, k_n, seed, "dataset/balance", (si,))]
        out_p[s] = m_p[draw_balanced(lp, k_p, seed, "dataset/balance_onpolicy", (si,))]
    return out_n, out_p


def sampling_weights(source: np.ndarray, label: np.ndarray, share: float) -> np.ndarray:
    """(N,) float64 probabilities of drawing each sample of an aggregated split
    (``onpolicy.aggregate: all``): every class weighs 1/4 (1/k over the k classes present);
    within a class the on-policy samples (``source`` 1) weigh ``share`` of it and the
    neighbourhood ones (``source`` 0) the rest, each sample of a group alike. A group that
    is empty in a class gives its weight to the other."""
    source, label = np.asarray(source), np.asarray(label).astype(np.int64)
    w = np.zeros(len(label), np.float64)
    classes = [c for c in range(4) if (label == c).any()]
    for c in classes:
        groups = [(label == c) & (source == 0), (label == c) & (source == 1)]
        mass = [1.0 - share, share]
        n = [int(g.sum()) for g in groups]
        if not n[0] or not mass[0]:
            mass = [0.0, 1.0] if n[1] else [1.0, 0.0]
        elif not n[1] or not mass[1]:
            mass = [1.0, 0.0]
        for g, k, m in zip(groups, n, mass):
            if k:
                w[g] = m / k / len(classes)
    return w / w.sum() if len(w) else w


def split_values(dataset_dir: str | Path, split: str) -> np.ndarray | None:
    """(N, 4) float32 ``values`` of a mixed dataset's split (NaN rows: none), in the
    shards' sample order; None when its shards hold no values."""
    paths = find_shards(dataset_dir, split)
    if not paths or "values" not in shard_keys(paths[0]):
        return None
    return load_shards(paths, ["values"])[0]["values"]


def split_sampling_weights(dataset_dir: str | Path, split: str, share: float) -> np.ndarray:
    """``sampling_weights`` of a mixed dataset's split, in the shards' sample order."""
    arrays, _ = load_shards(find_shards(dataset_dir, split), ["source", "label"])
    return sampling_weights(arrays["source"], arrays["label"], share)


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
    for sel, lo, block in row_blocks(path, opool.row, in_file):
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
            if "values" in opool.arrays:
                part["values"] = opool.arrays["values"][mine]
            yield s, part


def write_mixed_dataset(pool: Pool, opool: OnpolicyPool, splits_n: dict[str, np.ndarray],
                        splits_p: dict[str, np.ndarray], out_dir: str | Path,
                        cfg: DatasetConfig, share: float, seed: int, depth_max_m: float,
                        progress: bool = False, aggregate: str = "balanced") -> dict:
    """``write_dataset`` of both pools' selected samples, with the on-policy arrays
    (``nbv.learn.shards.ONPOLICY_FIELDS``) in every shard. A split's samples are stored room by
    room (the dataset's order): the neighbourhood samples (row order), then the
    on-policy ones (file order, row order). Returns the manifest."""
    out_dir = Path(out_dir)
    hashes = {**pool.samples_hash, **{f"onpolicy/{k}": v for k, v in opool.hashes.items()},
              "onpolicy/share": repr(float(share)),
              **({"onpolicy/aggregate": aggregate} if aggregate != "balanced" else {})}
    phash = params_hash(cfg, seed, depth_max_m, hashes)
    attrs = shard_attrs(pool, cfg, seed, depth_max_m, phash, policies=list(opool.policies))
    which_n, which_p = split_index(len(pool), splits_n), split_index(len(opool), splits_p)

    valued = "values" in opool.arrays

    def parts():
        for r in range(len(pool.paths)):
            for s, mine, part in neighbourhood_parts(pool, r, which_n):
                extra = _neighbourhood_extra(pool, mine)
                if valued:  # a neighbourhood sample has no values
                    extra["values"] = np.full((len(mine), 4), np.nan, np.float32)
                yield s, {**part, **extra}
            files = [fi for fi in range(len(opool.paths))
                     if (opool.room[opool.file == fi] == r).any()]
            views_n = read_samples(pool.paths[r], ["depth", "scaled_depth"])[0] if files else None
            for fi in files:
                yield from _onpolicy_parts(opool, fi, which_p, views_n)

    totals = {s: len(splits_n[s]) + len(splits_p[s]) for s in SPLITS}
    keys = (*SCHEMA, *ONPOLICY_FIELDS, *(VALUE_FIELDS if valued else ()))
    shards = write_splits(out_dir, cfg, attrs, keys, totals, parts(),
                          progress)
    manifest = make_mixed_manifest(pool, opool, splits_n, splits_p, cfg, share, seed, phash,
                                   shards)
    if aggregate != "balanced":
        manifest["onpolicy"]["aggregate"] = aggregate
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
    manifest = manifest_of(pool, labels, rooms, {s: len(units[s]) for s in SPLITS}, shared, cfg,
                           seed, phash, shards)
    manifest["onpolicy"] = {
        "share": float(share),
        "rounds": ",".join(opool.rounds),
        "policies": ",".join(opool.policies),
        "counts": {s: {"neighbourhood": int(len(splits_n[s])),
                       "onpolicy": int(len(splits_p[s])),
                       "share": round(len(splits_p[s]) / len(labels[s]), 6)
                       if len(labels[s]) else 0.0} for s in SPLITS},
        "gathered": {**class_counts(opool.label),
                     "all_zero_dropped": int(opool.all_zero_dropped),
                     "duplicates_dropped": int(opool.duplicates_dropped)},
        "params_hash": dict(opool.hashes),
    }
    return manifest


def build_mixed_dataset(samples_dir: str | Path, onpolicy_dir: str | Path,
                        out_dir: str | Path, cfg: DatasetConfig, share: float, seed: int,
                        depth_max_m: float, exclude_rooms: Sequence[str] = (),
                        progress: bool = False, expect: dict | None = None,
                        aggregate: str = "balanced", all_zero: str = "drop") -> dict:
    """The dataset of the training rooms' neighbourhood samples mixed with an on-policy
    aggregate's samples (``onpolicy.share``): gather both -> ``mixed_splits`` -> write.
    ``exclude_rooms``: the exploration and unseen rooms, refused in either pool;
    ``expect``: the design settings both must have been made with (None: the first
    samples file's); ``aggregate``: ``onpolicy.aggregate`` (``mixed_splits``);
    ``all_zero``: ``gather_onpolicy``'s (``by_value`` for ``train.target: value``)."""
    pool = gather(samples_dir, cfg.train_rooms, exclude_rooms, expect)
    opool = gather_onpolicy(onpolicy_dir, pool.rooms, pool.n_views, exclude_rooms,
                            pool.settings, all_zero)
    splits_n, splits_p = mixed_splits(pool, opool, cfg, share, seed, aggregate)
    return write_mixed_dataset(pool, opool, splits_n, splits_p, out_dir, cfg, share, seed,
                               depth_max_m, progress, aggregate)
