"""Utility maps (the history encoding) and their partitions (docs/method.md sections 6, 7).

The one place that defines the map's angular grid, the triangular and half-plane
partitions, and the network inputs (64 x 64 by default). The samples stage, the
dataset reader and the exploration benchmark all call these functions, so what a
model is trained on is what it sees when it explores.

Map layout (``MapGeometry``: field of view F_h x F_v degrees at a step of s degrees,
``samples.map_fov_deg`` and ``samples.map_step_deg``): an (F_v / s, F_h / s) uint8
array, row 0 = top (image up); pixel (i, j) has azimuth a = (j + 0.5) * s - F_h / 2
degrees (positive right) and elevation e = F_v / 2 - (i + 0.5) * s degrees (positive
up); its camera-frame ray is (cos e sin a, -sin e, cos e cos a). 1 = unexplored (the
ray reaches an unknown voxel through free space, before any occupied one, within the
sensor range). The authors' map, the default (``DEFAULT_MAP``): 108 x 99 degrees at
0.9 degrees, (110, 120).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numba
import numpy as np

from nbv.common import design
from nbv.common.camera import Camera
from nbv.history.volume import max_steps, traverse, walk_start, walk_step


@dataclass(frozen=True)
class MapGeometry:
    """The utility map's angular grid: field of view ``fov_h_deg`` x ``fov_v_deg``
    (horizontal x vertical, centred on the optical axis) at ``step_deg`` degrees."""

    fov_h_deg: float
    fov_v_deg: float
    step_deg: float

    def __post_init__(self):
        for name in ("fov_h_deg", "fov_v_deg"):
            n = getattr(self, name) / self.step_deg
            if not (self.step_deg > 0 and 0 < getattr(self, name) < 180
                    and abs(n - round(n)) < 1e-6):
                raise ValueError(f"map {name}: {getattr(self, name)} must be in (0, 180) and a "
                                 f"multiple of the step {self.step_deg}")

    @classmethod
    def of(cls, fov_deg, step_deg: float) -> "MapGeometry":
        """From ``samples.map_fov_deg`` ([h, v]) and ``samples.map_step_deg``."""
        return cls(float(fov_deg[0]), float(fov_deg[1]), float(step_deg))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) = (fov_v / step, fov_h / step)."""
        return (int(round(self.fov_v_deg / self.step_deg)),
                int(round(self.fov_h_deg / self.step_deg)))

    @property
    def n_rays(self) -> int:
        return self.shape[0] * self.shape[1]


DEFAULT_MAP = MapGeometry.of(design.IMPLIED["map_fov_deg"], design.IMPLIED["map_step_deg"])
"""The authors' map: 108 x 99 degrees at 0.9 degrees (what files that record no
geometry hold; ``nbv.common.design``)."""
MAP_H, MAP_W = DEFAULT_MAP.shape    # 110, 120
INPUT_SIZE = design.IMPLIED["input_size"]  # 64


