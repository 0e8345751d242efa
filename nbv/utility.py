"""Utility maps (the history encoding) and their partitions (docs/method.md sections 6, 7).

The one place that defines the map's angular grid, the triangular and half-plane
partitions, and the 64 x 64 network inputs. The samples stage, the dataset reader
and the exploration benchmark all call these functions, so what a model is trained
on is what it sees when it explores.

Map layout: a (110, 120) uint8 array, row 0 = top (image up); pixel (i, j) has
azimuth a = (j + 0.5) * 0.9 - 54 degrees (positive right) and elevation
e = 49.5 - (i + 0.5) * 0.9 degrees (positive up); its camera-frame ray is
(cos e sin a, -sin e, cos e cos a). 1 = unexplored (the ray reaches an unknown
voxel through free space, before any occupied one, within the sensor range).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numba
import numpy as np

from .camera import Camera
from .volume import max_steps, traverse

MAP_H, MAP_W = 110, 120
MAP_STEP_DEG = 0.9
MAP_HALF_FOV_H_DEG = 54.0   # 108 degrees horizontally
MAP_HALF_FOV_V_DEG = 49.5   # 99 degrees vertically
INPUT_SIZE = 64


def map_angles_deg(height: int = MAP_H, width: int = MAP_W) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) azimuth and elevation of every map pixel centre, degrees."""
    a = (np.arange(width) + 0.5) * MAP_STEP_DEG - MAP_HALF_FOV_H_DEG
    e = MAP_HALF_FOV_V_DEG - (np.arange(height) + 0.5) * MAP_STEP_DEG
    return np.meshgrid(a, e)


def map_rays_cam() -> np.ndarray:
    """(110, 120, 3) float64 unit ray directions of the map pixels, camera frame."""
    az, el = (np.radians(x) for x in map_angles_deg())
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


def base_gains(utility_map: np.ndarray, halves: bool = False) -> np.ndarray:
    """(4,) sums of the full-resolution map over each triangle (BaseGain) or half
    (BaseGainRec), in direction order up, down, left, right."""
    masks = (half_masks if halves else triangle_masks)(*utility_map.shape)
    return (masks * utility_map[None].astype(np.int64)).sum(axis=(1, 2))


