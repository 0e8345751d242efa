"""The dataset's HDF5 shards: schema, writer, reader, checks (docs/method.md section 8).

A shard holds N balanced samples of one split (train, val or test). The schema is
``SCHEMA`` (one entry per array: per-sample shape, dtype, unit, meaning) and
``ATTRS`` (file attributes, and ``DESIGN_ATTRS``: the design settings of
``nbv.common.design`` a shard records where they differ from their implied values);
``docs/dataset-schema.md`` renders them, and a test checks that every key and
attribute the writer emits is documented there. The shapes in ``SCHEMA`` are those of
the default settings; ``shapes(settings)`` gives them for any (the utility map follows
``samples.map_fov_deg`` / ``samples.map_step_deg``, the inputs ``samples.input_size``).

Storage: every array is chunked along the sample axis (``CHUNK_ROWS`` samples per
chunk), byte-shuffled, compressed (``gzip`` level ``GZIP_LEVEL`` by default; the
measurement behind the choice is in the docs) and Fletcher-32 checksummed, so a
flipped byte is an error, not a silently wrong sample. Files are written atomically.

``load_shards`` reads whole shards into memory (random reads from compressed chunks
are slow); ``nbv.learn.inputs.ShardDataset`` turns them into any model's input channels.
Importing this module needs h5py and numpy only.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable, Sequence

import h5py
import numpy as np

from nbv import __version__
from nbv.common import design
from nbv.common.h5 import Field, atomic_h5, filters, read_guard
from nbv.history.samplefile import INPUT_KEYS, MAX_HISTORY
from nbv.history.utility import INPUT_SIZE, MAP_H, MAP_W, MapGeometry

SHARD_SCHEMA = "nbv-shard/1"
SPLITS = ("train", "val", "test")
CHUNK_ROWS = 256
GZIP_LEVEL = 6


S = (INPUT_SIZE, INPUT_SIZE)
SCHEMA: dict[str, Field] = {
    "depth": Field(S, np.float32, "m",
                   "z-depth of the current view resized to 64 x 64 (``samples.input_size``) "
                   "with INTER_AREA; 0 = no return (pixels mixing returns and misses "
                   "average towards 0)"),
    "scaled_depth": Field(S, np.float32, "m",
                          "the view's depth resized into the box of the utility input its "
                          "frustum covers (the CNN2DScaled input), 0 outside"),
    "utility": Field(S, np.float32, "1",
                     "utility map resized to 64 x 64 with INTER_AREA, in [0, 1] (fraction "
                     "of unexplored rays)"),
    "utility_map": Field((MAP_H, MAP_W), np.uint8, "1",
                         "binary utility map, 1 = unexplored, row 0 = top (image up), "
                         "0.9 degree grid over 108 x 99 degrees (``samples.map_step_deg``, "
                         "``samples.map_fov_deg``)"),
    "label": Field((), np.int8, "class",
                   "OracleDepthK label (K = ``samples.lookahead``, 2 by default): 0 up, "
                   "1 down, 2 left, 3 right"),
    "gains": Field((4,), np.int32, "voxels",
                   "OracleDepthK gain per direction (up, down, left, right): voxels that "
                   "become occupied; -1 = no move that way"),
    "n_tied": Field((), np.int8, "count",
                    "number of directions sharing the best gain (1 = no tie); the label "
                    "is one of them, the first unless samples.tie_break is random"),
    "room": Field((), np.int16, "index", "room of the sample: index into attribute ``rooms``"),
    "view": Field((), np.int16, "id", "current view id on the sphere (0..n_views-1)"),
    "level": Field((), np.float32, "1", "reconstruction level in [0, 1]"),
    "level_index": Field((), np.int8, "index", "index of ``level`` in attribute ``levels``"),
    "combination": Field((), np.int16, "index",
                         "index of the neighbour combination at this view and level"),
    "history": Field((MAX_HISTORY,), np.int16, "id",
                     "neighbour view ids integrated with the view (the history), "
                     "-1 padded at the end"),
}

# Arrays of a dataset that mixes in on-policy samples (``nbv.explore.onpolicy``): present all
# together, in every shard of such a dataset, or not at all. ``visited`` is
# ceil(n_views / 8) bytes per sample (shape -1 here: ``shapes``).
ONPOLICY_FIELDS: dict[str, Field] = {
    "source": Field((), np.int8, "index",
                    "0 = a neighbourhood sample (the samples stage), 1 = an on-policy sample "
                    "(a state of a policy's run, nbv.explore.onpolicy)"),
    "visited": Field((-1,), np.uint8, "bits",
                     "the views integrated (the current view included) as a packed bit "
                     "mask: view v is bit v % 8 (least significant first) of byte v // 8"),
    "n_visited": Field((), np.int16, "count", "views the mask holds"),
    "policy": Field((), np.int8, "index",
                    "the run's policy: index into attribute ``policies``; -1 = neighbourhood"),
    "start": Field((), np.int16, "id", "the run's start view; -1 = neighbourhood"),
    "step": Field((), np.int16, "count",
                  "moves made before the state (0 = the start view); -1 = neighbourhood"),
}
# The value targets of a dataset mixed with rounds made with ``train.value_horizon``
# (``nbv.explore.values``): in every shard of such a dataset, or in none.
VALUE_FIELDS: dict[str, Field] = {
    "values": Field((4,), np.float32, "coverage",
                    "on-policy states: the coverage an expert rollout gains over "
                    "``value_horizon`` moves after each move (-1 = no move); NaN = none "
                    "(neighbourhood samples)"),
}
ALL_FIELDS: dict[str, Field] = {**SCHEMA, **ONPOLICY_FIELDS, **VALUE_FIELDS}

ATTRS: dict[str, str] = {
    "schema": f"schema version, ``{SHARD_SCHEMA}``",
    "split": "``train``, ``val`` or ``test``",
    "shard_index": "index of this shard in its split (0-based)",
    "n_shards": "number of shards in the split",
    "n_samples": "N, the number of samples in this shard",
    "rooms": "room names (JSON list); ``room`` indexes it; the same list in every shard "
             "of a dataset",
    "levels": "reconstruction levels (JSON list); ``level_index`` indexes it",
    "n_views": "views on the sphere (642 by default)",
    "depth_max_m": "sensor range in metres (depth <= it; models divide depth by it)",
    "seed": "root seed (``base.seed``) the balancing and splitting derive from",
    "params_hash": "hash of the dataset parameters and of the input samples files' hashes",
    "split_by": "``sample`` or ``room`` (``dataset.split_by``)",
    "code_version": "version of the ``nbv`` package that wrote the file",
}
ONPOLICY_ATTRS: dict[str, str] = {
    "policies": "the on-policy runs' policies as ``<round>/<policy>`` (JSON list); "
                "``policy`` indexes it",
}
JSON_ATTRS = ("rooms", "levels", "policies")
DESIGN_ATTRS: dict[str, str] = {
    "map_fov_deg": "utility map field of view [horizontal, vertical] in degrees "
                   "(``samples.map_fov_deg``); absent = [108, 99]",
    "map_step_deg": "utility map angular step in degrees (``samples.map_step_deg``); "
                    "absent = 0.9",
    "lookahead": "K of the OracleDepthK labels and gains (``samples.lookahead``); absent = 2",
    "input_size": "side of ``depth``, ``scaled_depth`` and ``utility`` "
                  "(``samples.input_size``); absent = 64",
}
"""Optional attributes: a design setting, written only where it differs from its
implied value (``nbv.common.design``)."""


def shapes(settings, n_views: int = 0) -> dict[str, tuple[int, ...]]:
    """Per-sample shape of every key of ``ALL_FIELDS`` for the data settings ``settings``
    in a dataset of ``n_views`` views (``visited``: a packed bit per view)."""
    size = int(settings["input_size"])
    out = {k: f.shape for k, f in ALL_FIELDS.items()}
    out.update({k: (size, size) for k in INPUT_KEYS})
    out["utility_map"] = MapGeometry.of(settings["map_fov_deg"], settings["map_step_deg"]).shape
    out.update({k: ((int(n_views) + 7) // 8,) for k, f in ONPOLICY_FIELDS.items()
                if f.shape == (-1,)})
    return out


class ShardError(ValueError):
    """A shard is missing, truncated, corrupt or of another schema; or a bad request.

    ``str(err)`` is ``"<path>: <reason>"``; ``err.path`` and ``err.reason`` hold the parts.
    """

    def __init__(self, path: str | Path, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{path}: {reason}")


# --------------------------------------------------------------------------- #
# Writer
# --------------------------------------------------------------------------- #
def write_shard(path: str | Path, arrays: dict[str, np.ndarray], attrs: dict,
                compression: str = "gzip", level: int = GZIP_LEVEL,
                chunk_rows: int = CHUNK_ROWS) -> Path:
    """Write one shard atomically: a failure leaves no file (and no partial file).

    Args:
        arrays: every key of ``SCHEMA`` as (N, *shape) arrays of the schema dtype, and
            for a dataset with on-policy samples every key of ``ONPOLICY_FIELDS`` too.
        attrs: every attribute of ``ATTRS`` except ``schema``, ``n_samples`` and
            ``code_version`` (filled in here), plus ``ONPOLICY_ATTRS`` with on-policy
            arrays; ``rooms``/``levels``/``policies`` as lists; and the design settings
            that differ from their implied values (``DESIGN_ATTRS``,
            ``nbv.common.design.recorded``), which set the arrays' shapes.
        compression: ``none``, ``lzf`` or ``gzip`` (at ``level``).
    """
    path = Path(path)
    filt = filters(compression, level)
    onpolicy = bool(set(arrays) & set(ONPOLICY_FIELDS))
    fields = {**SCHEMA, **(ONPOLICY_FIELDS if onpolicy else {}),
              **(VALUE_FIELDS if set(arrays) & set(VALUE_FIELDS) else {})}
    missing = set(fields) - set(arrays)
    extra = set(arrays) - set(fields)
    assert not missing and not extra, (sorted(missing), sorted(extra))
    n = len(arrays["label"])
    want = shapes(design.of(attrs), attrs["n_views"])
    for key, fld in fields.items():
        a = arrays[key]
        assert a.dtype == fld.dtype and a.shape == (n, *want[key]), (key, a.dtype, a.shape)
    full = {**attrs, "schema": SHARD_SCHEMA, "n_samples": n, "code_version": __version__}
    names = {**ATTRS, **ONPOLICY_ATTRS} if onpolicy else ATTRS
    extra = set(full) - set(names)
    assert set(full) >= set(names) and extra <= set(DESIGN_ATTRS), sorted(set(full) ^ set(names))
    assert design.recorded({k: full[k] for k in extra}).keys() == extra, "implied value recorded"
    with atomic_h5(path) as f:
        for key in fields:
            f.create_dataset(key, data=np.ascontiguousarray(arrays[key]),
                             chunks=(max(1, min(n, chunk_rows)), *want[key]), **filt)
        for name in [*names, *(a for a in DESIGN_ATTRS if a in extra)]:
            value = full[name]
            f.attrs[name] = json.dumps(list(value)) if name in JSON_ATTRS else value
    return path


# --------------------------------------------------------------------------- #
# Reading
# --------------------------------------------------------------------------- #
def _decode_attrs(raw) -> dict:
    out = {}
    for name, value in raw.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, np.generic):
            value = value.item()
        if name in JSON_ATTRS and isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                pass  # reported by _structure_problems
        out[name] = value
    return out


def _structure_problems(f: h5py.File) -> tuple[list[str], dict]:
    """Schema-level problems of an open shard (no array data read) and its attributes."""
    attrs = _decode_attrs(f.attrs)
    schema = attrs.get("schema")
    if schema != SHARD_SCHEMA:
        return [f"schema {schema!r}, expected {SHARD_SCHEMA!r} (rebuild the dataset)"], attrs
    problems = [f"attribute {a!r} missing" for a in ATTRS if a not in attrs]
    for name in JSON_ATTRS:
        if name in attrs and not isinstance(attrs[name], list):
            problems.append(f"attribute {name!r}: not a JSON list: {attrs[name]!r}")
    onpolicy = any(k in f for k in ONPOLICY_FIELDS)
    fields = {**SCHEMA, **(ONPOLICY_FIELDS if onpolicy else {}),
              **(VALUE_FIELDS if any(k in f for k in VALUE_FIELDS) else {})}
    problems += [f"array {k!r} missing" for k in fields if k not in f]
    problems += [f"unknown array {k!r}" for k in f if k not in fields]
    if onpolicy:
        problems += [f"attribute {a!r} missing (the shard holds on-policy arrays)"
                     for a in ONPOLICY_ATTRS if a not in attrs]
    n_views = attrs.get("n_views", 0)
    try:
        want = shapes(design.of(attrs), n_views if isinstance(n_views, int) else 0)
    except (TypeError, ValueError, IndexError) as exc:
        return [*problems, f"design attributes unreadable ({type(exc).__name__}: {exc})"], attrs
    n = attrs.get("n_samples")
    for key, fld in fields.items():
        if key not in f:
            continue
        ds = f[key]
        if not isinstance(ds, h5py.Dataset):
            problems.append(f"{key!r} is not an array")
            continue
        if ds.dtype != fld.dtype:
            problems.append(f"{key}: dtype {ds.dtype}, expected {np.dtype(fld.dtype)}")
        if ds.shape[1:] != want[key] or ds.shape[:1] != (n,):
            problems.append(f"{key}: shape {ds.shape}, expected {(n, *want[key])}")
    return problems, attrs


def _guard(path: Path):
    """The shard's ``read_guard``: ShardError naming ``path``."""
    return read_guard(lambda reason: ShardError(path, reason), "shard", (ShardError,))


