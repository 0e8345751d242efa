"""The per-room samples file (``samples.h5``) written by the samples stage.

One file per room; N samples (view x level x combination), V views. Schema
``SAMPLES_SCHEMA``:

================  ===============  =======  ===================================================
key               shape            dtype    meaning
================  ===============  =======  ===================================================
``view``          (N,)             int16    current view id (0..V-1)
``level``         (N,)             float32  reconstruction level in [0, 1]
``level_index``   (N,)             int8     index of the level in ``samples.levels``
``combination``   (N,)             int16    index of the neighbour combination at this level
``history``       (N, 10)          int16    neighbour ids integrated with the view, -1 padded
``gains``         (N, 4)           int32    OracleDepthK gains up/down/left/right (voxels that
                                            become occupied); -1 = no move that way
``label``         (N,)             int8     OracleDepthK label 0..3 (up, down, left, right)
``n_tied``        (N,)             int8     number of directions sharing the best gain
``all_zero``      (N,)             bool     every existing direction has gain 0
``utility_map``   (N, 110, 120)    uint8    binary utility map, 1 = unexplored, row 0 = top
                                            (stored as ``utility_bits``, below)
``utility``       (N, 64, 64)      float32  utility map resized with INTER_AREA, in [0, 1]
                                            (not stored: computed from the map on reading)
``depth``         (V, 64, 64)      float32  each view's depth resized with INTER_AREA, metres
``scaled_depth``  (V, 64, 64)      float32  each view's depth in its frustum box, metres
================  ===============  =======  ===================================================

The shapes are those of the default settings: the utility map is (H, W) of the map
geometry (``samples.map_fov_deg`` / ``samples.map_step_deg``), the inputs are S x S
(``samples.input_size``); K is ``samples.lookahead`` (OracleDepth2 by default).

Attributes: ``schema``, ``room``, ``n_views``, ``seed``, ``params_hash``,
``code_version``, ``depth_max_m``, and each design setting of ``nbv.common.design``
(``map_fov_deg``, ``map_step_deg``, ``lookahead``, ``input_size``) whose value differs
from its implied one (so files at the defaults are those of earlier versions).
``read_samples(path, expect=...)`` refuses a file whose settings differ from
``expect`` (SamplesError naming the parameter).

Stored form (``nbv-samples/2``). The table lists what ``read_samples`` returns. On
disk the binary map is ``utility_bits`` (N, 110, 15) uint8, each row packed eight
pixels to a byte (``np.packbits``, big-endian bit order) and gzipped (level 4), and the
network input ``utility`` is not stored at all: it is the map's INTER_AREA resize
(``nbv.history.utility.utility_inputs``), which ``read_samples`` and ``read_rows`` compute as the
samples stage did, the same floats. Measured on room_000 (23,964 samples): the map 1.7
MB against 11.3 MB as bytes, and the file 6.8 MB against 35.8 MB for ``nbv-samples/1``
(which both readers still read).

Every dataset is Fletcher-32 checksummed and the file uses the HDF5 1.10 format
(checksummed metadata), so a flipped byte or a truncated file is a SamplesError
naming the file, never data.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import h5py
import numpy as np

from nbv import __version__
from nbv.common import design
from nbv.common.h5 import Field, atomic_h5, read_guard, row_filters
from nbv.history.utility import INPUT_SIZE, MAP_H, MAP_W, MapGeometry, utility_inputs

SAMPLES_SCHEMA = "nbv-samples/2"
SAMPLES_SCHEMAS_READ = ("nbv-samples/1", SAMPLES_SCHEMA)  # /1: every key stored as is
SAMPLES_FILE = "samples.h5"
PACKED_KEY = "utility_bits"  # utility_map on disk (module docstring)
DERIVED_KEYS = ("utility",)  # computed from utility_map on reading, never stored
GZIP_LEVEL = 4
MAX_HISTORY = 10

S = (INPUT_SIZE, INPUT_SIZE)
SAMPLE_KEYS = {  # per sample (the shapes of the default design settings: ``schema``)
    "view": Field((), np.int16, "view", "the current view"),
    "level": Field((), np.float32, "1", "reconstruction level: share of the view's neighbours "
                   "in its history"),
    "level_index": Field((), np.int8, "index", "index of the level in samples.levels"),
    "combination": Field((), np.int16, "index", "which neighbour combination of the level"),
    "history": Field((MAX_HISTORY,), np.int16, "view", "the history's other views, -1 padded"),
    "gains": Field((4,), np.int32, "voxels", "look-ahead gain of each direction, -1 where "
                   "the move does not exist"),
    "label": Field((), np.int8, "class", "OracleDepthK label: 0 up, 1 down, 2 left, 3 right"),
    "n_tied": Field((), np.int8, "count", "directions tied at the best gain"),
    "all_zero": Field((), np.bool_, "flag", "every gain is zero"),
    "utility_map": Field((MAP_H, MAP_W), np.uint8, "1", "binary utility map, 1 = unexplored "
                         "(stored packed: ``PACKED_KEY``)"),
    "utility": Field(S, np.float32, "1", "the utility map resized to the input size "
                     "(INTER_AREA), derived on reading"),
}
VIEW_KEYS = {  # per view
    "depth": Field(S, np.float32, "m", "the view's z-depth resized to the input size"),
    "scaled_depth": Field(S, np.float32, "m", "the depth resized into the utility input's "
                          "box its frustum covers"),
}
INPUT_KEYS = ("utility", "depth", "scaled_depth")
"""The S x S arrays (``samples.input_size``); ``utility_map`` follows the map geometry."""


def schema(settings) -> dict[str, Field]:
    """Every field of the schema (``SAMPLE_KEYS`` then ``VIEW_KEYS``) with its per-row
    shape for the data settings ``settings`` (``nbv.common.design``)."""
    size = int(settings["input_size"])
    shape = MapGeometry.of(settings["map_fov_deg"], settings["map_step_deg"]).shape
    out = {**SAMPLE_KEYS, **VIEW_KEYS}
    out.update({k: dataclasses.replace(out[k], shape=(size, size)) for k in INPUT_KEYS})
    out["utility_map"] = dataclasses.replace(out["utility_map"], shape=shape)
    return out


class SamplesError(ValueError):
    """A samples file is missing, truncated or of another schema (names the file)."""


def write_samples(path: str | Path, arrays: dict[str, np.ndarray], attrs: dict) -> None:
    """Write a samples file atomically; ``arrays`` holds every key of the schema, of
    the shapes of the design settings ``attrs`` records (``nbv.common.design.recorded``)."""
    n = len(arrays["view"])
    with atomic_h5(path) as f:
        for key, fld in schema(design.of(attrs)).items():
            if key in DERIVED_KEYS:
                continue
            a = np.asarray(arrays[key])
            assert a.dtype == fld.dtype and a.shape[1:] == fld.shape, (key, a.dtype, a.shape)
            if key in SAMPLE_KEYS:
                assert len(a) == n, (key, a.shape, n)
            if key == "utility_map":
                key, a = PACKED_KEY, np.packbits(a, axis=-1)
            f.create_dataset(key, data=a, **row_filters(a, GZIP_LEVEL))
        f.attrs.update({"schema": SAMPLES_SCHEMA, "code_version": __version__, **attrs})


def read_samples(path: str | Path, keys=None, expect=None) -> tuple[dict[str, np.ndarray], dict]:
    """Read (a subset of; ``keys=[]``: none of) a samples file into memory: (arrays,
    attrs). ``expect``: data settings (``nbv.common.design.data_settings``) the file must have
    been made with, else SamplesError naming the first parameter that differs."""
    path = Path(path)
    if not path.is_file():
        raise SamplesError(f"{path}: samples file not found (run the samples stage)")
    with _guard(path, (SamplesError,)), h5py.File(path, "r") as f:
        if f.attrs.get("schema") not in SAMPLES_SCHEMAS_READ:
            raise SamplesError(f"{path}: schema {f.attrs.get('schema')!r}, "
                               f"expected {SAMPLES_SCHEMA!r}")
        attrs = dict(f.attrs)
        if expect is not None:
            diff = design.differences(design.of(attrs, expect), expect)
            if diff:
                raise SamplesError(f"{path}: made with other settings: {diff[0]} (rerun the "
                                   "samples stage)")
        keys = [*SAMPLE_KEYS, *VIEW_KEYS] if keys is None else list(keys)
        arrays = _rows(f, keys, slice(None))
    return arrays, attrs


def _guard(path, passthrough=()):
    """The samples file's ``read_guard``: SamplesError naming ``path``."""
    return read_guard(lambda reason: SamplesError(f"{path}: {reason}"), "samples file",
                      passthrough)


