"""Our grid against two real implementations on the same frames: OctoMap and Open3D TSDF."""

import numpy as np
import pytest

from nbv.camera import Camera
from nbv.render import render_views
from nbv.scenes import build_scene
from nbv.views import make_view_graph
from nbv.volume import OCCUPIED, UNKNOWN, frame_rays, make_grid, observe_frames, sphere_free_voxels


@pytest.fixture(scope="module")
def room(params):
    """A procedural room, 41 views at 160 x 120 pixels, every pixel integrated."""
    scene = build_scene("room_001", params)
    s = 1 / 4
    cam = Camera(160, 120, 520.40 * s, 520.93 * s, 310.12 * s, 265.40 * s)
    T = make_view_graph(scene.centre_m).T_world_cam[::16]
    depth = render_views(scene.mesh, T, cam, 0.1, 5.5)
    grid = make_grid(scene.mesh.bounds, scene.centre_m, 0.2, 5.5, cam, 0.05)
    obs = observe_frames(grid, depth, T, cam, 5.5, 1,
                         sphere_free_voxels(grid, scene.centre_m, 0.2, 0.05))
    return dict(cam=cam, T=T, depth=depth, grid=grid, state=obs.state(range(len(T))))


def test_octomap_agrees_on_known_voxels(room):
    octomap = pytest.importorskip("octomap")
    tree = octomap.OcTree(0.05)  # same resolution; OctoMap keys are anchored at 0 too
    tree.setProbHit(0.97)  # a hit outweighs the misses: closest to our union rule
    tree.setProbMiss(0.45)
    for depth, T in zip(room["depth"], room["T"]):
        o, dirs, d = frame_rays(depth, T, room["cam"], 1)
        hit = d > 0  # OctoMap has no "free to max range" for rays without a return
        tree.insertPointCloud(o + dirs[hit] * d[hit, None], o, maxrange=-1)
    state, grid = room["state"], room["grid"]
    known = np.flatnonzero(state != UNKNOWN)
    theirs = np.zeros(len(known), dtype=np.uint8)
    for i, p in enumerate(grid.centres_m(known)):
        node = tree.search(p)
        try:
            theirs[i] = 2 if tree.isNodeOccupied(node) else 1
        except Exception:  # not in the tree: unknown to OctoMap
            pass
    both = theirs > 0
    agreement = float((state[known][both] == theirs[both]).mean())
    print(f"OctoMap: {both.sum()} voxels known to both, agreement {agreement:.4f}")
    assert both.sum() > 0.8 * len(known)
    assert agreement >= 0.95


def test_surface_count_matches_open3d_tsdf(room):
    import open3d as o3d

    tsdf_voxel = 0.0125  # finer than ours: its zero-crossing points sample the surface densely
    vbg = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"), attr_dtypes=(o3d.core.float32, o3d.core.float32),
        attr_channels=((1), (1)), voxel_size=tsdf_voxel, block_resolution=16,
        block_count=200_000)
    K = o3d.core.Tensor(room["cam"].K, o3d.core.Dtype.Float64)
    for depth, T in zip(room["depth"], room["T"]):
        ext = o3d.core.Tensor(np.linalg.inv(T), o3d.core.Dtype.Float64)
        img = o3d.t.geometry.Image(o3d.core.Tensor(depth))
        blocks = vbg.compute_unique_block_coordinates(img, K, ext, 1.0, 5.5)
        vbg.integrate(blocks, img, K, ext, 1.0, 5.5)
    # Open3D keeps voxels whose weight *exceeds* the threshold (one frame alone
    # extracts nothing at 1.0), so 0.5 keeps every voxel integrated at least once:
    # the counterpart of the union rule, where one observation suffices.
    points = vbg.extract_point_cloud(weight_threshold=0.5).point.positions.numpy()
    tsdf_surface = len(np.unique(np.floor(points / 0.05).astype(np.int64), axis=0))
    ours = int(np.count_nonzero(room["state"] == OCCUPIED))
    ratio = tsdf_surface / ours
    print(f"TSDF surface voxels {tsdf_surface}, ours {ours}, ratio {ratio:.3f}")
    assert abs(ratio - 1) <= 0.10
