"""The on-policy samples file (``onpolicy.h5``) of one room and round (docs/dataset-schema.md).

The states a policy visited in a training room (``nbv.explore.onpolicy``), in the samples
schema's arrays (``nbv.history.samplefile``: the OracleDepth2 gains and label, the utility map
and input, each view's depth inputs), with the provenance of the run instead of a
neighbourhood history. N states, V views. Schema ``ONPOLICY_SCHEMA``:

================  ===============  =======  ===================================================
key               shape            dtype    meaning
================  ===============  =======  ===================================================
``view``          (N,)             int16    current view id (0..V-1)
``visited``       (N, ceil(V/8))   uint8    the views integrated so far, current view
                                            included, as a packed bit mask: view v is bit
                                            v % 8 (least significant first) of byte v // 8
``n_visited``     (N,)             int16    how many views the mask holds
``policy``        (N,)             int8     the run's policy: index into attribute
                                            ``policies``
``start``         (N,)             int16    the run's start view
``step``          (N,)             int16    moves made before this state (0 = the start)
``action``        (N,)             int8     the direction the policy took from this state
``gains``         (N, 4)           int32    OracleDepth2 gains up/down/left/right, -1 = no move
``label``         (N,)             int8     OracleDepth2 label 0..3 (up, down, left, right)
``n_tied``        (N,)             int8     number of directions sharing the best gain
``all_zero``      (N,)             bool     every existing direction has gain 0
``utility_map``   (N, 110, 120)    uint8    binary utility map of the state at the view
``utility``       (N, 64, 64)      float32  utility map resized with INTER_AREA, in [0, 1]
``depth``         (V, 64, 64)      float32  each view's depth resized with INTER_AREA, metres
``scaled_depth``  (V, 64, 64)      float32  each view's depth in its frustum box, metres
================  ===============  =======  ===================================================

Attributes: ``schema``, ``room``, ``round``, ``policies`` (JSON list), ``seed``,
``steps``, ``revisits``, ``n_views``, ``depth_max_m``, ``tie_break``, ``params_hash``,
``code_version``.

A round made with ``train.value_horizon`` H > 0 also holds ``values`` (N, 4) float32:
the coverage an expert rollout gains over H moves after each move (``VALUE_KEYS``,
``nbv.explore.values``; -1 = no move), and the attribute ``value_horizon``.

The state of a row is the union of the views its mask holds (``nbv.history.volume``: the
order does not matter), so ``nbv.history.reference.reference_sample(..., view, history=the other
masked views, ...)`` recomputes its utility map and gains from the depth frames alone;
(``policies[policy]``, ``start``, ``seed``, ``step``) reruns the run that reached it.
Every dataset is Fletcher-32 checksummed, as in the samples file.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np

from nbv import __version__
from nbv.common import design
from nbv.common.h5 import Field, atomic_h5, read_guard, row_filters
from nbv.common.io import read_json, write_json
from nbv.common.names import MODELS
from nbv.history.samplefile import SAMPLE_KEYS, VIEW_KEYS, SamplesError, schema

ONPOLICY_SCHEMA = "nbv-onpolicy/1"
ONPOLICY_FILE = "onpolicy.h5"
ROUNDS_FILE = "rounds.json"
GZIP_LEVEL = 1  # the images and maps: the states of a run repeat, level 1 suffices

_SHARED = ("gains", "label", "n_tied", "all_zero", "utility_map", "utility")
ONPOLICY_KEYS = {  # per state (``visited``: ceil(n_views / 8) bytes, ``onpolicy_schema``)
    "view": Field((), np.int16, "view", "the view the state decides at"),
    "visited": Field((0,), np.uint8, "bits", "the run's visited views, bit v of byte v // 8"),
    "n_visited": Field((), np.int16, "count", "views visited"),
    "policy": Field((), np.int8, "index", "the policy of the run (an index of ``policies``)"),
    "start": Field((), np.int16, "view", "the run's start view"),
    "step": Field((), np.int16, "step", "the step of the run the state is at"),
    "action": Field((), np.int8, "class", "the move the policy took"),
    **{k: SAMPLE_KEYS[k] for k in _SHARED},
}
JSON_ATTRS = ("policies",)
VALUE_KEYS = {  # per state, only in the files of rounds with train.value_horizon > 0
    "values": Field((4,), np.float32, "coverage",
                    "coverage an expert rollout gains over value_horizon moves after each "
                    "move (nbv.explore.values); -1 = no move"),
}


class OnpolicyError(SamplesError):
    """An on-policy samples file is missing, truncated or of another schema (names it)."""


def mask_bytes(n_views: int) -> int:
    """Bytes of a packed visited mask of ``n_views`` views: ceil(n_views / 8)."""
    return (int(n_views) + 7) // 8


def pack_views(views, n_views: int) -> np.ndarray:
    """(ceil(n_views / 8),) uint8 mask of the view ids ``views`` (module docstring)."""
    bits = np.zeros(n_views, dtype=bool)
    bits[np.asarray(list(views), dtype=np.int64)] = True
    return np.packbits(bits, bitorder="little")


def unpack_views(mask: np.ndarray, n_views: int) -> np.ndarray:
    """Sorted int64 view ids of a packed mask (``pack_views``'s inverse)."""
    bits = np.unpackbits(np.asarray(mask, dtype=np.uint8), count=n_views, bitorder="little")
    return np.flatnonzero(bits).astype(np.int64)


def onpolicy_schema(settings, n_views: int) -> dict[str, Field]:
    """Every field of an on-policy file (``ONPOLICY_KEYS``, then ``VIEW_KEYS``) with its
    per-row shape for ``n_views`` views and the design settings ``settings``
    (``nbv.common.design``: the utility map's and inputs' shapes follow them, as in a
    samples file)."""
    sample = schema(settings)
    out = {k: sample.get(k, fld) for k, fld in ONPOLICY_KEYS.items()}
    out["visited"] = dataclasses.replace(out["visited"], shape=(mask_bytes(n_views),))
    out.update({k: sample[k] for k in VIEW_KEYS})
    return out


def write_onpolicy(path: str | Path, arrays: dict[str, np.ndarray], attrs: dict) -> None:
    """Write an on-policy samples file atomically; ``arrays`` holds every key of the
    schema, ``attrs`` every attribute but ``schema`` and ``code_version``."""
    n, n_views = len(arrays["view"]), int(attrs["n_views"])
    want = {**onpolicy_schema(design.of(attrs), n_views), **VALUE_KEYS}
    valued = "values" in arrays
    assert valued == ("value_horizon" in attrs), "values and value_horizon go together"
    with atomic_h5(path) as f:
        for key in [*ONPOLICY_KEYS, *(VALUE_KEYS if valued else ()), *VIEW_KEYS]:
            a = np.asarray(arrays[key])
            assert a.dtype == want[key].dtype and a.shape[1:] == want[key].shape, (
                key, a.dtype, a.shape)
            assert len(a) == (n if key not in VIEW_KEYS else n_views), (key, a.shape)
            f.create_dataset(key, data=a, **row_filters(a, GZIP_LEVEL, shuffle_bytes=True))
        f.attrs.update({"schema": ONPOLICY_SCHEMA, "code_version": __version__,
                        **{k: json.dumps(list(v)) if k in JSON_ATTRS else v
                           for k, v in attrs.items()}})


def read_onpolicy(path: str | Path, keys=None) -> tuple[dict[str, np.ndarray], dict]:
    """Read (some keys of) an on-policy samples file: (arrays, attrs); OnpolicyError
    naming the file when it is missing, unreadable or of another schema."""
    path = Path(path)
    if not path.is_file():
        raise OnpolicyError(f"{path}: on-policy samples file not found (run the onpolicy stage)")
    with read_guard(lambda reason: OnpolicyError(f"{path}: {reason}"),
                    "on-policy samples file", (OnpolicyError,)), h5py.File(path, "r") as f:
        if f.attrs.get("schema") != ONPOLICY_SCHEMA:
            raise OnpolicyError(f"{path}: schema {f.attrs.get('schema')!r}, "
                                f"expected {ONPOLICY_SCHEMA!r}")
        keys = list(keys or [*ONPOLICY_KEYS, *(k for k in VALUE_KEYS if k in f), *VIEW_KEYS])
        missing = [k for k in keys if k not in f]
        if missing:
            raise OnpolicyError(f"{path}: no array {missing[0]!r}" + (
                " (made without train.value_horizon: rerun the onpolicy stages)"
                if missing[0] in VALUE_KEYS else ""))
        arrays = {k: f[k][()] for k in keys}
        attrs = {k: (json.loads(v) if k in JSON_ATTRS else
                     v.item() if isinstance(v, np.generic) else v)
                 for k, v in f.attrs.items()}
    return arrays, attrs


def read_rounds(folder: str | Path) -> dict:
    """``<folder>/rounds.json`` of an on-policy aggregate (``nbv.explore.onpolicy``): the rounds
    it holds, in order, and each one's files per room."""
    path = Path(folder) / ROUNDS_FILE
    rounds = read_json(path, OnpolicyError, "not found (run the onpolicy stages)")
    if not isinstance(rounds, dict) or not isinstance(rounds.get("rounds"), list):
        raise OnpolicyError(f"{path}: expected {{\"rounds\": [...]}}")
    return rounds


def start_rounds(models_dir: str | Path, first_policies, out_models: str | Path,
                 out_data: str | Path) -> list[str]:
    """Round ``r0``: copy the first round's models (``models_dir/<name>``) into
    ``out_models`` and write an aggregate without rounds into ``out_data``. Returns the
    models copied."""
    copied = []
    Path(out_models).mkdir(parents=True, exist_ok=True)
    for name in first_policies:
        if name not in MODELS:
            continue
        src = Path(models_dir) / name
        if not src.is_dir():
            raise OnpolicyError(f"{src}: model folder not found (onpolicy.first_policies "
                                f"lists {name!r}; train it first)")
        shutil.copytree(src, Path(out_models) / name)
        copied.append(name)
    write_json(Path(out_data) / ROUNDS_FILE, {"rounds": []})
    return copied
