"""Depth rendering behind one signature (docs/method.md section 4).

Both backends return float32 **z-depth** in metres with 0 for no return (the ray
missed, or the hit is nearer than ``depth_min_m`` or farther than ``depth_max_m``).
Pixel (u, v) is the ray through the pixel centre (u + 0.5, v + 0.5); camera frame
OpenCV (x right, y down, z forward); poses are ``T_world_cam``.

* ``open3d``: Embree ``RaycastingScene`` on the CPU, no GL. Ray directions are built
  with camera z = 1, so ``t_hit`` is z-depth.
* ``pyrender``: OpenGL rasterisation (OSMesa on a CPU machine, EGL with a GPU).
  Triangles are drawn with both windings and the linearised depth buffer is z-depth.
* ``auto`` (the default, ``choose_backend``): pyrender for meshes of at most
  ``AUTO_PYRENDER_MAX_FACES`` faces (3 to 6 times faster than open3d on a procedural
  room or the MORSE apartment here), open3d above (OSMesa rasterises on the CPU and
  slows with the face count: 1.6 times open3d's frame time at 1.2M faces). The render
  file records the backend that ran.
"""

from __future__ import annotations

import hashlib
import os
import threading
from typing import Protocol

import numpy as np
import trimesh

from nbv.common.camera import Camera

BACKENDS = ("open3d", "pyrender")
AUTO_PYRENDER_MAX_FACES = 200_000
"""``render.backend: auto`` renders meshes of at most this many faces with pyrender
(docs/rendering.md "Render backends": pyrender's CPU frame time grows with the faces, open3d's
barely)."""


def choose_backend(setting: str, mesh: trimesh.Trimesh) -> str:
    """The backend ``render.backend`` names; ``auto``: pyrender up to
    ``AUTO_PYRENDER_MAX_FACES`` faces, open3d above."""
    if setting != "auto":
        return setting
    return "pyrender" if len(mesh.faces) <= AUTO_PYRENDER_MAX_FACES else "open3d"


class DepthRenderer(Protocol):
    def render(self, T_world_cam: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth in metres, 0 where no return, for one 4x4 pose."""


def raycasting_scene(mesh: trimesh.Trimesh):
    """An Open3D ``RaycastingScene`` holding ``mesh`` (world metres)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    tmesh = o3d.t.geometry.TriangleMesh()
    tmesh.vertex.positions = o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32))
    tmesh.triangle.indices = o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.int32))
    scene.add_triangles(tmesh)
    return scene


def clip_depth(depth_m: np.ndarray, depth_min_m: float, depth_max_m: float) -> np.ndarray:
    """Sensor model: float32 z-depth with 0 outside [depth_min_m, depth_max_m] or non-finite."""
    d = np.asarray(depth_m, dtype=np.float32)
    ok = (d >= depth_min_m) & (d <= depth_max_m)  # False for inf and nan
    return np.where(ok, d, np.float32(0.0))


class Open3DRenderer:
    """Embree ray casting on the CPU."""

    def __init__(self, mesh: trimesh.Trimesh, camera: Camera, depth_min_m: float,
                 depth_max_m: float, nthreads: int = 0):
        self.scene = raycasting_scene(mesh)
        self.camera = camera
        self.depth_min_m, self.depth_max_m = depth_min_m, depth_max_m
        self.nthreads = nthreads
        self._dirs_cam = camera.pixel_rays().reshape(-1, 3).astype(np.float32)
        self._rays = np.empty((len(self._dirs_cam), 6), dtype=np.float32)

    def render(self, T_world_cam: np.ndarray) -> np.ndarray:
        import open3d as o3d

        T = np.asarray(T_world_cam, dtype=np.float64)
        assert T.shape == (4, 4), T.shape
        rays = self._rays
        rays[:, :3] = T[:3, 3]
        np.matmul(self._dirs_cam, T[:3, :3].T.astype(np.float32), out=rays[:, 3:])
        t = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays),
                                 nthreads=self.nthreads)["t_hit"].numpy()
        depth = t.reshape(self.camera.height, self.camera.width)
        return clip_depth(depth, self.depth_min_m, self.depth_max_m)


# OpenCV camera (y down, z forward) -> OpenGL camera (y up, looking down -z).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def _import_pyrender(platform: str):
    current = os.environ.get("PYOPENGL_PLATFORM")
    import sys

    if "OpenGL" in sys.modules and current not in (None, platform):
        raise RuntimeError(f"render.pyrender_platform={platform!r}, but OpenGL was already "
                           f"loaded for {current!r} in this process")
    os.environ["PYOPENGL_PLATFORM"] = platform
    np.infty = np.inf  # pyrender 0.1.45 uses np.infty, removed in numpy 2
    import pyrender

    return pyrender


