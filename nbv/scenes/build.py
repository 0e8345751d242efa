"""Scenes: procedural rooms and user meshes, normalised to the world frame.

World frame (docs/method.md section 1): metres, right-handed, z up. A user mesh is
rotated so that its ``up_axis`` becomes +z and scaled by ``unit_scale`` (metres
per mesh unit); it is not translated, so coordinates a user reads in their mesh
(scaled and rotated) are coordinates here. Every scene has a capture centre: the
centre of the 642-view sphere, in free space with at least
``min_capture_clearance_m`` to the nearest surface.

Winding. Depth does not depend on which way a mesh's faces point (both renderers draw
both sides), but the tests below do: a point in free space sees the front of the
surfaces around it. Exporters disagree on winding, so a mesh room's winding is decided
first (``winding_vote``, ``decide_winding``): about 4096 probe points on a grid through
the mesh bounds cast rays in 64 directions; each point votes "front" when most of its
hits are on front faces ("back" when most are on back faces, half each on a tie),
weighted by the fourth power of the share of its rays that hit anything (a point
inside a room, hemmed in by surfaces, weighs much more than one in the open void
around a game level's rooms, which sees the backs of their walls). A weighted front
vote of at least 0.65 keeps the mesh, at most 0.35 flips every face, and anything
between is refused (``scenes.mesh_rooms.<room>.winding`` forces it). Voting by point
rather than by ray keeps a minority of reversed faces (a scan's mixed windings) from
swinging the result when they happen to be large ones.

For mesh files without a given centre, the centre is chosen automatically: on a
10 cm grid at ``capture_height_m`` above the mesh's lowest point (taken as the
floor), among the points that have a surface below them (floor test), see surfaces in
most horizontal directions (inside a room, not outside a building: horizontal test)
and are not inside geometry (at most half of their rays hit back faces: inside-geometry
test), the one with the most clearance wins (ties: first in grid order). The floor
test does not ask which way the surface below faces: the inside-geometry test already
checks facing over 64 directions, and a single reversed floor triangle (scans mix
windings) would otherwise veto every point above it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from nbv import __version__
from nbv.common.config_data import Base, DataParams, HouseRoom, ProceduralRoom
from nbv.common.io import sha256_file
from nbv.scenes.scenefile import (  # noqa: F401  (re-exported: the scene file's names)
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

_MIN_HORIZONTAL_HIT_FRACTION = 0.6
_MAX_BACKFACE_FRACTION = 0.5
_PROBE_DIRS = 64
_PROBE_BATCH = 16384  # points per ray-casting batch (bounds memory on big meshes)

# The winding vote (module docstring).
WINDING_PROBE_POINTS = 4096
"""About this many probe points on a grid through the mesh bounds."""
WINDING_MARGIN = 0.15
"""A weighted front share within this of 0.5 is undecided (refused under ``auto``)."""
_WINDING_WEIGHT_POWER = 4


def min_capture_clearance_m(base: Base, free_margin_m: float) -> float:
    """Smallest free distance around the capture centre: the sphere radius, the free
    margin of docs/method.md section 5 (``samples.free_margin_m``) and the sensor's near
    limit."""
    return base.sphere.radius_m + free_margin_m + base.depth_min_m


_CLEARANCE_KEYS = "base.sphere.radius_m + samples.free_margin_m + base.depth_min_m"


# --------------------------------------------------------------------------- #
# Ray probes
# --------------------------------------------------------------------------- #
def _raycaster(mesh: trimesh.Trimesh):
    from nbv.scenes.render import raycasting_scene

    return raycasting_scene(mesh)


def _fibonacci_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _cast(scene, pts: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) hit distance (inf: no hit) and facing (> 0: the back of a face) of the rays
    from each of the N points in each of the K directions, in batches of points."""
    import open3d as o3d

    dirs = dirs.astype(np.float32)
    n, k = len(pts), len(dirs)
    t = np.empty((n, k), dtype=np.float32)
    facing = np.empty((n, k), dtype=np.float32)
    step = max(1, _PROBE_BATCH * _PROBE_DIRS // k)
    for s in range(0, n, step):
        p = pts[s:s + step]
        rays = np.concatenate([np.repeat(p, k, axis=0), np.tile(dirs, (len(p), 1))], axis=1)
        out = scene.cast_rays(o3d.core.Tensor(rays))
        t[s:s + step] = out["t_hit"].numpy().reshape(len(p), k)
        normals = out["primitive_normals"].numpy().reshape(len(p), k, 3)
        facing[s:s + step] = np.einsum("nkc,kc->nk", normals, dirs)
    return t, facing


def probe_points(mesh: trimesh.Trimesh, points_m: np.ndarray, max_range_m: float,
                 n_dirs: int = _PROBE_DIRS, n_azimuths: int = 36,
                 scene=None) -> dict[str, np.ndarray]:
    """Measure, for each point, what the automatic centre choice needs.

    Args:
        points_m: (N, 3) query points, world metres.
        scene: an Open3D ``RaycastingScene`` of ``mesh`` to reuse (built when None).
    Returns: dict of (N,) arrays: ``clearance_m`` (distance to the nearest
        surface), ``backface_fraction`` (share of hits on back faces over
        ``n_dirs`` directions: > 0.5 means inside geometry), ``horizontal_hits``
        (share of ``n_azimuths`` horizontal rays that hit within ``max_range_m``)
        and ``floor_below`` (a ray straight down hits a surface, whichever way it
        faces: module docstring).
    """
    import open3d as o3d

    scene = scene or _raycaster(mesh)
    pts = np.asarray(points_m, dtype=np.float32).reshape(-1, 3)
    clearance = np.concatenate([
        scene.compute_distance(o3d.core.Tensor(pts[s:s + _PROBE_BATCH])).numpy()
        for s in range(0, len(pts), _PROBE_BATCH)]) if len(pts) else np.zeros(0, np.float32)

    t, facing = _cast(scene, pts, _fibonacci_directions(n_dirs))
    hit = np.isfinite(t)
    back = (facing > 0) & hit
    backface_fraction = back.sum(1) / np.maximum(hit.sum(1), 1)

    az = 2 * np.pi * (np.arange(n_azimuths) + 0.5) / n_azimuths
    t_h, _ = _cast(scene, pts, np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1))
    horizontal_hits = (t_h <= max_range_m).mean(axis=1)

    t_d, _ = _cast(scene, pts, np.array([[0.0, 0.0, -1.0]]))
    floor_below = np.isfinite(t_d[:, 0])
    return {"clearance_m": clearance.astype(np.float64),
            "backface_fraction": backface_fraction,
            "horizontal_hits": horizontal_hits,
            "floor_below": floor_below}


