"""Synthetic, schema-valid per-room samples files (``nbv.history.samplefile``) for tests and benches.

Not the real pipeline: depths are piecewise-smooth fields in 0..5.5 m with holes,
utility maps are thresholded smooth noise, and gains are random, but every array has
the samples schema's shape, dtype and invariants: the label is the first direction
of best gain, ``n_tied`` counts the best directions, a few samples are ``all_zero``,
the utility input is the INTER_AREA resize of the binary map, and the history is a
-1 padded set of the view's neighbours of size round(level * |N(v)|).
"""

from __future__ import annotations

import zlib
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np

from nbv.common.camera import Camera
from nbv.history.samplefile import MAX_HISTORY, SAMPLES_FILE, write_samples
from nbv.history.utility import MAP_H, MAP_W, resize_input, scaled_depth_input

LEVELS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
N_NEIGHBOURS = 6
DEFAULT_CAMERA = Camera(640, 480, 520.40, 520.93, 310.12, 265.40)
# Direction bias of the synthetic gains: the classes come out unbalanced (up the
# most frequent), so balancing has something to do.
GAIN_BIAS = (60, 40, 20, 0)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """(H, W) float32 smooth noise in about [-1, 1]: a coarse grid upsampled."""
    coarse = rng.uniform(-1, 1, size=(cells, cells)).astype(np.float32)
    return cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def synthetic_depth(rng: np.random.Generator, shape=(60, 80), depth_max_m: float = 5.5):
    """(H, W) float32 metres: a slanted plane with boxes in front, holes = 0."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d = rng.uniform(2.0, 5.0) + rng.uniform(-1, 1) * (xx / w - 0.5) + rng.uniform(-1, 1) * (
        yy / h - 0.5)
    for _ in range(rng.integers(1, 4)):
        r0, c0 = rng.integers(0, h - 8), rng.integers(0, w - 8)
        r1, c1 = r0 + rng.integers(6, h // 2), c0 + rng.integers(6, w // 2)
        d[r0:r1, c0:c1] = rng.uniform(0.6, 2.0)
    d += 0.05 * _smooth_noise(rng, shape, 6)
    d[d > depth_max_m] = 0  # beyond range: no return
    d[_smooth_noise(rng, shape, 4) > 0.8] = 0  # holes (windows, missing ceiling)
    return np.clip(d, 0, depth_max_m).astype(np.float32)


def synthetic_room_arrays(room: str, n_views: int = 12, combos: int = 3, seed: int = 0,
                          all_zero_fraction: float = 0.04, tie_fraction: float = 0.05
                          ) -> dict[str, np.ndarray]:
    """Every array of the samples schema for one synthetic room.

    Per view: one sample at level 0 and at level 1, ``combos`` at each other level
    (fewer if fewer combinations exist). View v's neighbours are v+1..v+6 mod n_views.
    """
    assert n_views > N_NEIGHBOURS, n_views
    rng = np.random.default_rng([seed, zlib.crc32(room.encode())])
    rows = {k: [] for k in ("view", "level", "level_index", "combination", "history")}
    for v in range(n_views):
        nb = [(v + i) % n_views for i in range(1, N_NEIGHBOURS + 1)]
        for li, level in enumerate(LEVELS):
            k = int(round(level * N_NEIGHBOURS))
            combs = list(combinations(nb, k))
            take = rng.permutation(len(combs))[:combos]
            for c, ci in enumerate(sorted(take)):
                h = np.full(MAX_HISTORY, -1, np.int16)
                h[:k] = combs[ci]
                rows["view"].append(v)
                rows["level"].append(level)
                rows["level_index"].append(li)
                rows["combination"].append(c)
                rows["history"].append(h)
    n = len(rows["view"])
    gains = (rng.integers(0, 400, size=(n, 4)) + np.array(GAIN_BIAS)).astype(np.int32)
    ties = rng.random(n) < tie_fraction
    first = gains.argmax(axis=1)
    for i in np.flatnonzero(ties):  # copy the best gain to a later direction
        if first[i] < 3:
            gains[i, rng.integers(first[i] + 1, 4)] = gains[i, first[i]]
    zero = rng.random(n) < all_zero_fraction
    gains[zero] = 0
    best = gains.max(axis=1)
    label = (gains == best[:, None]).argmax(axis=1).astype(np.int8)
    n_tied = (gains == best[:, None]).sum(axis=1).astype(np.int8)
    maps = np.empty((n, MAP_H, MAP_W), np.uint8)
    util = np.empty((n, 64, 64), np.float32)
    for i in range(n):
        thresh = 1.0 - rows["level"][i]  # more history, fewer unexplored pixels
        maps[i] = _smooth_noise(rng, (MAP_H, MAP_W), 5) > thresh - 0.6
        util[i] = resize_input(maps[i])
    depth = np.empty((n_views, 64, 64), np.float32)
    scaled = np.empty((n_views, 64, 64), np.float32)
    for v in range(n_views):
        full = synthetic_depth(rng)
        depth[v] = resize_input(full)
        scaled[v] = scaled_depth_input(full, DEFAULT_CAMERA)
    return {
        "view": np.asarray(rows["view"], np.int16),
        "level": np.asarray(rows["level"], np.float32),
        "level_index": np.asarray(rows["level_index"], np.int8),
        "combination": np.asarray(rows["combination"], np.int16),
        "history": np.stack(rows["history"]).astype(np.int16),
        "gains": gains, "label": label, "n_tied": n_tied, "all_zero": zero,
        "utility_map": maps, "utility": util, "depth": depth, "scaled_depth": scaled,
    }


def write_room_samples(path: str | Path, room: str, n_views: int = 12, combos: int = 3,
                       seed: int = 0, **kwargs) -> dict[str, np.ndarray]:
    """Write a synthetic samples file for ``room`` at ``path``; returns its arrays."""
    arrays = synthetic_room_arrays(room, n_views, combos, seed, **kwargs)
    write_samples(path, arrays, {"room": room, "n_views": n_views, "seed": seed,
                                 "params_hash": f"synthetic-{seed}", "depth_max_m": 5.5})
    return arrays


def write_samples_tree(samples_dir: str | Path, rooms, **kwargs) -> dict[str, dict]:
    """``samples_dir/<room>/samples.h5`` for every room (the samples stage's layout)."""
    return {r: write_room_samples(Path(samples_dir) / r / SAMPLES_FILE, r, **kwargs)
            for r in rooms}


def build_small_dataset(root: str | Path, rooms=("room_a", "room_b", "room_c"),
                        extra_rooms=("room_x",), seed: int = 2020, name: str = "dataset",
                        **cfg_kwargs):
    """Synthetic samples for ``rooms + extra_rooms`` and a dataset of ``rooms`` only.

    Returns (samples_dir, out_dir = root/name, manifest). ``cfg_kwargs`` go to
    params.yaml's dataset section (shard_size 100, so splits span several shards).
    """
    from nbv.learn.dataset import build_dataset

    from .conftest import params_section

    root = Path(root)
    samples = root / "samples"
    if not samples.exists():
        write_samples_tree(samples, [*rooms, *extra_rooms])
    cfg = params_section("dataset", **{"train_rooms": list(rooms), "shard_size": 100,
                                       **cfg_kwargs})
    out = root / name
    manifest = build_dataset(samples, out, cfg, seed, 5.5, exclude_rooms=extra_rooms)
    return samples, out, manifest


def synthetic_onpolicy_arrays(room: str, samples: dict[str, np.ndarray], n_states: int = 120,
                              seed: int = 0, n_policies: int = 2) -> dict[str, np.ndarray]:
    """Every array of an on-policy samples file (``nbv.learn.onpolicyfile``) for a synthetic
    room whose samples file holds ``samples``: the same per-view depth inputs, distinct
    random (view, visited set) states with random gains (same bias as the samples)."""
    from nbv.learn.onpolicyfile import pack_views

    n_views = len(samples["depth"])
    rng = np.random.default_rng([seed, zlib.crc32(room.encode()), 7])
    rows = {k: [] for k in ("view", "visited", "n_visited", "policy", "start", "step", "action")}
    seen = set()
    while len(rows["view"]) < n_states:
        v = int(rng.integers(n_views))
        k = int(rng.integers(1, n_views))
        views = {v, *rng.choice(n_views, size=k, replace=False).tolist()}
        key = (v, tuple(sorted(views)))
        if key in seen:
            continue
        seen.add(key)
        for name, value in (("view", v), ("visited", pack_views(views, n_views)),
                            ("n_visited", len(views)), ("policy", rng.integers(n_policies)),
                            ("start", rng.integers(n_views)), ("step", len(views) - 1),
                            ("action", rng.integers(4))):
            rows[name].append(value)
    gains = (rng.integers(0, 400, size=(n_states, 4)) + np.array(GAIN_BIAS)).astype(np.int32)
    zero = rng.random(n_states) < 0.04
    gains[zero] = 0
    best = gains.max(axis=1)
    maps = (rng.random((n_states, MAP_H, MAP_W)) < 0.3).astype(np.uint8)
    return {
        "view": np.asarray(rows["view"], np.int16), "visited": np.stack(rows["visited"]),
        "n_visited": np.asarray(rows["n_visited"], np.int16),
        "policy": np.asarray(rows["policy"], np.int8), "start": np.asarray(rows["start"], np.int16),
        "step": np.asarray(rows["step"], np.int16), "action": np.asarray(rows["action"], np.int8),
        "gains": gains, "label": (gains == best[:, None]).argmax(axis=1).astype(np.int8),
        "n_tied": (gains == best[:, None]).sum(axis=1).astype(np.int8), "all_zero": zero,
        "utility_map": maps, "utility": np.stack([resize_input(m) for m in maps]),
        "depth": samples["depth"], "scaled_depth": samples["scaled_depth"],
    }


def write_onpolicy_tree(folder: str | Path, samples: dict[str, dict], rounds=("r1",),
                        n_states: int = 120, policies=("OracleDepth2", "CNN5D@r0"),
                        seeds=None, value_horizon: int = 0) -> dict:
    """An on-policy aggregate (``nbv.explore.onpolicy``'s layout: ``rounds.json`` and
    ``<round>/<room>/onpolicy.h5``) of synthetic states for the rooms of ``samples``
    ({room: samples arrays}); round i draws with seed ``seeds[i]`` (default i);
    ``value_horizon`` > 0: with random move values (half the all-zero states get a
    positive one). Returns {(round, room): arrays}."""
    import json

    from nbv.learn.onpolicyfile import ONPOLICY_FILE, ROUNDS_FILE, write_onpolicy

    folder = Path(folder)
    out, entries = {}, []
    for i, rnd in enumerate(rounds):
        files = {}
        seed = i if seeds is None else seeds[i]
        for room, arrays in samples.items():
            a = synthetic_onpolicy_arrays(room, arrays, n_states, seed=seed,
                                          n_policies=len(policies))
            extra = {}
            if value_horizon:
                rng = np.random.default_rng([seed, zlib.crc32(room.encode()), 11])
                v = rng.uniform(0, 0.05, size=(n_states, 4)).astype(np.float32)
                zero = np.flatnonzero(a["all_zero"])
                v[zero[::2]] = 0.0  # half the all-zero states stay worthless
                a["values"] = np.where(a["gains"] >= 0, v, -1).astype(np.float32)
                extra = {"value_horizon": int(value_horizon)}
            rel = f"{rnd}/{room}/{ONPOLICY_FILE}"
            write_onpolicy(folder / rel, a, {
                "room": room, "round": rnd, "policies": list(policies), "seed": i, "steps": 150,
                "n_views": len(arrays["depth"]), "depth_max_m": 5.5, "tie_break": "first",
                "params_hash": f"synthetic-onpolicy-{seed}", **extra})
            files[room] = rel
            out[(rnd, room)] = a
        entries.append({"round": rnd, "policies": list(policies), "files": files})
    (folder / ROUNDS_FILE).write_text(json.dumps({"rounds": entries}))
    return out