class PyrenderRenderer:
    """OpenGL rasterisation through pyrender's offscreen renderer."""

    def __init__(self, mesh: trimesh.Trimesh, camera: Camera, depth_min_m: float,
                 depth_max_m: float, platform: str = "osmesa"):
        pyrender = _import_pyrender(platform)
        self.camera = camera
        self.depth_min_m, self.depth_max_m = depth_min_m, depth_max_m
        # pyrender's depth-only pass culls back faces whatever the material says,
        # so every triangle is drawn twice, once per winding (ray casting has no culling).
        # Positions and indices only: depth needs no normals, and Mesh.from_trimesh's
        # per-face normals and unshared vertices took 9 s at 1.5M faces (0.2 s this way).
        faces = np.asarray(mesh.faces)
        both_sides = pyrender.Primitive(
            positions=np.asarray(mesh.vertices, dtype=np.float32),
            indices=np.concatenate([faces, faces[:, ::-1]]).astype(np.uint32),
            mode=pyrender.constants.GLTF.TRIANGLES)
        self.scene = pyrender.Scene()
        self.scene.add(pyrender.Mesh([both_sides]))
        cam = pyrender.IntrinsicsCamera(camera.fx, camera.fy, camera.cx, camera.cy,
                                        znear=min(0.05, depth_min_m / 2), zfar=depth_max_m + 1.0)
        self.cam_node = self.scene.add(cam, pose=np.eye(4))
        try:
            self.renderer = pyrender.OffscreenRenderer(camera.width, camera.height)
        except Exception as exc:
            raise RuntimeError(
                f"pyrender could not open an offscreen context on {platform!r} "
                f"(render.pyrender_platform); OSMesa needs Debian's libosmesa6, EGL a GPU "
                f"driver: {type(exc).__name__}: {exc}") from exc
        self._flags = pyrender.RenderFlags.DEPTH_ONLY

    def render(self, T_world_cam: np.ndarray) -> np.ndarray:
        T = np.asarray(T_world_cam, dtype=np.float64)
        assert T.shape == (4, 4), T.shape
        self.scene.set_pose(self.cam_node, T @ _CV_TO_GL)
        depth = self.renderer.render(self.scene, flags=self._flags)
        return clip_depth(depth, self.depth_min_m, self.depth_max_m)

    def close(self) -> None:
        self.renderer.delete()


def make_renderer(mesh: trimesh.Trimesh, camera: Camera, depth_min_m: float, depth_max_m: float,
                  backend: str = "open3d", pyrender_platform: str = "osmesa",
                  nthreads: int = 0) -> DepthRenderer:
    """A depth renderer for ``mesh``; ``backend`` is ``open3d`` or ``pyrender``."""
    if backend == "open3d":
        return Open3DRenderer(mesh, camera, depth_min_m, depth_max_m, nthreads=nthreads)
    if backend == "pyrender":
        return PyrenderRenderer(mesh, camera, depth_min_m, depth_max_m, platform=pyrender_platform)
    raise ValueError(f"render.backend: expected one of {list(BACKENDS)}, got {backend!r}")


# --------------------------------------------------------------------------- #
# Rendering every view of a room, optionally over worker processes
# --------------------------------------------------------------------------- #
_LOCAL = threading.local()


def _render_chunk(shared: dict, job) -> np.ndarray:
    """Depth of one chunk of poses. Each thread of a worker builds its renderer for
    ``shared`` once and keeps it while ``shared["key"]`` (a digest of the mesh and the
    settings) is unchanged: a Dask worker lives across rooms and runs tasks in several
    threads (an OpenGL context and Open3D's ray buffer serve one thread)."""
    if getattr(_LOCAL, "key", None) != shared["key"]:
        if hasattr(getattr(_LOCAL, "renderer", None), "close"):
            _LOCAL.renderer.close()  # an OpenGL context of an earlier room
        _LOCAL.key = _LOCAL.renderer = None
        mesh = trimesh.Trimesh(vertices=shared["vertices"], faces=shared["faces"], process=False)
        _LOCAL.renderer = make_renderer(mesh, shared["camera"], shared["depth_min_m"],
                                        shared["depth_max_m"], shared["backend"],
                                        shared["platform"], nthreads=1)
        _LOCAL.key = shared["key"]
    return np.stack([_LOCAL.renderer.render(T) for T in job])


def render_views(mesh: trimesh.Trimesh, T_world_cam: np.ndarray, camera: Camera,
                 depth_min_m: float, depth_max_m: float, backend: str = "open3d",
                 pyrender_platform: str = "osmesa", jobs: int = 1, progress: bool = False,
                 desc: str = "render", scheduler=None) -> np.ndarray:
    """Render every pose: (N, H, W) float32 z-depth, metres, 0 = no return.

    ``jobs`` > 1 spreads the views over that many worker processes (each builds
    its own renderer; Open3D then uses one thread per worker); a ``scheduler``
    (``nbv.common.runner.map_chunks``) sends chunks of 16 views to a Dask cluster instead.
    The result depends on neither.
    """
    from tqdm import tqdm

    T = np.asarray(T_world_cam, dtype=np.float64)
    assert T.ndim == 3 and T.shape[1:] == (4, 4), T.shape
    out = np.empty((len(T), camera.height, camera.width), dtype=np.float32)
    bar = tqdm(total=len(T), desc=desc, unit="view", disable=not progress, mininterval=1.0)
    if jobs <= 1 and not scheduler:
        r = make_renderer(mesh, camera, depth_min_m, depth_max_m, backend, pyrender_platform)
        for i, pose in enumerate(T):
            out[i] = r.render(pose)
            bar.update(1)
    else:
        from nbv.common.runner import map_chunks

        chunk = 16
        starts = range(0, len(T), chunk)
        shared = {"vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces),
                  "camera": camera, "depth_min_m": depth_min_m, "depth_max_m": depth_max_m,
                  "backend": backend, "platform": pyrender_platform}
        digest = hashlib.sha256(repr({k: v for k, v in shared.items()
                                      if k not in ("vertices", "faces")}).encode())
        for k in ("vertices", "faces"):
            digest.update(np.ascontiguousarray(shared[k]).tobytes())
        shared["key"] = digest.hexdigest()
        parts = map_chunks(_render_chunk, shared, [T[s:s + chunk] for s in starts], jobs,
                           scheduler,
                           progress=lambda i: bar.update(min(chunk, len(T) - starts[i])),
                           start_method="spawn")
        for s, depth in zip(starts, parts):
            out[s:s + len(depth)] = depth
    bar.close()
    return out