def map_angles_deg(geometry: MapGeometry = DEFAULT_MAP) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) azimuth and elevation of every map pixel centre, degrees."""
    height, width = geometry.shape
    a = (np.arange(width) + 0.5) * geometry.step_deg - geometry.fov_h_deg / 2
    e = geometry.fov_v_deg / 2 - (np.arange(height) + 0.5) * geometry.step_deg
    return np.meshgrid(a, e)


def map_rays_cam(geometry: MapGeometry = DEFAULT_MAP) -> np.ndarray:
    """(H, W, 3) float64 unit ray directions of the map pixels, camera frame."""
    az, el = (np.radians(x) for x in map_angles_deg(geometry))
    return np.stack([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)], axis=2)


# --------------------------------------------------------------------------- #
# Partitions
# --------------------------------------------------------------------------- #
@lru_cache(maxsize=8)
def triangle_masks(height: int, width: int) -> np.ndarray:
    """(4, H, W) bool masks of the four triangles cut by the image diagonals.

    Order up, down, left, right. In normalised coordinates x = (j + 0.5)/W - 0.5,
    y = (i + 0.5)/H - 0.5: up where -y >= |x|, down where y >= |x|, left where
    -x >= |y|, right where x >= |y|. Pixels on a diagonal belong to both triangles.
    """
    x = (np.arange(width) + 0.5) / width - 0.5
    y = (np.arange(height) + 0.5) / height - 0.5
    xx, yy = np.meshgrid(x, y)
    masks = np.stack([-yy >= np.abs(xx), yy >= np.abs(xx), -xx >= np.abs(yy), xx >= np.abs(yy)])
    masks.setflags(write=False)
    return masks


@lru_cache(maxsize=8)
def half_masks(height: int, width: int) -> np.ndarray:
    """(4, H, W) bool overlapping halves (top, bottom, left, right) for BaseGainRec."""
    m = np.zeros((4, height, width), dtype=bool)
    m[0, : height // 2] = True
    m[1, height - height // 2:] = True
    m[2, :, : width // 2] = True
    m[3, :, width - width // 2:] = True
    m.setflags(write=False)
    return m


PARTITIONS = {"triangles": triangle_masks, "halves": half_masks}
"""``train.partition``: the four direction masks of a map or input of a given shape."""


def partition_masks(partition: str, height: int, width: int) -> np.ndarray:
    """(4, H, W) bool masks of ``partition`` (triangles or halves), up, down, left, right."""
    try:
        return PARTITIONS[partition](height, width)
    except KeyError:
        raise ValueError(f"train.partition: unknown {partition!r}; known: "
                         f"{', '.join(PARTITIONS)}") from None


def base_gains(utility_map: np.ndarray, halves: bool = False) -> np.ndarray:
    """(4,) sums of the full-resolution map over each triangle (BaseGain) or half
    (BaseGainRec), in direction order up, down, left, right."""
    masks = (half_masks if halves else triangle_masks)(*utility_map.shape)
    return (masks * utility_map[None].astype(np.int64)).sum(axis=(1, 2))


# --------------------------------------------------------------------------- #
# Network inputs (size x size, 64 by default)
# --------------------------------------------------------------------------- #
def resize_input(image: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(size, size) float32 area-averaged resize (``cv2.INTER_AREA``)."""
    return cv2.resize(np.asarray(image, dtype=np.float32), (size, size),
                      interpolation=cv2.INTER_AREA)


