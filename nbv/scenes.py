"""Scenes: procedural rooms and user meshes, normalised to the world frame.

World frame (docs/method.md section 1): metres, right-handed, z up. A user mesh is
rotated so that its ``up_axis`` becomes +z and scaled by ``unit_scale`` (metres
per mesh unit); it is not translated, so coordinates a user reads in their mesh
(scaled and rotated) are coordinates here. Every scene has a capture centre: the
centre of the 642-view sphere, in free space with at least
``min_capture_clearance_m`` to the nearest surface.

For mesh files without a given centre, the centre is chosen automatically: on a
10 cm grid at ``capture_height_m`` above the mesh's lowest point (taken as the
floor), among the points that have a surface below them, see surfaces in most
horizontal directions (inside a room, not outside a building) and are not inside
geometry (most rays hit front faces), the one with the most clearance wins (ties:
first in grid order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from . import __version__
from .config_data import Base, DataParams, ProceduralRoom
from .io import sha256_file
from .scenefile import (  # noqa: F401  (re-exported: the scene file's names)
    SCENE_MESH,
    SCENE_META,
    Scene,
    SceneError,
    check_mesh_arrays,
    load_mesh_file,
    read_scene,
    write_scene,
)

# Thresholds of the automatic centre choice and the "inside geometry" test.
_GRID_STEP_M = 0.10

# Procedural rooms are generated with the floor at z = 0 and walls at round
# coordinates, i.e. on faces of the 5 cm voxel lattice anchored at the origin, where
# float rounding splits hits between two voxel layers. They are moved off the
# lattice by this fixed sub-voxel offset (recorded in scene.json).
PROCEDURAL_OFFSET_M = (0.0123, 0.0171, 0.0137)
_MIN_HORIZONTAL_HIT_FRACTION = 0.6
_MAX_BACKFACE_FRACTION = 0.5


def min_capture_clearance_m(base: Base, free_margin_m: float) -> float:
    """Smallest free distance around the capture centre: the sphere radius, the free
    margin of docs/method.md section 5 (``samples.free_margin_m``) and the sensor's near
    limit."""
    return base.sphere.radius_m + free_margin_m + base.depth_min_m


# --------------------------------------------------------------------------- #
# Capture centre
# --------------------------------------------------------------------------- #
def _raycaster(mesh: trimesh.Trimesh):
    from .render import raycasting_scene

    return raycasting_scene(mesh)


def _fibonacci_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def probe_points(mesh: trimesh.Trimesh, points_m: np.ndarray, max_range_m: float,
                 n_dirs: int = 64, n_azimuths: int = 36, scene=None) -> dict[str, np.ndarray]:
    """Measure, for each point, what the automatic centre choice needs.

    Args:
        points_m: (N, 3) query points, world metres.
    Returns: dict of (N,) arrays: ``clearance_m`` (distance to the nearest
        surface), ``backface_fraction`` (share of hits on back faces over
        ``n_dirs`` directions: > 0.5 means inside geometry), ``horizontal_hits``
        (share of ``n_azimuths`` horizontal rays that hit within ``max_range_m``)
        and ``floor_below`` (a downward ray hits an upward-facing surface).
    """
    import open3d as o3d

    scene = scene or _raycaster(mesh)
    pts = np.asarray(points_m, dtype=np.float32).reshape(-1, 3)
    n = len(pts)
    clearance = scene.compute_distance(o3d.core.Tensor(pts)).numpy()

    def cast(dirs: np.ndarray):
        origins = np.repeat(pts, len(dirs), axis=0)
        d = np.tile(dirs.astype(np.float32), (n, 1))
        rays = o3d.core.Tensor(np.concatenate([origins, d], axis=1))
        out = scene.cast_rays(rays)
        t = out["t_hit"].numpy().reshape(n, len(dirs))
        normals = out["primitive_normals"].numpy().reshape(n, len(dirs), 3)
        facing = np.einsum("nkc,kc->nk", normals, dirs)
        return t, facing

    t, facing = cast(_fibonacci_directions(n_dirs))
    hit = np.isfinite(t)
    back = (facing > 0) & hit
    backface_fraction = back.sum(1) / np.maximum(hit.sum(1), 1)

    az = 2 * np.pi * (np.arange(n_azimuths) + 0.5) / n_azimuths
    t_h, _ = cast(np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1))
    horizontal_hits = (t_h <= max_range_m).mean(axis=1)

    t_d, facing_d = cast(np.array([[0.0, 0.0, -1.0]]))
    floor_below = np.isfinite(t_d[:, 0]) & (facing_d[:, 0] < 0)
    return {"clearance_m": clearance.astype(np.float64),
            "backface_fraction": backface_fraction,
            "horizontal_hits": horizontal_hits,
            "floor_below": floor_below}


def choose_centre(mesh: trimesh.Trimesh, capture_height_m: float, min_clearance_m: float,
                  max_range_m: float, where: str) -> np.ndarray:
    """Pick the capture centre of a mesh automatically (module docstring)."""
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    z = lo[2] + capture_height_m
    xs = np.arange(lo[0] + _GRID_STEP_M / 2, hi[0], _GRID_STEP_M)
    ys = np.arange(lo[1] + _GRID_STEP_M / 2, hi[1], _GRID_STEP_M)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
    if len(pts) == 0:
        raise SceneError(f"{where}: mesh bounds {lo.round(3).tolist()}..{hi.round(3).tolist()} "
                         "hold no candidate capture centre; is unit_scale right?")
    p = probe_points(mesh, pts, max_range_m)
    ok = (p["floor_below"] & (p["backface_fraction"] <= _MAX_BACKFACE_FRACTION)
          & (p["horizontal_hits"] >= _MIN_HORIZONTAL_HIT_FRACTION))
    if not ok.any():
        raise SceneError(f"{where}: found no point {capture_height_m} m above the floor that "
                         "is inside a room (check up_axis and unit_scale, or give centre_m)")
    clearance = np.where(ok, p["clearance_m"], -np.inf)
    best = int(np.argmax(clearance))
    if clearance[best] < min_clearance_m:
        raise SceneError(
            f"{where}: room too small for the capture sphere: the freest point at "
            f"{capture_height_m} m has {clearance[best]:.3f} m clearance, the sphere needs "
            f"{min_clearance_m:.3f} m (base.sphere.radius_m + samples.free_margin_m + base.depth_min_m)")
    return pts[best]


def validate_centre(mesh: trimesh.Trimesh, centre_m: np.ndarray, min_clearance_m: float,
                    max_range_m: float, where: str) -> None:
    """Raise SceneError unless ``centre_m`` lies inside the mesh bounds, in free
    space, with at least ``min_clearance_m`` to every surface."""
    c = np.asarray(centre_m, dtype=np.float64).reshape(3)
    lo, hi = np.asarray(mesh.bounds)
    if not (np.all(c > lo) and np.all(c < hi)):
        raise SceneError(f"{where}: capture centre {c.round(3).tolist()} is outside the mesh "
                         f"bounds {lo.round(3).tolist()}..{hi.round(3).tolist()}")
    p = probe_points(mesh, c[None], max_range_m)
    if p["backface_fraction"][0] > _MAX_BACKFACE_FRACTION:
        raise SceneError(f"{where}: capture centre {c.round(3).tolist()} is inside geometry "
                         f"({p['backface_fraction'][0]:.0%} of rays from it hit back faces)")
    if p["clearance_m"][0] < min_clearance_m:
        raise SceneError(
            f"{where}: capture centre {c.round(3).tolist()} has {p['clearance_m'][0]:.3f} m "
            f"clearance; the sphere needs {min_clearance_m:.3f} m "
            "(base.sphere.radius_m + samples.free_margin_m + base.depth_min_m)")


# --------------------------------------------------------------------------- #
# Building and storing scenes
# --------------------------------------------------------------------------- #
def procedural_seed(base_seed: int, room_seed: int) -> list[int]:
    """Entropy of a procedural room's generator: the root seed and the room's own."""
    return [int(base_seed), int(room_seed)]


def build_scene(name: str, params: DataParams, root: str | Path = ".") -> Scene:
    """Build room ``name`` of ``params.yaml`` (procedural or from a mesh file).

    Args:
        root: folder that relative mesh paths are resolved against.
    """
    base = params.base
    room = params.scenes.room(name)
    need = min_capture_clearance_m(base, params.samples.free_margin_m)
    if isinstance(room, ProceduralRoom):
        from .procedural import generate_room

        seed = procedural_seed(base.seed, room.seed)
        gen = generate_room(seed, params.scenes.procedural, room.shape,
                            base.sphere.capture_height_m, need)
        offset = np.array(PROCEDURAL_OFFSET_M)
        mesh = gen.mesh.copy()
        mesh.apply_translation(offset)
        centre = np.asarray(gen.centre_m, dtype=np.float64) + offset
        prov = {"source": "procedural", "seed": seed, "shape": gen.shape,
                "generator_offset_m": list(PROCEDURAL_OFFSET_M),
                "openings": gen.openings, "furniture": gen.furniture,
                "footprint_m": np.asarray(gen.footprint.exterior.coords).round(6).tolist()}
        where = f"scenes.procedural_rooms.{name}"
    else:
        path = Path(room.path)
        if not path.is_absolute():
            path = Path(root) / path
        where = f"{path} (scenes.mesh_rooms.{name})"
        mesh = load_mesh_file(path, room.up_axis, room.unit_scale)
        prov = {"source": "mesh", "path": room.path, "sha256": sha256_file(path),
                "up_axis": room.up_axis, "unit_scale": room.unit_scale}
        if room.centre_m is None:
            centre = choose_centre(mesh, base.sphere.capture_height_m, need,
                                   base.depth_max_m, where)
            prov["centre_chosen"] = "automatic"
        else:
            centre = np.asarray(room.centre_m, dtype=np.float64)
            prov["centre_chosen"] = "given"
    validate_centre(mesh, centre, need, base.depth_max_m, where)
    prov.update({
        "room": name,
        "bounds_m": np.asarray(mesh.bounds).round(6).tolist(),
        "centre_m": np.asarray(centre).round(9).tolist(),
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(len(mesh.faces)),
        "code_version": __version__,
    })
    return Scene(name=name, mesh=mesh, centre_m=np.asarray(centre, dtype=np.float64),
                 provenance=prov)