def _rows(f: h5py.File, keys, rows: slice) -> dict[str, np.ndarray]:
    """``keys`` of the open file ``f`` (a samples or on-policy file, any schema) for
    ``rows`` of the per-sample arrays: the packed map unpacked, the derived input
    computed from it (module docstring)."""
    out: dict[str, np.ndarray] = {}
    want = list(keys)
    for k in want:
        if k == "utility_map" or (k in DERIVED_KEYS and k not in f):
            if "utility_map" not in out:
                if PACKED_KEY in f:
                    width = schema(design.of(dict(f.attrs)))["utility_map"].shape[1]
                    out["utility_map"] = np.unpackbits(f[PACKED_KEY][rows], axis=-1,
                                                       count=width)
                else:
                    out["utility_map"] = f["utility_map"][rows]
            if k in DERIVED_KEYS:
                out[k] = utility_inputs(out["utility_map"],
                                        int(design.of(dict(f.attrs))["input_size"]))
        elif k in VIEW_KEYS or k in SAMPLE_KEYS or k in f:
            out[k] = f[k][()] if k in VIEW_KEYS else f[k][rows]
    return {k: out[k] for k in want}


def read_rows(path: str | Path, keys, lo: int, hi: int) -> dict[str, np.ndarray]:
    """Rows lo..hi-1 of the per-sample ``keys`` of a samples or on-policy file (the
    stored form of either schema read as ``read_samples`` returns it); SamplesError
    naming the file when it is unreadable."""
    with _guard(path), h5py.File(path, "r") as f:
        return _rows(f, keys, slice(lo, hi))