# --------------------------------------------------------------------------- #
# 64 x 64 network inputs
# --------------------------------------------------------------------------- #
def resize_input(image: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(size, size) float32 area-averaged resize (``cv2.INTER_AREA``)."""
    return cv2.resize(np.asarray(image, dtype=np.float32), (size, size),
                      interpolation=cv2.INTER_AREA)


def utility_input(utility_map: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(size, size) float32 network input of a binary map: its INTER_AREA resize,
    clipped to [0, 1] (area averaging rounds 1 up to 1.0000001 in float32)."""
    return np.clip(resize_input(utility_map, size), 0.0, 1.0)


def scaled_depth_box(camera: Camera, size: int = INPUT_SIZE) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the box the camera frustum covers in a size x size
    utility input, edges rounded to the nearest pixel boundary (docs/method.md section 7).

    For the default camera: columns 13.75..51.18 -> 14..51, rows 14.55..46.48 -> 15..46.
    """
    az0 = -np.degrees(np.arctan(camera.cx / camera.fx))
    az1 = np.degrees(np.arctan((camera.width - camera.cx) / camera.fx))
    el0 = np.degrees(np.arctan(camera.cy / camera.fy))           # top edge, positive up
    el1 = -np.degrees(np.arctan((camera.height - camera.cy) / camera.fy))
    col = lambda a: (a + MAP_HALF_FOV_H_DEG) / (2 * MAP_HALF_FOV_H_DEG) * size  # noqa: E731
    row = lambda e: (MAP_HALF_FOV_V_DEG - e) / (2 * MAP_HALF_FOV_V_DEG) * size  # noqa: E731
    return (int(round(row(el0))), int(round(row(el1))), int(round(col(az0))), int(round(col(az1))))


def scaled_depth_input(depth_m: np.ndarray, camera: Camera, size: int = INPUT_SIZE) -> np.ndarray:
    """(size, size) float32 depth (metres) resized into the frustum's box of the
    utility input, zero outside (the CNN2DScaled input)."""
    r0, r1, c0, c1 = scaled_depth_box(camera, size)
    out = np.zeros((size, size), dtype=np.float32)
    out[r0:r1, c0:c1] = cv2.resize(np.asarray(depth_m, dtype=np.float32), (c1 - c0, r1 - r0),
                                   interpolation=cv2.INTER_AREA)
    return out


# --------------------------------------------------------------------------- #
# Ray-traced utility maps
# --------------------------------------------------------------------------- #
def map_rays_world(T_world_cam: np.ndarray) -> np.ndarray:
    """(110 * 120, 3) float64 unit map rays of a camera in world coordinates."""
    return map_rays_cam().reshape(-1, 3) @ np.asarray(T_world_cam)[:3, :3].T


def utility_map_reference(state: np.ndarray, grid, T_world_cam: np.ndarray,
                          max_range_m: float) -> np.ndarray:
    """(110, 120) uint8 utility map of a camera pose in a dense flat ``state``: the
    plain path (walk each whole ray with ``nbv.volume.traverse``, then decide); tests
    and the straightforward samples path use it, ``utility_map`` is the fast one.

    A pixel is 1 when its ray, walking from the camera centre through free voxels,
    reaches an unknown voxel before any occupied one and within ``max_range_m``
    (Euclidean); 0 when it hits an occupied voxel first, stays free to max range,
    or leaves the grid.
    """
    out = np.zeros(MAP_H * MAP_W, dtype=np.uint8)
    buf = np.empty(max_steps(grid, max_range_m, 1.0), dtype=np.int64)
    _utility_kernel(state, np.asarray(T_world_cam, dtype=np.float64)[:3, 3],
                    map_rays_world(T_world_cam), float(max_range_m), grid.origin_index,
                    np.array(grid.shape, dtype=np.int64), 1.0 / grid.voxel_size_m, buf, out)
    return out.reshape(MAP_H, MAP_W)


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
def _gather_kernel(freebits, occbits, o, dirs, t_end, origin, shape, inv_v, buf,
                  F, O, L):
    # Per map ray, the free and occupied frame bits of the voxels it walks,
    # cut where every history stops: at the view's own surface (bit 0
    # occupied) or at a voxel no local frame saw (unknown for all).
    for r in range(dirs.shape[0]):
        n = traverse(o, dirs[r], t_end, origin, shape, inv_v, buf)
        m = 0
        for q in range(n):
            x = buf[q]
            fb = freebits[x]
            ob = occbits[x]
            F[r, m] = fb
            O[r, m] = ob
            m += 1
            if (ob & 1) or (fb == 0 and ob == 0):
                break
        L[r] = m


@numba.njit(cache=True, nogil=True)
def _eval_kernel(F, O, L, masks, out):
    # out[s, r] = utility of ray r for the history whose frame bits are masks[s]
    for s in range(masks.shape[0]):
        h = masks[s]
        for r in range(F.shape[0]):
            val = 0
            for k in range(L[r]):
                if O[r, k] & h:
                    break
                if not (F[r, k] & h):
                    val = 1
                    break
            out[s, r] = val




class ViewRays:
    """The map rays of one view with the frame bits of every voxel they walk.

    Built once per view from dense bit grids of its local frames (bit i = frame
    ``local[i]``; the capture sphere's voxels have every bit free); then
    ``maps(masks)`` gives the utility map of any history drawn from the local
    frames in one pass, without building its state.
    """

    def __init__(self, freebits: np.ndarray, occbits: np.ndarray, grid, T_world_cam: np.ndarray,
                 max_range_m: float):
        steps = max_steps(grid, max_range_m, 1.0)
        n = MAP_H * MAP_W
        self.F = np.zeros((n, steps), dtype=np.uint16)
        self.O = np.zeros((n, steps), dtype=np.uint16)
        self.L = np.zeros(n, dtype=np.int64)
        buf = np.empty(steps, dtype=np.int64)
        _gather_kernel(freebits, occbits, np.asarray(T_world_cam, dtype=np.float64)[:3, 3],
                       map_rays_world(T_world_cam), float(max_range_m), grid.origin_index,
                       np.array(grid.shape, dtype=np.int64), 1.0 / grid.voxel_size_m, buf,
                       self.F, self.O, self.L)

    def maps(self, masks: np.ndarray) -> np.ndarray:
        """(S, 110, 120) uint8 utility maps of the histories ``masks`` (S,) uint16."""
        masks = np.asarray(masks, dtype=np.uint16)
        out = np.zeros((len(masks), MAP_H * MAP_W), dtype=np.uint8)
        _eval_kernel(self.F, self.O, self.L, masks, out)
        return out.reshape(len(masks), MAP_H, MAP_W)


# --------------------------------------------------------------------------- #
# The fast utility map: the reference kernel with the traversal inlined and an early exit
# --------------------------------------------------------------------------- #
@numba.njit(cache=True, nogil=True, error_model="numpy")
def _utility_early_kernel(state, o, dirs, t_end, origin, shape, inv_v, max_n, out):
    """The reference utility kernel with the traversal of ``nbv.volume.traverse``
    inlined: the same arithmetic, so the same voxel sequence, with the same ``t_end`` and
    ``max_n`` bounds, but each ray stops at the voxel that decides it (unknown: 1,
    occupied: 0). Two more savings: the flat index is stepped incrementally, and since
    one step changes one axis, only that axis's bound is checked (a counter of the
    cells left that way); leaving the grid ends the ray as in ``traverse``."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    inf = np.inf
    far = 1 << 62
    p0 = o[0] * inv_v - origin[0]
    p1 = o[1] * inv_v - origin[1]
    p2 = o[2] * inv_v - origin[2]
    i = int(np.floor(p0))
    j = int(np.floor(p1))
    k = int(np.floor(p2))
    if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
        out[:] = 0  # the camera is outside the grid: every ray leaves it at once
        return
    x0 = (i * ny + j) * nz + k
    for r in range(dirs.shape[0]):
        d0 = dirs[r, 0] * inv_v
        d1 = dirs[r, 1] * inv_v
        d2 = dirs[r, 2] * inv_v
        if d0 > 0:
            s0, tm0, td0, left0 = ny * nz, (i + 1 - p0) / d0, 1.0 / d0, nx - 1 - i
        elif d0 < 0:
            s0, tm0, td0, left0 = -ny * nz, (i - p0) / d0, -1.0 / d0, i
        else:
            s0, tm0, td0, left0 = 0, inf, inf, far
        if d1 > 0:
            s1, tm1, td1, left1 = nz, (j + 1 - p1) / d1, 1.0 / d1, ny - 1 - j
        elif d1 < 0:
            s1, tm1, td1, left1 = -nz, (j - p1) / d1, -1.0 / d1, j
        else:
            s1, tm1, td1, left1 = 0, inf, inf, far
        if d2 > 0:
            s2, tm2, td2, left2 = 1, (k + 1 - p2) / d2, 1.0 / d2, nz - 1 - k
        elif d2 < 0:
            s2, tm2, td2, left2 = -1, (k - p2) / d2, -1.0 / d2, k
        else:
            s2, tm2, td2, left2 = 0, inf, inf, far
        x = x0
        val = 0
        n = 0
        t = 0.0
        while t < t_end and n < max_n:
            s = state[x]
            n += 1
            if s == 2:
                break
            if s == 0:
                val = 1
                break
            if tm0 < tm1 and tm0 < tm2:
                if left0 == 0:
                    break
                left0 -= 1
                t = tm0
                x += s0
                tm0 += td0
            elif tm1 < tm2:
                if left1 == 0:
                    break
                left1 -= 1
                t = tm1
                x += s1
                tm1 += td1
            else:
                if left2 == 0:
                    break
                left2 -= 1
                t = tm2
                x += s2
                tm2 += td2
        out[r] = val


_RAYS: dict = {}


def _map_rays_cam_flat() -> np.ndarray:
    """(13200, 3) camera-frame map rays, computed once (``nbv.utility.map_rays_cam``)."""
    if "cam" not in _RAYS:
        _RAYS["cam"] = map_rays_cam().reshape(-1, 3)
    return _RAYS["cam"]


def utility_map(state: np.ndarray, grid, T_world_cam: np.ndarray, max_range_m: float) -> np.ndarray:
    """(110, 120) uint8 utility map of a pose: identical to ``utility_map_reference``
    (same rays, same traversal, same rule; module docstring), several times faster."""
    assert state.dtype == np.uint8 and state.shape == (grid.n_voxels,), state.shape
    T = np.asarray(T_world_cam, dtype=np.float64)
    dirs = _map_rays_cam_flat() @ T[:3, :3].T  # nbv.utility.map_rays_world, rays cached
    out = np.zeros(MAP_H * MAP_W, dtype=np.uint8)
    _utility_early_kernel(state, T[:3, 3], dirs, float(max_range_m), grid.origin_index,
                          np.array(grid.shape, dtype=np.int64), 1.0 / grid.voxel_size_m,
                          max_steps(grid, max_range_m, 1.0), out)
    return out.reshape(MAP_H, MAP_W)
