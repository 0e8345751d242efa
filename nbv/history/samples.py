"""Samples of one room: histories, utility maps, OracleDepthK labels (docs/method.md section 7).

For each view v and reconstruction level l: k = round(l * |N(v)|) neighbours (half
up). If C(|N(v)|, k) <= ``max_combinations`` every combination is taken (in
``itertools.combinations`` order), else ``max_combinations`` distinct ones are drawn
with ``np.random.default_rng([seed, crc32(room), v, level_index])`` (each draw:
``rng.choice(n, k, replace=False)`` sorted; repeats are skipped), so adding a room
changes no other room's samples. The history = v plus the chosen neighbours.

The design settings (``nbv.common.design``): the utility map's geometry
(``samples.map_fov_deg``, ``samples.map_step_deg``), the label's look-ahead K
(``samples.lookahead``: the views 1..K moves ahead, ``nbv.history.oracle.lookahead_frames``)
and the inputs' side (``samples.input_size``) come in through ``RoomContext`` and
``view_inputs``.

Speed by design: every frame's observation (the voxels it sees free and occupied)
is computed once per room (``nbv.history.volume.observe_frames``). Per view, the observations
of its local frames (v and its neighbours, one bit each) are scattered into dense bit
grids, each utility ray's voxels are gathered once (``nbv.history.utility.ViewRays``), and
every history of that view is then one bit mask: its utility map and its four gains
come from bit tests, without integrating any frame again. ``nbv.history.reference.reference_sample``
is the straightforward path (integrate the history and the look-ahead frames from scratch);
tests and ``bench/samples.py`` require both to give identical arrays.

Work is spread over views: ``jobs`` local worker processes (fork), or a Dask
distributed cluster when a ``scheduler`` is given (params.yaml ``cluster``); results do
not depend on either.
"""

from __future__ import annotations

import itertools
import math
import threading
import zlib
from dataclasses import dataclass

import numba
import numpy as np

from nbv.common.camera import Camera
from nbv.common.runner import map_chunks
from nbv.history.oracle import gains_from_bits, label_from_gains, lookahead_frames
from nbv.history.room_volume import RoomVolume
from nbv.history.samplefile import MAX_HISTORY, schema
from nbv.history.utility import (
    MapGeometry,
    ViewRays,
    resize_input,
    scaled_depth_input,
)
from nbv.history.volume import FrameObservations


def room_seed(seed: int, room: str) -> list[int]:
    """Entropy of a room's sample draws: the root seed and crc32 of the room name."""
    return [int(seed), zlib.crc32(room.encode())]


def neighbours_for_level(level: float, n_neighbours: int) -> int:
    """k = round(level * n), halves rounded up."""
    return int(math.floor(level * n_neighbours + 0.5))


def view_combinations(n_neighbours: int, levels, max_combinations: int, seed: int, room: str,
                      view: int) -> list[tuple[int, int, tuple[int, ...]]]:
    """The histories of one view: (level_index, combination, neighbour positions)."""
    out = []
    for li, level in enumerate(levels):
        k = neighbours_for_level(level, n_neighbours)
        if math.comb(n_neighbours, k) <= max_combinations:
            combos = list(itertools.combinations(range(n_neighbours), k))
        else:
            rng = np.random.default_rng(room_seed(seed, room) + [view, li])
            combos, seen = [], set()
            while len(combos) < max_combinations:
                c = tuple(int(x) for x in np.sort(rng.choice(n_neighbours, k, replace=False)))
                if c not in seen:
                    seen.add(c)
                    combos.append(c)
        out.extend((li, ci, c) for ci, c in enumerate(combos))
    return out


@dataclass(frozen=True)
class RoomContext:
    """Everything the per-view work of one room reads (shared by the workers)."""

    room: str
    obs: FrameObservations
    T_world_cam: np.ndarray
    neighbours: np.ndarray
    move: np.ndarray
    levels: tuple[float, ...]
    max_combinations: int
    seed: int
    depth_max_m: float
    tie_break: str
    geometry: MapGeometry
    """The utility map's angular grid (``samples.map_fov_deg``, ``samples.map_step_deg``)."""
    lookahead: int
    """K of the OracleDepthK label (``samples.lookahead``)."""
    input_size: int
    """Side of the network inputs (``samples.input_size``)."""