def utility_input(utility_map: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(size, size) float32 network input of a binary map: its INTER_AREA resize,
    clipped to [0, 1] (area averaging rounds 1 up to 1.0000001 in float32)."""
    return np.clip(resize_input(utility_map, size), 0.0, 1.0)


def utility_inputs(utility_maps: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(N, size, size) float32: ``utility_input`` of each of (N, H, W) maps, four at a
    time as the channels of one image (OpenCV's INTER_AREA takes at most four; each
    channel is resized on its own, to the same floats, ``tests/test_utility.py``), which
    costs about 60% of one call a map."""
    maps = np.asarray(utility_maps)
    out = np.empty((len(maps), size, size), np.float32)
    for lo in range(0, len(maps), 4):
        block = np.ascontiguousarray(maps[lo:lo + 4].transpose(1, 2, 0), dtype=np.float32)
        if block.shape[2] == 1:
            block = block[:, :, 0]
        r = cv2.resize(block, (size, size), interpolation=cv2.INTER_AREA)
        out[lo:lo + 4] = (r[None] if r.ndim == 2 else r.transpose(2, 0, 1))
    return np.clip(out, 0.0, 1.0, out=out)


def scaled_depth_box(camera: Camera, size: int = INPUT_SIZE,
                     geometry: MapGeometry = DEFAULT_MAP) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the box the camera frustum covers in a size x size
    utility input, edges rounded to the nearest pixel boundary (docs/method.md section 7).
    A map narrower than the frustum gives a box reaching past the input's edges.

    For the default camera and map: columns 13.75..51.18 -> 14..51, rows 14.55..46.48
    -> 15..46.
    """
    az0 = -np.degrees(np.arctan(camera.cx / camera.fx))
    az1 = np.degrees(np.arctan((camera.width - camera.cx) / camera.fx))
    el0 = np.degrees(np.arctan(camera.cy / camera.fy))           # top edge, positive up
    el1 = -np.degrees(np.arctan((camera.height - camera.cy) / camera.fy))
    half_h, half_v = geometry.fov_h_deg / 2, geometry.fov_v_deg / 2
    col = lambda a: (a + half_h) / (2 * half_h) * size  # noqa: E731
    row = lambda e: (half_v - e) / (2 * half_v) * size  # noqa: E731
    return (int(round(row(el0))), int(round(row(el1))), int(round(col(az0))), int(round(col(az1))))


def scaled_depth_input(depth_m: np.ndarray, camera: Camera, size: int = INPUT_SIZE,
                       geometry: MapGeometry = DEFAULT_MAP) -> np.ndarray:
    """(size, size) float32 depth (metres) resized into the frustum's box of the
    utility input, zero outside (the CNN2DScaled input); the part of the box outside
    the input is cut off."""
    r0, r1, c0, c1 = scaled_depth_box(camera, size, geometry)
    box = cv2.resize(np.asarray(depth_m, dtype=np.float32), (c1 - c0, r1 - r0),
                     interpolation=cv2.INTER_AREA)
    out = np.zeros((size, size), dtype=np.float32)
    i0, j0 = max(r0, 0), max(c0, 0)
    i1, j1 = min(r1, size), min(c1, size)
    out[i0:i1, j0:j1] = box[i0 - r0:i1 - r0, j0 - c0:j1 - c0]
    return out


# --------------------------------------------------------------------------- #
# Ray-traced utility maps
# --------------------------------------------------------------------------- #
def map_rays_world(T_world_cam: np.ndarray, geometry: MapGeometry = DEFAULT_MAP) -> np.ndarray:
    """(H * W, 3) float64 unit map rays of a camera in world coordinates."""
    return _map_rays_cam_flat(geometry) @ np.asarray(T_world_cam)[:3, :3].T


def utility_map_reference(state: np.ndarray, grid, T_world_cam: np.ndarray,
                          max_range_m: float, geometry: MapGeometry = DEFAULT_MAP) -> np.ndarray:
    """(H, W) uint8 utility map of a camera pose in a dense flat ``state``: the
    plain path (walk each whole ray with ``nbv.history.volume.traverse``, then decide); tests
    and the straightforward samples path use it, ``utility_map`` is the fast one.

    A pixel is 1 when its ray, walking from the camera centre through free voxels,
    reaches an unknown voxel before any occupied one and within ``max_range_m``
    (Euclidean); 0 when it hits an occupied voxel first, stays free to max range,
    or leaves the grid.
    """
    out = np.zeros(geometry.n_rays, dtype=np.uint8)
    buf = np.empty(max_steps(grid, max_range_m, 1.0), dtype=np.int64)
    _utility_kernel(state, np.asarray(T_world_cam, dtype=np.float64)[:3, 3],
                    map_rays_world(T_world_cam, geometry), float(max_range_m), grid.origin_index,
                    np.array(grid.shape, dtype=np.int64), 1.0 / grid.voxel_size_m, buf, out)
    return out.reshape(geometry.shape)


@numba.njit(cache=True, nogil=True)
def _utility_kernel(state, o, dirs, t_end, origin, shape, inv_v, buf, out):
    for r in range(dirs.shape[0]):
        n = traverse(o, dirs[r], t_end, origin, shape, inv_v, buf)
        val = 0
        for q in range(n):
            s = state[buf[q]]
            if s == 2:
                break
            if s == 0:
                val = 1
                break
        out[r] = val


@numba.njit(cache=True, nogil=True)
def _gather_kernel(freebits, occbits, o, dirs, t_end, origin, shape, inv_v, max_n, F, O, L):
    # Per map ray, the free and occupied frame bits of the voxels along it that can
    # decide a history's pixel, walked as ``traverse`` walks (same voxels, same order,
    # same t_end and max_n bounds) and cut where every history stops: at the view's own
    # surface (bit 0 occupied) or at a voxel no local frame saw (unknown for all).
    # Every history holds the view (bit 0), so a voxel the view saw free and no local
    # frame saw occupied (fb & 1, ob == 0) lets every history through: it is skipped.
    for r in range(dirs.shape[0]):
        inside, x, c, st = walk_start(o, dirs[r], origin, shape, inv_v)
        m = 0
        n = 0
        ok = inside
        while ok and st[0] < t_end and n < max_n:
            n += 1
            fb = freebits[x]
            ob = occbits[x]
            if ob != 0 or not (fb & 1):
                F[r, m] = fb
                O[r, m] = ob
                m += 1
                if (ob & 1) or (fb == 0 and ob == 0):
                    break
            ok, x, st = walk_step(x, c, st)
        L[r] = m


@numba.njit(cache=True, nogil=True)
def _eval_kernel(F, O, L, masks, out):
    # out[r, s] = utility of ray r for the history whose frame bits are masks[s]
    for r in range(F.shape[0]):
        for s in range(masks.shape[0]):
            h = masks[s]
            val = 0
            for k in range(L[r]):
                if O[r, k] & h:
                    break
                if not (F[r, k] & h):
                    val = 1
                    break
            out[r, s] = val


class ViewRays:
    """The map rays of one view with the frame bits of every voxel they walk.

    Built once per view from dense bit grids of its local frames (bit i = frame
    ``local[i]``; the capture sphere's voxels have every bit free); then
    ``maps(masks)`` gives the utility map of any history drawn from the local
    frames in one pass, without building its state.
    """

    def __init__(self, freebits: np.ndarray, occbits: np.ndarray, grid, T_world_cam: np.ndarray,
                 max_range_m: float, geometry: MapGeometry = DEFAULT_MAP):
        steps = max_steps(grid, max_range_m, 1.0)
        self.shape = geometry.shape
        n = geometry.n_rays
        self.F = np.empty((n, steps), dtype=np.uint16)  # row r is read up to L[r] only
        self.O = np.empty((n, steps), dtype=np.uint16)
        self.L = np.zeros(n, dtype=np.int64)
        _gather_kernel(freebits, occbits, np.asarray(T_world_cam, dtype=np.float64)[:3, 3],
                       map_rays_world(T_world_cam, geometry), float(max_range_m),
                       grid.origin_index, np.array(grid.shape, dtype=np.int64),
                       1.0 / grid.voxel_size_m, steps, self.F, self.O, self.L)

    def maps(self, masks: np.ndarray) -> np.ndarray:
        """(S, H, W) uint8 utility maps of the histories ``masks`` (S,) uint16."""
        masks = np.asarray(masks, dtype=np.uint16)
        out = np.empty((self.F.shape[0], len(masks)), dtype=np.uint8)  # ray-major: each
        _eval_kernel(self.F, self.O, self.L, masks, out)  # ray's bits are read once
        return np.ascontiguousarray(out.T).reshape(len(masks), *self.shape)


# --------------------------------------------------------------------------- #
# The fast utility map: the reference kernel with the traversal inlined and an early exit
# --------------------------------------------------------------------------- #
@numba.njit(cache=True, nogil=True, error_model="numpy")
def _utility_early_kernel(state, o, dirs, t_end, origin, shape, inv_v, max_n, out):
    """The reference utility kernel without the voxel buffer: each ray is walked as
    ``traverse`` walks it (``nbv.history.volume.walk_start``, ``walk_step``: the same voxels in
    the same order, with the same ``t_end`` and ``max_n`` bounds) and stops at the voxel
    that decides it (unknown: 1, occupied: 0); leaving the grid ends the ray as in
    ``traverse``."""
    for r in range(dirs.shape[0]):
        inside, x, c, st = walk_start(o, dirs[r], origin, shape, inv_v)
        val = 0
        n = 0
        ok = inside  # the camera outside the grid: every ray leaves it at once
        while ok and st[0] < t_end and n < max_n:
            s = state[x]
            n += 1
            if s == 2:
                break
            if s == 0:
                val = 1
                break
            ok, x, st = walk_step(x, c, st)
        out[r] = val


_RAYS: dict = {}


def _map_rays_cam_flat(geometry: MapGeometry) -> np.ndarray:
    """(H * W, 3) camera-frame map rays, computed once per geometry
    (``nbv.history.utility.map_rays_cam``)."""
    if geometry not in _RAYS:
        _RAYS[geometry] = map_rays_cam(geometry).reshape(-1, 3)
    return _RAYS[geometry]


def utility_map(state: np.ndarray, grid, T_world_cam: np.ndarray, max_range_m: float,
                geometry: MapGeometry = DEFAULT_MAP) -> np.ndarray:
    """(H, W) uint8 utility map of a pose: identical to ``utility_map_reference``
    (same rays, same traversal, same rule; module docstring), several times faster."""
    assert state.dtype == np.uint8 and state.shape == (grid.n_voxels,), state.shape
    T = np.asarray(T_world_cam, dtype=np.float64)
    dirs = map_rays_world(T, geometry)
    out = np.zeros(geometry.n_rays, dtype=np.uint8)
    _utility_early_kernel(state, T[:3, 3], dirs, float(max_range_m), grid.origin_index,
                          np.array(grid.shape, dtype=np.int64), 1.0 / grid.voxel_size_m,
                          max_steps(grid, max_range_m, 1.0), out)
    return out.reshape(geometry.shape)
