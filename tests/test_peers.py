"""Our grid against two real implementations on the same frames: OctoMap and Open3D TSDF."""

import numpy as np
import pytest

from nbv.common.camera import Camera
from nbv.history.volume import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    frame_rays,
    make_grid,
    observe_frames,
    ray_ends,
    sphere_free_voxels,
)
from nbv.scenes.build import build_scene
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

# The peers' room is moved off the voxel lattice: as generated, its floor and the walls
# through its origin lie on lattice faces, where our traversal's back-off puts each in
# one layer (tests/test_faces.py) but Open3D's TSDF zero crossings, which scatter a few
# millimetres about a surface, split it between two layers when voxelised (measured:
# TSDF/ours 1.42, IoU 0.70). Off the lattice both voxelise a surface the same way.
OFF_LATTICE_M = np.array([0.0123, 0.0171, 0.0137])


@pytest.fixture(scope="module")
def room(params):
    """A procedural room moved off the lattice, 41 views at 160 x 120 pixels, every
    pixel integrated."""
    scene = build_scene("room_001", params)
    mesh = scene.mesh.copy()
    mesh.apply_translation(OFF_LATTICE_M)
    centre = scene.centre_m + OFF_LATTICE_M
    s = 1 / 4
    cam = Camera(160, 120, 520.40 * s, 520.93 * s, 310.12 * s, 265.40 * s)
    T = make_view_graph(centre).T_world_cam[::16]
    depth = render_views(mesh, T, cam, 0.1, 5.5)
    grid = make_grid(mesh.bounds, centre, 0.2, 5.5, cam, 0.05)
    sphere = sphere_free_voxels(grid, centre, 0.2, 0.05)
    obs = observe_frames(grid, depth, T, cam, 5.5, 1, sphere)
    return dict(cam=cam, T=T, depth=depth, grid=grid, sphere=sphere,
                state=obs.state(range(len(T))))


def octomap_states(room, prob_miss: float):
    """OctoMap's states on our grid, fed the rays we integrate: returns as hits at the
    points our traversal ends them (0.1 mm before the measured point, ``ray_ends``,
    which keeps a surface on voxel faces in one layer), rays without a return as free
    rays ending at the plane z = 5.5 m (truncated at that point's distance, the end
    voxel marked free: our traversal includes it), and the free capture sphere.
    Returns (flat uint8 states on our grid, the number of voxels OctoMap knows outside
    our grid, how many of those it holds occupied)."""
    octomap = pytest.importorskip("octomap")
    grid = room["grid"]
    tree = octomap.OcTree(0.05)  # same resolution; OctoMap keys are anchored at 0 too
    tree.setProbHit(0.97)
    tree.setProbMiss(prob_miss)
    for p in grid.centres_m(room["sphere"]):
        tree.updateNode(p, False)
    for depth, T in zip(room["depth"], room["T"]):
        o, dirs, d = frame_rays(depth, T, room["cam"], 1)
        hit = d > 0
        t = ray_ends(dirs, d, 5.5)
        tree.insertPointCloud(o + dirs[hit] * t[hit, None], o, maxrange=-1)
        for end in o + dirs[~hit] * 5.5:
            tree.insertPointCloud((o + 2 * (end - o))[None], o,
                                  maxrange=float(np.linalg.norm(end - o)))
            tree.updateNode(end, False)
    # Every leaf (pruned leaves cover 2^k voxels a side), expanded to 5 cm voxels.
    leaves = [(leaf.getCoordinate(), leaf.getSize(), tree.isNodeOccupied(leaf))
              for leaf in tree.begin_leafs()]
    centre = np.array([x[0] for x in leaves])
    size = np.array([x[1] for x in leaves])
    occupied = np.array([x[2] for x in leaves])
    side = np.round(size / 0.05).astype(np.int64)
    theirs = np.zeros(grid.n_voxels, np.uint8)
    outside = outside_occupied = 0
    for k in np.unique(side):
        sel = side == k
        lo = np.floor((centre[sel] - size[sel, None] / 2) / 0.05 + 0.5).astype(np.int64)
        off = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
        cells = (lo[:, None] + off[None]).reshape(-1, 3) - grid.origin_index
        occ = np.repeat(occupied[sel], len(off))
        inside = np.all((cells >= 0) & (cells < np.array(grid.shape)), axis=1)
        outside += int((~inside).sum())
        outside_occupied += int(occ[~inside].sum())
        flat = grid.flat(cells[inside])
        assert not theirs[flat].any()  # leaves do not overlap
        theirs[flat] = np.where(occ[inside], OCCUPIED, FREE)
    return theirs, outside, outside_occupied