def _open(path: Path) -> h5py.File:
    if not path.is_file():
        raise ShardError(path, "shard not found" if not path.exists() else "not a file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise ShardError(path, f"not a readable HDF5 file, truncated or corrupt ({exc})") from None


def read_attrs(path: str | Path) -> dict:
    """A shard's attributes (schema checked); raises ShardError naming the file."""
    path = Path(path)
    with _open(path) as f, _guard(path):
        problems, attrs = _structure_problems(f)
    if problems:
        raise ShardError(path, problems[0])
    return attrs


def shard_keys(path: str | Path) -> list[str]:
    """The arrays a shard holds (schema checked); raises ShardError naming the file."""
    path = Path(path)
    with _open(path) as f, _guard(path):
        problems, _ = _structure_problems(f)
        if problems:
            raise ShardError(path, problems[0])
        return [k for k in ALL_FIELDS if k in f]


def read_shard(path: str | Path, keys: Iterable[str] | None = None,
               rows: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """Read (some keys of, optionally some increasing ``rows`` of) a shard: (arrays, attrs).

    Raises ShardError naming the file when it is missing, truncated, corrupt (a
    failed checksum or decompression) or of another schema.
    """
    path = Path(path)
    unknown = [k for k in (keys or ()) if k not in ALL_FIELDS]
    if unknown:
        raise ShardError(path, f"unknown key(s) {unknown}; known: {', '.join(ALL_FIELDS)}")
    with _open(path) as f, _guard(path):
        problems, attrs = _structure_problems(f)
        if problems:
            raise ShardError(path, problems[0])
        if keys is None:
            keys = [k for k in ALL_FIELDS if k in f]
        missing = [k for k in keys if k not in f]
        if missing:
            raise ShardError(path, f"no array {missing[0]!r} (a shard without on-policy samples)")
        sel = slice(None) if rows is None else np.asarray(rows)
        arrays = {k: f[k][sel] for k in keys}
    return arrays, attrs


def shard_paths(paths: str | Path | Sequence[str | Path]) -> list[Path]:
    """Expand folders (their ``*.h5``, sorted) in ``paths`` into shard files."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.h5"))
            if not found:
                raise ShardError(p, "folder holds no shards (*.h5)")
            out += found
        else:
            out.append(p)
    if not out:
        raise ShardError("<no path>", "no shards given")
    return out


def check_settings(path: str | Path, attrs: dict, expect: dict) -> None:
    """ShardError naming the parameter when the shard's design settings (``nbv.common.design``)
    differ from ``expect``."""
    diff = design.differences(design.of(attrs, expect), expect)
    if diff:
        raise ShardError(path, f"made with other settings: {diff[0]} (rerun the samples and "
                               "dataset stages)")


def load_shards(paths: Sequence[Path], keys: Sequence[str],
                expect: dict | None = None) -> tuple[dict[str, np.ndarray], list[dict]]:
    """Concatenate ``keys`` of several shards into preallocated in-memory arrays.

    Whole datasets are read straight into the output (``read_direct``): no
    per-sample reads and no second copy. ``expect``: the data settings every shard
    must have (``nbv.common.design.data_settings``); without it, the first shard's. Returns
    (arrays, attrs of every shard).
    """
    metas = []
    for p in paths:
        attrs = read_attrs(p)
        metas.append(attrs)
    if expect is None and metas:
        expect = design.of(metas[0])
    for p, attrs in zip(paths, metas):
        check_settings(p, attrs, expect)
    total = sum(int(a["n_samples"]) for a in metas)
    n_views = int(metas[0].get("n_views", 0)) if metas else 0
    want = shapes({**design.IMPLIED, **(expect or {})}, n_views)
    arrays = {k: np.empty((total, *want[k]), ALL_FIELDS[k].dtype) for k in keys}
    lo = 0
    for p, attrs in zip(paths, metas):
        n = int(attrs["n_samples"])
        with _open(p) as f, _guard(p):
            for k in keys:
                if n:
                    f[k].read_direct(arrays[k], dest_sel=np.s_[lo:lo + n])
        lo += n
    return arrays, metas


# --------------------------------------------------------------------------- #
# Checks
# --------------------------------------------------------------------------- #
def value_problems(a: dict[str, np.ndarray], attrs: dict) -> list[str]:
    """Problems of the values of a shard's arrays (all keys of SCHEMA), in check order."""
    problems: list[str] = []

    def bad(key: str, mask: np.ndarray, what: str) -> None:
        per_sample = mask.reshape(len(mask), -1).any(axis=1)
        if per_sample.any():
            i = int(np.argmax(per_sample))
            v = a[key][i]
            if mask.shape == a[key].shape and v.ndim:
                v = v[mask[i]].ravel()[0]  # the first offending element
            problems.append(f"{key}: {int(per_sample.sum())} sample(s) {what} "
                            f"(first: sample {i}, value {np.asarray(v).tolist()!r})")

    depth_max = float(attrs.get("depth_max_m", np.inf))
    label = a["label"].astype(np.int64)
    bad("label", (label < 0) | (label > 3), "outside 0..3")
    u = a["utility"]
    bad("utility", ~np.isfinite(u) | (u < 0) | (u > 1), "outside [0, 1]")
    bad("utility_map", a["utility_map"] > 1, "not binary 0/1")
    for key in ("depth", "scaled_depth"):
        d = a[key]
        bad(key, ~np.isfinite(d), "not finite")
        bad(key, np.isfinite(d) & ((d < 0) | (d > depth_max * (1 + 1e-6))),
            f"outside [0, {depth_max:g}] m")
    gains = a["gains"].astype(np.int64)
    bad("gains", gains < -1, "below -1")
    exists = gains >= 0
    bad("gains", ~exists.any(axis=1), "with no direction that exists")
    best = np.where(exists, gains, -1).max(axis=1)
    # a state whose gains are all zero is kept only with a positive value (train.target:
    # value), labelled by its best value
    values = a.get("values")
    by_value = np.zeros(len(label), bool)
    if values is not None:
        fin = np.isfinite(values).all(axis=1)
        vbest = np.where(fin[:, None] & exists, np.nan_to_num(values, nan=-1.0), -1.0).max(axis=1)
        by_value = fin & (best == 0) & (vbest > 0)
        bad("values", fin[:, None] & (exists != (values >= 0)),
            "not >= 0 exactly where a move exists (-1 = no move)")
        bad("values", fin[:, None] & (values > 1 + 1e-6), "above 1 (a share of the dome)")
    bad("gains", (best <= 0) & ~by_value, "all zero (the dataset stage drops them)")
    is_best = np.where(exists, gains, -1) == best[:, None]
    if by_value.any():
        is_best[by_value] = values[by_value] == vbest[by_value, None]
    ok_label = (label >= 0) & (label <= 3)
    label_best = is_best[np.arange(len(label)), np.clip(label, 0, 3)]
    bad("label", ok_label & ~label_best, "not a direction of best gain")
    tied = is_best.sum(axis=1)
    bad("n_tied", a["n_tied"].astype(np.int64) != tied, "not the number of best directions")
    rooms = attrs.get("rooms") or []
    bad("room", (a["room"] < 0) | (a["room"] >= len(rooms)), f"outside 0..{len(rooms) - 1}")
    n_views = int(attrs.get("n_views", 0))
    view = a["view"].astype(np.int64)
    bad("view", (view < 0) | (view >= n_views), f"outside 0..{n_views - 1}")
    # Neighbourhood samples (every sample of a dataset without on-policy arrays) carry a
    # level and a history; on-policy samples carry -1 there and their run's provenance.
    onp = a["source"] == 1 if "source" in a else np.zeros(len(label), bool)
    nb = ~onp
    levels = np.asarray(attrs.get("levels") or [], dtype=np.float32)
    li = a["level_index"].astype(np.int64)
    bad("level_index", nb & ((li < 0) | (li >= len(levels))), f"outside 0..{len(levels) - 1}")
    lv = a["level"]
    bad("level", nb & (~np.isfinite(lv) | (lv < 0) | (lv > 1)), "outside [0, 1]")
    if len(levels):
        ok = nb & (li >= 0) & (li < len(levels))
        bad("level", ok & (lv != levels[np.clip(li, 0, len(levels) - 1)]),
            "not equal to levels[level_index]")
    bad("combination", nb & (a["combination"] < 0), "negative")
    h = a["history"].astype(np.int64)
    bad("history", (h < -1) | (h >= n_views), f"with ids outside -1..{n_views - 1}")
    pad = h < 0
    bad("history", pad[:, :-1] & ~pad[:, 1:], "not -1 padded at the end")
    bad("history", (h == view[:, None]), "containing the current view")
    srt = np.sort(h, axis=1)
    bad("history", (srt[:, 1:] == srt[:, :-1]) & (srt[:, 1:] >= 0), "with a repeated id")
    bad("history", nb & (lv == 0) & ~pad.all(axis=1), "non-empty at level 0")
    if len(label):
        key = np.stack([a["room"], a["view"], a["level_index"], a["combination"]], 1)[nb]
        _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            i = int(np.flatnonzero(nb)[first[np.argmax(counts > 1)]])
            problems.append(f"provenance: {int((counts > 1).sum())} (room, view, level, "
                            f"combination) repeated (first: sample {i})")
    if "source" in a:
        problems += _onpolicy_problems(a, attrs, onp, bad)
    if values is not None:
        bad("values", ~onp[:, None] & ~np.isnan(values), "not NaN for a neighbourhood sample")
        bad("values", onp[:, None] & ~np.isfinite(values), "not finite for an on-policy sample")
    if attrs.get("split") not in SPLITS:
        problems.append(f"attribute 'split': {attrs.get('split')!r} not one of {list(SPLITS)}")
    si, ns = attrs.get("shard_index"), attrs.get("n_shards")
    if not (isinstance(si, int) and isinstance(ns, int) and 0 <= si < ns):
        problems.append(f"attributes 'shard_index' {si!r} / 'n_shards' {ns!r} inconsistent")
    return problems


def _onpolicy_problems(a: dict[str, np.ndarray], attrs: dict, onp: np.ndarray, bad) -> list[str]:
    """Problems of the on-policy arrays (``ONPOLICY_FIELDS``); ``bad`` records others."""
    problems: list[str] = []
    n_views = int(attrs.get("n_views", 0))
    src = a["source"]
    bad("source", (src != 0) & (src != 1), "not 0 or 1")
    bits = np.unpackbits(a["visited"], axis=1, count=n_views, bitorder="little").astype(bool)
    view = a["view"].astype(np.int64).clip(0, max(n_views - 1, 0))
    rows = np.arange(len(src))
    bad("visited", ~bits[rows, view], "without the current view")
    bad("n_visited", a["n_visited"] != bits.sum(axis=1), "not the number of masked views")
    h = a["history"].astype(np.int64)
    hist = np.zeros_like(bits)
    r, c = np.nonzero(h >= 0)
    hist[r, h[r, c]] = True
    hist[rows, view] = True
    nb = ~onp
    bad("visited", nb[:, None] & (bits != hist), "not the view and its history "
        "(a neighbourhood sample)")
    n_pol = len(attrs.get("policies") or [])
    pol = a["policy"].astype(np.int64)
    bad("policy", onp & ((pol < 0) | (pol >= n_pol)), f"outside 0..{n_pol - 1}")
    bad("start", onp & ((a["start"] < 0) | (a["start"] >= n_views)),
        f"outside 0..{n_views - 1}")
    bad("step", onp & (a["step"] < 0), "negative")
    for key in ("policy", "start", "step"):
        bad(key, nb & (a[key] != -1), "not -1 for a neighbourhood sample")
    bad("level", onp & (a["level"] != -1), "not -1 for an on-policy sample")
    for key in ("level_index", "combination"):
        bad(key, onp & (a[key] != -1), "not -1 for an on-policy sample")
    bad("history", onp[:, None] & (h != -1), "not empty for an on-policy sample")
    if onp.any():
        key = np.concatenate([a["room"][onp, None].view(np.uint8).reshape(int(onp.sum()), -1),
                              a["view"][onp, None].view(np.uint8).reshape(int(onp.sum()), -1),
                              a["visited"][onp]], axis=1)
        _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            i = int(np.flatnonzero(onp)[first[np.argmax(counts > 1)]])
            problems.append(f"provenance: {int((counts > 1).sum())} on-policy (room, view, "
                            f"visited) repeated (first: sample {i})")
    return problems


def check_shard(path: str | Path) -> list[str]:
    """Every problem of a shard (schema, then values), in order; [] when it is valid.

    Problems do not repeat the path. An unreadable shard gives one problem.
    """
    path = Path(path)
    try:
        with _open(path) as f, _guard(path):
            problems, attrs = _structure_problems(f)
        if problems:
            return problems
        arrays, attrs = read_shard(path)
    except ShardError as exc:
        return [exc.reason]
    return value_problems(arrays, attrs)