_LOCAL = threading.local()


def _bit_grids(n_voxels: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch bit grids of this thread (a Dask worker runs tasks in several threads),
    all zero: each view clears what it set; a task that failed mid-view left them set."""
    bits = getattr(_LOCAL, "bits", None)
    if bits is None or len(bits[0]) != n_voxels:
        bits = _LOCAL.bits = (np.zeros(n_voxels, np.uint16), np.zeros(n_voxels, np.uint16))
    for b in bits:
        if b.any():
            b.fill(0)
    return bits


@numba.njit(cache=True, nogil=True)
def _mark_frames(bits, data, ptr, frames, on):
    """Set bit i of ``bits`` at the voxels ``data[ptr[f]:ptr[f + 1]]`` of frame
    f = ``frames[i]`` (a CSR list of ``FrameObservations``); with ``on`` False, clear
    those voxels instead."""
    for i in range(len(frames)):
        b = np.uint16(1 << i)
        for q in range(ptr[frames[i]], ptr[frames[i] + 1]):
            x = data[q]
            bits[x] = (bits[x] | b) if on else np.uint16(0)


def process_views(ctx: RoomContext, views) -> dict[str, np.ndarray]:
    """Samples of ``views`` (per-sample arrays of ``nbv.history.samplefile``, minus the
    per-view depth inputs and the derived ``utility`` input: ``nbv.history.utility.utility_inputs``
    of the maps, which the samples file derives on reading), in view, level,
    combination order."""
    obs, grid = ctx.obs, ctx.obs.grid
    freebits, occbits = _bit_grids(grid.n_voxels)
    rows: dict[str, list] = {k: [] for k in ("view", "level", "level_index", "combination",
                                             "history", "gains", "label", "n_tied",
                                             "all_zero", "utility_map")}
    for v in views:
        nb = ctx.neighbours[v][ctx.neighbours[v] >= 0]
        local = np.array([int(v)] + [int(x) for x in nb], dtype=np.int64)
        if len(local) > 16:
            raise ValueError(f"view {v} has {len(nb)} neighbours; at most 15 are supported")
        _mark_frames(freebits, obs.free, obs.free_ptr, local, True)
        _mark_frames(occbits, obs.occ, obs.occ_ptr, local, True)
        freebits[obs.sphere_free] = np.uint16(0xFFFF)
        rays = ViewRays(freebits, occbits, grid, ctx.T_world_cam[v], ctx.depth_max_m,
                        ctx.geometry)
        candidates = []
        for m in range(4):
            ahead = lookahead_frames(ctx.move, v, m, ctx.lookahead)
            if not ahead:
                candidates.append(None)
                continue
            vox = np.unique(np.concatenate([obs.occ_of(f) for f in ahead]))
            candidates.append(occbits[vox])
        _mark_frames(freebits, obs.free, obs.free_ptr, local, False)
        _mark_frames(occbits, obs.occ, obs.occ_ptr, local, False)
        freebits[obs.sphere_free] = 0

        plan = view_combinations(len(nb), ctx.levels, ctx.max_combinations, ctx.seed, ctx.room, v)
        masks = np.array([1 + sum(1 << (1 + p) for p in c) for _, _, c in plan], dtype=np.uint16)
        maps = rays.maps(masks)
        gains = gains_from_bits(candidates, masks)
        for (li, ci, c), umap, g in zip(plan, maps, gains):
            rng = (np.random.default_rng(room_seed(ctx.seed, ctx.room) + [v, li, ci, 1])
                   if ctx.tie_break == "random" else None)  # "first" draws nothing
            label, n_tied, all_zero = label_from_gains(g, ctx.tie_break, rng)
            hist = np.full(MAX_HISTORY, -1, dtype=np.int16)
            hist[: len(c)] = nb[list(c)]
            rows["view"].append(v)
            rows["level"].append(ctx.levels[li])
            rows["level_index"].append(li)
            rows["combination"].append(ci)
            rows["history"].append(hist)
            rows["gains"].append(g)
            rows["label"].append(label)
            rows["n_tied"].append(n_tied)
            rows["all_zero"].append(all_zero)
            rows["utility_map"].append(umap)
    keys = schema({"map_fov_deg": (ctx.geometry.fov_h_deg, ctx.geometry.fov_v_deg),
                   "map_step_deg": ctx.geometry.step_deg, "input_size": ctx.input_size})
    return {k: np.asarray(rows[k], dtype=keys[k].dtype).reshape((-1,) + keys[k].shape)
            for k in rows}


def concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def room_samples(ctx: RoomContext, jobs: int = 1, scheduler=None,
                 progress: bool = False, chunk: int = 8) -> dict[str, np.ndarray]:
    """Every sample of a room (all views), per-sample arrays in view order; ``jobs``
    and ``scheduler`` as ``nbv.common.runner.map_chunks``."""
    from tqdm import tqdm

    n = len(ctx.T_world_cam)
    chunks = [list(range(s, min(n, s + chunk))) for s in range(0, n, chunk)]
    with tqdm(total=n, desc=f"samples {ctx.room}", unit="view", disable=not progress,
              mininterval=1.0) as bar:
        parts = map_chunks(process_views, ctx, chunks, jobs, scheduler,
                           progress=lambda i: bar.update(len(chunks[i])))
    return concat(parts)


def view_inputs(depth_m: np.ndarray, camera: Camera, size: int,
                geometry: MapGeometry) -> dict[str, np.ndarray]:
    """Per-view size x size depth inputs: (V, size, size) float32 ``depth`` and
    ``scaled_depth`` (its box on the utility map of ``geometry``)."""
    return {"depth": np.stack([resize_input(d, size) for d in depth_m]),
            "scaled_depth": np.stack([scaled_depth_input(d, camera, size, geometry)
                                      for d in depth_m])}


# --------------------------------------------------------------------------- #
# The straightforward path
# --------------------------------------------------------------------------- #


# --------------------------------------------------------------------------- #
# One room, end to end
# --------------------------------------------------------------------------- #
def build_room_samples(room: str, frames, vol: RoomVolume, base, cfg,
                       progress: bool = False, scheduler=None) -> dict[str, np.ndarray]:
    """Every array of the room's samples file (``nbv.history.samplefile`` schema); ``scheduler``:
    a Dask cluster for the per-view work (``nbv.common.runner.map_chunks``)."""
    g = frames.graph
    geometry = MapGeometry.of(cfg.map_fov_deg, cfg.map_step_deg)
    ctx = RoomContext(room=room, obs=vol.obs, T_world_cam=g.T_world_cam, neighbours=g.neighbours,
                      move=g.move, levels=tuple(cfg.levels),
                      max_combinations=cfg.max_combinations, seed=base.seed,
                      depth_max_m=base.depth_max_m, tie_break=cfg.tie_break, geometry=geometry,
                      lookahead=cfg.lookahead, input_size=cfg.input_size)
    arrays = room_samples(ctx, cfg.workers, scheduler, progress)
    if cfg.all_zero == "drop":
        keep = ~arrays["all_zero"]
        arrays = {k: a[keep] for k, a in arrays.items()}
    arrays.update(view_inputs(frames.depth_m, frames.camera, cfg.input_size, geometry))
    return arrays


def summarise(arrays: dict[str, np.ndarray], vol: RoomVolume) -> dict:
    """Counts for people and ``dvc metrics``: samples, per class, ties, all-zero, dome."""
    from nbv.common.names import DIRECTIONS
    from nbv.history.volume import dome_surface

    labels = arrays["label"][~arrays["all_zero"]]
    return {"samples": int(len(arrays["label"])),
            "per_class": {d: int((labels == i).sum()) for i, d in enumerate(DIRECTIONS)},
            "all_zero": int(arrays["all_zero"].sum()),
            "tied": int((arrays["n_tied"] > 1).sum()),
            "mean_utility": round(float(arrays["utility_map"].mean()), 4),
            "dome_surface_voxels": int(len(dome_surface(vol.obs))),
            "grid_shape": list(vol.grid.shape)}


