"""A room's voxel volume and its dome (docs/method.md sections 5 and 6).

The room's grid, the voxels free from the start (the capture sphere) and what every
frame observes, computed once (``observe_room``, spread like ``nbv.common.runner.map_chunks``);
the samples stage and the exploration benchmark both build it with ``room_volume``.
The dome file holds the grid and the dome reconstruction's surface (all views: what
100% coverage means).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nbv.common.camera import Camera
from nbv.common.io import atomic_path
from nbv.common.runner import map_chunks
from nbv.history.volume import (
    FrameObservations,
    Grid,
    dome_surface,
    make_grid,
    observe_lists,
    pack_observations,
    sphere_free_voxels,
)

DOME_FILE = "dome.npz"
START_METHOD = "thread"  # the observation kernel releases the GIL: threads share the depth, no pickling


def _observe_chunk(shared: dict | None, task: dict) -> tuple[list, list]:
    data = task if shared is None else shared
    return observe_lists(data["grid"], data["depth_m"], data["T_world_cam"], data["camera"],
                         data["depth_max_m"], data["pixel_stride"], task["frames"])


def observe_room(grid: Grid, depth_m: np.ndarray, T_world_cam: np.ndarray, camera: Camera,
                 depth_max_m: float, pixel_stride: int, sphere_free: np.ndarray, jobs: int = 1,
                 scheduler=None, progress: bool = False,
                 chunk: int = 32) -> FrameObservations:
    """Every frame's observation, spread like ``map_chunks``. On a Dask cluster each
    task carries only its own frames' depth."""
    from tqdm import tqdm

    n = len(depth_m)
    groups = [list(range(s, min(n, s + chunk))) for s in range(0, n, chunk)]
    common = {"grid": grid, "camera": camera, "depth_max_m": depth_max_m,
              "pixel_stride": pixel_stride}
    if scheduler:
        shared = None
        tasks = [{**common, "frames": g, "depth_m": {f: depth_m[f] for f in g},
                  "T_world_cam": {f: T_world_cam[f] for f in g}} for g in groups]
    else:
        shared = {**common, "depth_m": depth_m, "T_world_cam": T_world_cam}
        tasks = [{"frames": g} for g in groups]
    with tqdm(total=n, desc="observe frames", unit="frame", disable=not progress,
              mininterval=1.0) as bar:
        parts = map_chunks(_observe_chunk, shared, tasks, jobs, scheduler,
                           progress=lambda i: bar.update(len(groups[i])),
                           start_method=START_METHOD)
    free = [x for p in parts for x in p[0]]
    occ = [x for p in parts for x in p[1]]
    return pack_observations(grid, free, occ, sphere_free)


@dataclass(frozen=True)
class RoomVolume:
    """A room's grid, free sphere and per-frame observations."""

    grid: Grid
    sphere_free: np.ndarray
    obs: FrameObservations


def room_volume(frames, bounds_m: np.ndarray, base, cfg, progress: bool = False,
                scheduler=None) -> RoomVolume:
    """Build the grid of a room and observe every frame once.

    Args:
        frames: ``nbv.scenes.frames.Frames`` of the room.
        bounds_m: (2, 3) mesh bounds.
        base, cfg: the ``base`` and ``samples`` sections of params.yaml.
        scheduler: a Dask cluster for the frames (``nbv.common.runner.map_chunks``); None: local,
            ``cfg.workers`` workers (``samples.jobs``).
    """
    centre = np.asarray(frames.attrs["centre_m"], dtype=np.float64)
    grid = make_grid(bounds_m, centre, base.sphere.radius_m, base.depth_max_m, frames.camera,
                     base.voxel_size_m, cfg.max_grid_voxels)
    sphere = sphere_free_voxels(grid, centre, base.sphere.radius_m, cfg.free_margin_m)
    obs = observe_room(grid, frames.depth_m, frames.graph.T_world_cam, frames.camera,
                       base.depth_max_m, cfg.pixel_stride, sphere, cfg.workers, scheduler,
                       progress)
    return RoomVolume(grid=grid, sphere_free=sphere, obs=obs)


def write_dome(path, vol: RoomVolume) -> None:
    """The room's grid and dome surface (what 100% coverage means), for the
    exploration benchmark and the pictures: ``origin_index``, ``shape``,
    ``voxel_size_m``, ``surface`` (sorted flat voxel indices)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, origin_index=vol.grid.origin_index,
                                shape=np.array(vol.grid.shape), voxel_size_m=vol.grid.voxel_size_m,
                                surface=dome_surface(vol.obs).astype(np.int32))


def read_dome(path) -> tuple[Grid, np.ndarray]:
    """(grid, dome surface flat indices) written by ``write_dome``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: dome file not found (run the samples stage)")
    with np.load(path) as z:
        grid = Grid(origin_index=z["origin_index"].astype(np.int64),
                    shape=tuple(int(x) for x in z["shape"]),
                    voxel_size_m=float(z["voxel_size_m"]))
        return grid, z["surface"].astype(np.int64)