def test_octomap_agrees_on_every_voxel_either_knows(room):
    """With a hit that outweighs any number of misses (p_miss 0.4999: 870 misses to
    undo one hit), OctoMap's log-odds fusion behaves as our union rule, and on our grid
    it knows exactly the voxels we know, in the same state: 100% agreement."""
    theirs, outside, outside_occupied = octomap_states(room, prob_miss=0.4999)
    state = room["state"]
    either = (state != UNKNOWN) | (theirs != UNKNOWN)
    print(f"OctoMap: {either.sum()} voxels known to either, "
          f"{(state[either] != theirs[either]).sum()} differ; {outside} known outside our grid")
    assert np.count_nonzero(state == OCCUPIED) > 10_000
    np.testing.assert_array_equal(theirs, state)
    # Beyond our grid OctoMap only follows rays without a return out of the windows.
    assert outside_occupied == 0


def test_octomap_log_odds_turns_a_few_hits_free(room):
    """With p_miss 0.45 (a hit undone by 18 misses) the only differences are voxels
    we hold occupied and OctoMap turned free: the departure the union rule makes on
    purpose (docs/method.md), and it is rare."""
    theirs, _, _ = octomap_states(room, prob_miss=0.45)
    state = room["state"]
    assert np.array_equal(state != UNKNOWN, theirs != UNKNOWN)
    differ = state != theirs
    print(f"OctoMap at p_miss 0.45: {differ.sum()} of {np.count_nonzero(state)} known voxels differ")
    assert differ.any()
    assert np.all(state[differ] == OCCUPIED) and np.all(theirs[differ] == FREE)
    assert differ.sum() <= 1e-4 * np.count_nonzero(state)


@pytest.mark.e2e
def test_surface_matches_open3d_tsdf_voxel_for_voxel(room):
    """Open3D's TSDF surface (zero crossings, voxelised at 5 cm) and our occupied voxels:
    counts within 10%, IoU >= 0.85, >= 99% of ours within one voxel (26-neighbourhood)
    of the TSDF surface and >= 98% of the TSDF surface within one voxel of ours."""
    import open3d as o3d
    from scipy.ndimage import binary_dilation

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
    grid = room["grid"]
    cells = np.unique(np.floor(points / 0.05).astype(np.int64), axis=0) - grid.origin_index
    assert np.all((cells >= 0) & (cells < np.array(grid.shape)))
    tsdf = np.zeros(grid.shape, bool)
    tsdf[tuple(cells.T)] = True
    ours = (room["state"] == OCCUPIED).reshape(grid.shape)
    near = np.ones((3, 3, 3), bool)
    ratio = tsdf.sum() / ours.sum()
    iou = (ours & tsdf).sum() / (ours | tsdf).sum()
    ours_near = (ours & binary_dilation(tsdf, near)).sum() / ours.sum()
    tsdf_near = (tsdf & binary_dilation(ours, near)).sum() / tsdf.sum()
    print(f"TSDF surface voxels {tsdf.sum()}, ours {ours.sum()}, ratio {ratio:.3f}, "
          f"IoU {iou:.3f}, ours within one voxel {ours_near:.4f}, TSDF within one voxel "
          f"{tsdf_near:.4f}")
    assert abs(ratio - 1) <= 0.10
    assert iou >= 0.85
    assert ours_near >= 0.99
    assert tsdf_near >= 0.98
