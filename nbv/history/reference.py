"""The straightforward numpy paths the fast ones are tested against: one ray, one sample
or one count at a time, in plain numpy where the library uses numba kernels and bit
sets. Slow by design; tests and benchmarks call them, the pipeline never does (the
exploration's own check of its utility maps, ``nbv.history.utility.utility_map_reference``,
is library code and stays beside the map it checks).

- ``traverse_reference``: a ray's voxels, every plane crossing sorted
  (``nbv.history.volume.traverse``);
- ``integrate_reference``: one frame into a dense state, ray by ray
  (``nbv.history.volume.integrate``);
- ``reference_sample``: one sample's utility map and look-ahead gains, integrating the
  history and each direction's frames from scratch (``nbv.history.samples``);
- ``count_unknown_reference``: Count's unknown voxels seen from a pose
  (``nbv.explore.strategies.count_unknown``).
"""

from __future__ import annotations

import numpy as np

from nbv.common.camera import Camera
from nbv.history.oracle import lookahead_frames
from nbv.history.utility import MapGeometry, utility_map_reference
from nbv.history.volume import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    Grid,
    empty_state,
    frame_rays,
    integrate,
    ray_ends,
)


def traverse_reference(o: np.ndarray, d: np.ndarray, t_end: float, grid: Grid) -> np.ndarray:
    """Flat indices of the voxels the ray o + t d enters at t < t_end, in order,
    stopping at the grid boundary: every plane crossing in (0, t_end) sorted, one
    voxel per segment (its midpoint's cell). Plain numpy, for tests."""
    inv_v = 1.0 / grid.voxel_size_m
    p = np.asarray(o) * inv_v - grid.origin_index
    dv = np.asarray(d) * inv_v
    ts = [np.zeros(1)]
    for a in range(3):
        if dv[a] == 0:
            continue
        end = p[a] + t_end * dv[a]
        planes = np.arange(np.floor(min(p[a], end)) + 1, np.ceil(max(p[a], end)))
        t = (planes - p[a]) / dv[a]
        ts.append(t[(t > 0) & (t < t_end)])
    t = np.unique(np.concatenate(ts))
    t_next = np.append(t[1:], t_end)
    mid = (t + t_next) / 2
    cells = np.floor(p[None] + mid[:, None] * dv[None]).astype(np.int64)
    inside = np.all((cells >= 0) & (cells < np.array(grid.shape)), axis=1)
    first_out = np.flatnonzero(~inside)
    if len(first_out):
        cells = cells[: first_out[0]]
    return grid.flat(cells) if len(cells) else np.zeros(0, dtype=np.int64)


def integrate_reference(state: np.ndarray, grid: Grid, depth_m: np.ndarray,
                        T_world_cam: np.ndarray, camera: Camera, depth_max_m: float,
                        pixel_stride: int) -> None:
    """The same as ``integrate``, one ray at a time in numpy (slow; for tests): each ray
    walked to its end of ``ray_ends``, a return occupying the voxel there."""
    o, dirs, depth = frame_rays(depth_m, T_world_cam, camera, pixel_stride)
    inv_v = 1.0 / grid.voxel_size_m
    for d, z, t_end in zip(dirs, depth, ray_ends(dirs, depth, depth_max_m)):
        voxels = traverse_reference(o, d, t_end, grid)
        hv = -1
        if z > 0:
            cell = np.floor((o + t_end * d) * inv_v).astype(np.int64) - grid.origin_index
            if np.all((cell >= 0) & (cell < np.array(grid.shape))):
                hv = int(grid.flat(cell[None])[0])
        free = voxels[(voxels != hv) & (state[voxels] != OCCUPIED)]
        state[free] = FREE
        if hv >= 0:
            state[hv] = OCCUPIED


def reference_sample(depth_m: np.ndarray, T_world_cam: np.ndarray, camera: Camera, grid: Grid,
                     sphere_free: np.ndarray, move: np.ndarray, view: int, history,
                     depth_max_m: float, pixel_stride: int, lookahead: int,
                     geometry: MapGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(utility_map (H, W) uint8, gains (4,) int32) of one sample, integrating the
    history and each direction's look-ahead frames (K = ``lookahead``) from scratch."""
    state = empty_state(grid, sphere_free)
    for f in [view, *history]:
        integrate(state, grid, depth_m[f], T_world_cam[f], camera, depth_max_m, pixel_stride)
    umap = utility_map_reference(state, grid, T_world_cam[view], depth_max_m, geometry)
    base = np.count_nonzero(state == OCCUPIED)
    gains = np.full(4, -1, dtype=np.int32)
    for m in range(4):
        ahead = lookahead_frames(move, view, m, lookahead)
        if not ahead:
            continue
        s2 = state.copy()
        for f in ahead:
            integrate(s2, grid, depth_m[f], T_world_cam[f], camera, depth_max_m, pixel_stride)
        gains[m] = np.count_nonzero(s2 == OCCUPIED) - base
    return umap, gains


def count_unknown_reference(state: np.ndarray, grid, T_world_cam: np.ndarray,
                            rays_cam: np.ndarray, max_range_m: float) -> int:
    """``count_unknown`` one ray at a time in numpy (``nbv.history.reference.traverse_reference``;
    slow, for tests)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    seen: set[int] = set()
    for d in rays_cam @ T[:3, :3].T:
        for x in traverse_reference(T[:3, 3], d, max_range_m, grid):
            if state[x] == OCCUPIED:
                break
            if state[x] == UNKNOWN:
                seen.add(int(x))
    return len(seen)