# --------------------------------------------------------------------------- #
# Winding
# --------------------------------------------------------------------------- #
def winding_probe_grid(bounds_m: np.ndarray, n_points: int = WINDING_PROBE_POINTS) -> np.ndarray:
    """(M, 3) cell centres of a grid of cubic cells, about ``n_points`` of them, filling
    ``bounds_m`` (at least one cell along a flat axis)."""
    lo, hi = np.asarray(bounds_m, dtype=np.float64)
    ext = np.maximum(hi - lo, 1e-9)
    step = (np.prod(np.maximum(ext, ext.max() * 1e-3)) / n_points) ** (1 / 3)
    counts = np.clip(np.round(ext / step), 1, None).astype(int)
    axes = [lo[i] + (np.arange(counts[i]) + 0.5) * ext[i] / counts[i] for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def winding_vote(mesh: trimesh.Trimesh, scene=None,
                 n_points: int = WINDING_PROBE_POINTS) -> dict:
    """The winding vote (module docstring).

    Returns: ``front_vote`` (the weighted share of probe points that see mostly front
    faces: near 1 for a mesh whose faces point into its free space, near 0 for a
    reversed one; the figure decided on), ``front_hits`` (the share of all rays' hits on
    front faces, unweighted), ``probe_points`` and ``rays`` (rays cast).
    """
    scene = scene or _raycaster(mesh)
    pts = winding_probe_grid(mesh.bounds, n_points).astype(np.float32)
    t, facing = _cast(scene, pts, _fibonacci_directions(_PROBE_DIRS))
    hit = np.isfinite(t)
    n_hit, n_front = hit.sum(1), (hit & (facing < 0)).sum(1)
    weight = (n_hit / _PROBE_DIRS) ** _WINDING_WEIGHT_POWER
    mostly_front = np.sign(2 * n_front - n_hit) * 0.5 + 0.5  # 1, 0, or 0.5 on a tie
    total = float(weight.sum())
    return {"front_vote": round(float((weight * mostly_front).sum() / total), 4) if total else 0.5,
            "front_hits": round(float(n_front.sum() / max(int(n_hit.sum()), 1)), 4),
            "probe_points": int(len(pts)), "rays": int(t.size)}


def decide_winding(vote: dict, setting: str, where: str, key: str) -> str:
    """``keep`` or ``flip`` for a mesh with this ``winding_vote``: forced by ``setting``
    (``keep``/``flip``) or, under ``auto``, decided with ``WINDING_MARGIN``; raise
    SceneError (naming ``where``, the measured shares and ``key``) when undecided."""
    if setting in ("keep", "flip"):
        return setting
    front = vote["front_vote"]
    if front >= 0.5 + WINDING_MARGIN:
        return "keep"
    if front <= 0.5 - WINDING_MARGIN:
        return "flip"
    raise SceneError(
        f"{where}: cannot tell which way the faces point (winding test): of "
        f"{vote['probe_points']} probe points (weighted by how enclosed they are), {front:.0%} "
        f"see mostly front faces and {1 - front:.0%} mostly back faces ({vote['front_hits']:.0%} "
        f"of all ray hits on front faces); a mesh whose faces point into its rooms scores at "
        f"least {0.5 + WINDING_MARGIN:.0%}, a reversed one at most {0.5 - WINDING_MARGIN:.0%}. "
        f"Set {key} to keep or flip, or make the mesh's winding consistent")


def flipped(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of ``mesh`` with every face's winding reversed (normals inverted)."""
    out = mesh.copy()
    out.invert()
    return out


# --------------------------------------------------------------------------- #
# Capture centre
# --------------------------------------------------------------------------- #
def _key(room_key: str, leaf: str) -> str:
    return f"{room_key}.{leaf}" if room_key else leaf


def choose_centre(mesh: trimesh.Trimesh, capture_height_m: float, min_clearance_m: float,
                  max_range_m: float, where: str, room_key: str = "",
                  scene=None) -> np.ndarray:
    """Pick the capture centre of a mesh automatically (module docstring).

    Args:
        room_key: the room's key in params.yaml (``scenes.mesh_rooms.<room>``), named
            in the errors.
        scene: an Open3D ``RaycastingScene`` of ``mesh`` to reuse.
    """
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    z = lo[2] + capture_height_m
    xs = np.arange(lo[0] + _GRID_STEP_M / 2, hi[0], _GRID_STEP_M)
    ys = np.arange(lo[1] + _GRID_STEP_M / 2, hi[1], _GRID_STEP_M)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
    scale_keys = f"{_key(room_key, 'up_axis')} and {_key(room_key, 'unit_scale')}"
    if len(pts) == 0:
        raise SceneError(f"{where}: mesh bounds {lo.round(3).tolist()}..{hi.round(3).tolist()} "
                         f"hold no candidate capture centre on a {_GRID_STEP_M} m grid; check "
                         f"{scale_keys}")
    p = probe_points(mesh, pts, max_range_m, scene=scene)
    floor = p["floor_below"]
    solid_ok = p["backface_fraction"] <= _MAX_BACKFACE_FRACTION
    horiz_ok = p["horizontal_hits"] >= _MIN_HORIZONTAL_HIT_FRACTION
    ok = floor & solid_ok & horiz_ok
    if not ok.any():
        free = floor & solid_ok
        figures = [f"of {len(pts)} points on a {_GRID_STEP_M} m grid, {int(floor.sum())} have "
                   "a surface below (floor test)"]
        if floor.any():
            figures.append(
                f"of those {int(free.sum())} are not inside geometry (inside-geometry test: at "
                f"most {_MAX_BACKFACE_FRACTION:.0%} of rays on back faces; lowest measured "
                f"{float(p['backface_fraction'][floor].min()):.0%})")
        if free.any():
            figures.append(
                f"and none of those sees surfaces within {max_range_m} m in at least "
                f"{_MIN_HORIZONTAL_HIT_FRACTION:.0%} of horizontal directions (horizontal "
                f"test; best {float(p['horizontal_hits'][free].max()):.0%})")
        raise SceneError(
            f"{where}: found no point {capture_height_m} m above the floor (z = {z:.3f} m, "
            f"{capture_height_m} m above the mesh's lowest point) that is inside a room: "
            f"{'; '.join(figures)}. Check {scale_keys}, {_key(room_key, 'winding')}, "
            f"base.sphere.capture_height_m, or give {_key(room_key, 'centre_m')}")
    clearance = np.where(ok, p["clearance_m"], -np.inf)
    best = int(np.argmax(clearance))
    if clearance[best] < min_clearance_m:
        raise SceneError(
            f"{where}: room too small for the capture sphere (clearance test): the freest "
            f"point at {capture_height_m} m has {clearance[best]:.3f} m clearance, the sphere "
            f"needs {min_clearance_m:.3f} m ({_CLEARANCE_KEYS}); check "
            f"{_key(room_key, 'unit_scale')} or give {_key(room_key, 'centre_m')}")
    return pts[best]


def validate_centre(mesh: trimesh.Trimesh, centre_m: np.ndarray, min_clearance_m: float,
                    max_range_m: float, where: str, centre_key: str = "centre_m",
                    winding_key: str | None = "winding", scene=None) -> None:
    """Raise SceneError unless ``centre_m`` lies inside the mesh bounds, in free
    space, with at least ``min_clearance_m`` to every surface.

    Args:
        centre_key, winding_key: the params.yaml keys named in the errors (the one
            that sets the centre; the mesh's winding, None for a procedural room).
        scene: an Open3D ``RaycastingScene`` of ``mesh`` to reuse.
    """
    c = np.asarray(centre_m, dtype=np.float64).reshape(3)
    lo, hi = np.asarray(mesh.bounds)
    if not (np.all(c > lo) and np.all(c < hi)):
        raise SceneError(f"{where}: capture centre {c.round(3).tolist()} is outside the mesh "
                         f"bounds {lo.round(3).tolist()}..{hi.round(3).tolist()} (bounds test); "
                         f"change {centre_key}")
    p = probe_points(mesh, c[None], max_range_m, scene=scene)
    back = p["backface_fraction"][0]
    if back > _MAX_BACKFACE_FRACTION:
        hint = (f"; or, if the mesh's faces point away from its rooms, {winding_key}"
                if winding_key else "")
        raise SceneError(f"{where}: capture centre {c.round(3).tolist()} is inside geometry "
                         f"(inside-geometry test: {back:.0%} of rays from it hit back faces, at "
                         f"most {_MAX_BACKFACE_FRACTION:.0%} allowed); change {centre_key}{hint}")
    if p["clearance_m"][0] < min_clearance_m:
        raise SceneError(
            f"{where}: capture centre {c.round(3).tolist()} has {p['clearance_m'][0]:.3f} m "
            f"clearance (clearance test); the sphere needs {min_clearance_m:.3f} m "
            f"({_CLEARANCE_KEYS}); change {centre_key}")


# --------------------------------------------------------------------------- #
# Building and storing scenes
# --------------------------------------------------------------------------- #
def procedural_seed(base_seed: int, room_seed: int) -> list[int]:
    """Entropy of a procedural room's generator: the root seed and the room's own."""
    return [int(base_seed), int(room_seed)]


def load_user_mesh(entry, key: str, root: str | Path = "."):
    """A user's mesh file (a ``scenes.mesh_rooms`` or ``scenes.houses`` entry: ``path``,
    ``up_axis``, ``unit_scale``, ``winding``) in the world frame, its winding decided
    (module docstring): (mesh, its Open3D raycasting scene, ``where`` for errors,
    provenance). Errors name ``key``'s leaves.

    Args:
        root: folder that a relative path is resolved against.
    """
    path = Path(entry.path)
    if not path.is_absolute():
        path = Path(root) / path
    where = f"{path} ({key})"
    try:
        mesh = load_mesh_file(path, entry.up_axis, entry.unit_scale)
    except SceneError as exc:
        raise SceneError(f"{exc} ({key}.path)") from None
    raycaster = _raycaster(mesh)
    vote = winding_vote(mesh, raycaster)
    decided = decide_winding(vote, entry.winding, where, f"{key}.winding")
    if decided == "flip":
        mesh = flipped(mesh)
        raycaster = _raycaster(mesh)
    prov = {"source": "mesh", "path": entry.path, "sha256": sha256_file(path),
            "up_axis": entry.up_axis, "unit_scale": entry.unit_scale,
            "winding": {"setting": entry.winding, "decided": decided, **vote}}
    return mesh, raycaster, where, prov


def build_scene(name: str, params: DataParams, root: str | Path = ".") -> Scene:
    """Build room ``name`` of ``params.yaml`` (procedural or from a mesh file).

    A mesh room's winding is decided first (module docstring); its ``scene.json``
    records it under ``winding`` (the setting, the decision and the vote). Procedural
    rooms are generated with their faces pointing into the room and are not voted on.

    Args:
        root: folder that relative mesh paths are resolved against.
    """
    base = params.base
    room = params.scenes.room(name)
    if isinstance(room, HouseRoom):
        raise SceneError(f"scenes.house_rooms.{name}: a house room is built from its house's "
                         "folder (nbv.scenes.houses.house_room_scene; the scenes stage's --house)")
    need = min_capture_clearance_m(base, params.samples.free_margin_m)
    if isinstance(room, ProceduralRoom):
        from nbv.scenes.procedural import generate_room

        seed = procedural_seed(base.seed, room.seed)
        where = f"scenes.procedural_rooms.{name}"
        gen = generate_room(seed, params.scenes.procedural, room.shape,
                            base.sphere.capture_height_m, need, room=room, room_key=where)
        # The floor at z = 0 and the walls through the origin lie on faces of the voxel
        # lattice; the traversal's back-off (nbv.history.volume.HIT_BACKOFF_M) handles them.
        mesh = gen.mesh.copy()
        centre = np.asarray(gen.centre_m, dtype=np.float64)
        prov = {"source": "procedural", "seed": seed, "shape": gen.shape,
                "openings": gen.openings, "furniture": gen.furniture,
                "footprint_m": np.asarray(gen.footprint.exterior.coords).round(6).tolist()}
        if getattr(gen, "structures", None):  # columns and partitions (none by default)
            prov["structures"] = gen.structures
        keys = {"centre_key": f"{where}.seed (the generator's centre)", "winding_key": None}
        raycaster = None
    else:
        key = f"scenes.mesh_rooms.{name}"
        mesh, raycaster, where, prov = load_user_mesh(room, key, root)
        keys = {"centre_key": f"{key}.centre_m", "winding_key": f"{key}.winding"}
        if room.centre_m is None:
            centre = choose_centre(mesh, base.sphere.capture_height_m, need,
                                   base.depth_max_m, where, key, scene=raycaster)
            prov["centre_chosen"] = "automatic"
        else:
            centre = np.asarray(room.centre_m, dtype=np.float64)
            prov["centre_chosen"] = "given"
    validate_centre(mesh, centre, need, base.depth_max_m, where, scene=raycaster, **keys)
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
