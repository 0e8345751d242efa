"""Surfaces on voxel faces (docs/method.md section 5): a wall, floor or ceiling lying
exactly on a face of the 5 cm lattice occupies one voxel layer, the one on the side
the rays came from, in every orientation and position (CAD-made meshes put them there)."""

import numpy as np
import pytest
import trimesh

from nbv.history.reference import integrate_reference
from nbv.history.volume import (
    FREE,
    HIT_BACKOFF_M,
    OCCUPIED,
    empty_state,
    integrate,
    make_grid,
    max_ray_length,
    observe_frames,
    ray_ends,
    sphere_free_voxels,
)
from nbv.scenes.frames import DEPTH_STEP_M, quantise_depth
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

V = 0.05


def lattice_box(lo_cells, hi_cells, inward: bool) -> trimesh.Trimesh:
    """A box whose faces lie on lattice faces: its bounds are the decimal multiples
    lo_cells * 0.05 and hi_cells * 0.05 (the nearest doubles, as a file stores them)."""
    lo = np.round(np.asarray(lo_cells) * V, 10)
    hi = np.round(np.asarray(hi_cells) * V, 10)
    box = trimesh.creation.box(bounds=np.stack([lo, hi]))
    if inward:
        box.invert()  # normals face the inside of the room, as a room's walls do
    return box


def observe(mesh, centres, camera, stored: bool = False):
    """Every view of a 42-view sphere around each centre, integrated on the lattice:
    (grid, flat state after all frames, depth, poses, sphere). ``stored``: the depth
    rounded to 0.1 mm steps, as the render file keeps it (``quantise_depth``)."""
    graphs = [make_view_graph(c, subdivisions=1, neighbour_radius_m=0.15) for c in centres]
    T = np.concatenate([g.T_world_cam for g in graphs])
    depth = render_views(mesh, T, camera, 0.1, 5.5)
    if stored:
        depth = quantise_depth(depth)
    grid = make_grid(mesh.bounds, centres[0], 0.2, 5.5, camera, V)
    sphere = np.unique(np.concatenate([sphere_free_voxels(grid, c, 0.2, 0.05) for c in centres]))
    obs = observe_frames(grid, depth, T, camera, 5.5, 1, sphere)
    return grid, obs.state(range(len(T))), depth, T, sphere


def test_a_return_ends_0_1_mm_before_the_measured_point_along_the_ray():
    dirs = np.array([[0.0, 0.0, 1.0], [0.6, -0.4, 1.0], [-1.2, 0.9, 1.0]])
    depth = np.array([2.0, 0.0, 5.4])
    t = ray_ends(dirs, depth, 5.5)
    assert HIT_BACKOFF_M == 1e-4
    assert t[1] == 5.5  # no return: walked to the plane z = 5.5 m
    hit = depth > 0
    back = (depth[hit] - t[hit]) * np.linalg.norm(dirs[hit], axis=1)  # metres along the ray
    np.testing.assert_allclose(back, HIT_BACKOFF_M, rtol=1e-9)


def test_the_back_off_exceeds_the_render_files_depth_rounding(params):
    """Stored depth is rounded to DEPTH_STEP_M in z-depth: half a step along the longest
    pixel ray must stay under the back-off, so a backed-off return is still on the
    camera's side of the surface it hit."""
    assert DEPTH_STEP_M / 2 * max_ray_length(params.base.camera) < HIT_BACKOFF_M


def world_cells(grid, flat):
    return np.stack(np.unravel_index(flat, grid.shape), axis=1) + grid.origin_index


# (lower corner, upper corner) in lattice cells: a 4 x 5 x 3 m room at the origin, one
# with every coordinate negative, one far from the origin (coarser doubles), one
# straddling it, an odd 3.65 x 4.15 x 2.70 m room.
ROOMS = [((-40, -50, 0), (40, 50, 60)),
         ((-127, -161, -83), (-47, -61, -23)),
         ((2003, -1251, 40), (2083, -1151, 100)),
         ((-21, -37, -17), (52, 46, 37))]


@pytest.mark.parametrize("stored", [False, True], ids=["rendered", "stored"])
@pytest.mark.parametrize("rotate", [False, True], ids=["axis-aligned", "rotated-90"])
@pytest.mark.parametrize("cells", ROOMS, ids=["origin", "negative", "far", "odd"])
def test_every_wall_floor_and_ceiling_occupies_one_layer_inside(cells, rotate, stored,
                                                                small_camera):
    """Rendered depth, and depth as the render file stores it (0.1 mm steps)."""
    lo_c, hi_c = (np.array(c) for c in cells)
    mesh = lattice_box(lo_c, hi_c, inward=True)
    if rotate:
        # 90 degrees about a vertical axis through a lattice edge: x and y swap roles
        # and the vertices pick up the rotation's rounding (cos 90 deg = 6e-17).
        pivot = np.round(np.array([lo_c[0] + 7, lo_c[1] + 11, 0]) * V, 10)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1], pivot))
    lo_k = np.round(mesh.bounds[0] / V).astype(np.int64)  # the lattice faces of the walls
    hi_k = np.round(mesh.bounds[1] / V).astype(np.int64)
    assert np.abs(mesh.bounds / V - np.round(mesh.bounds / V)).max() < 1e-9
    # capture centre off the room's middle, 1.5 m above the floor
    centre = (mesh.bounds[0] + mesh.bounds[1]) / 2 + np.array([0.31, -0.17, 0.0])
    centre[2] = mesh.bounds[0, 2] + 1.5
    grid, state, depth, T, sphere = observe(mesh, [centre], small_camera, stored)

    cells_occ = world_cells(grid, np.flatnonzero(state == OCCUPIED))
    inner_lo, inner_hi = lo_k, hi_k - 1  # the voxel layers just inside each surface
    # nothing beyond a surface is occupied (the old rule put about half the hits of a
    # surface on a face into the layer behind it)
    assert np.all((cells_occ >= inner_lo) & (cells_occ <= inner_hi)), "occupied behind a wall"
    # every occupied voxel is in the inside layer of some surface, and each of the six
    # surfaces has its layer filled where it was seen
    on_shell = np.any((cells_occ == inner_lo) | (cells_occ == inner_hi), axis=1)
    assert on_shell.all(), "occupied voxel off the surface layers"
    for a in range(3):
        for k in (inner_lo[a], inner_hi[a]):
            layer = cells_occ[:, a] == k
            assert layer.sum() > 200, (a, k, layer.sum())
    # the whole room inside the shell is known free (no surface split leaves a hole)
    all_cells = world_cells(grid, np.arange(grid.n_voxels))
    interior = np.all((all_cells > inner_lo) & (all_cells < inner_hi), axis=1)
    inside = interior & (np.linalg.norm((all_cells + 0.5) * V - centre, axis=1) < 2.0)
    assert inside.sum() > 10_000 and (state[inside] == FREE).mean() > 0.99

    # the numba kernel and the numpy reference place the same hits on faces
    for f in (17,):  # one frame: the reference walks rays one at a time in numpy
        a = empty_state(grid, sphere)
        b = a.copy()
        integrate(a, grid, depth[f], T[f], small_camera, 5.5, 1)
        integrate_reference(b, grid, depth[f], T[f], small_camera, 5.5, 1)
        assert np.count_nonzero(a == OCCUPIED) > 50
        np.testing.assert_array_equal(a, b)


def test_floor_on_a_face_seen_from_above_is_one_layer_with_either_renderer(small_camera):
    """A view 32 degrees off straight down into a room whose floor lies at z = 2.70 m
    (the upper storey of a CAD house): every floor hit in the layer above the floor,
    with Open3D's and with pyrender's depth (about half of them fell below it)."""
    mesh = lattice_box((-30, -40, 54), (50, 30, 108), inward=True)
    centre = np.array([0.41, -0.27, 2.7 + 1.5])
    g = make_view_graph(centre, subdivisions=1, neighbour_radius_m=0.15)
    view = int(np.argsort(g.T_world_cam[:, 2, 2])[1])  # the most downward after nadir
    assert -0.9 < g.T_world_cam[view, 2, 2] < -0.8
    grid = make_grid(mesh.bounds, centre, 0.2, 5.5, small_camera, V)
    for backend in ("open3d", "pyrender"):
        depth = render_views(mesh, g.T_world_cam[view][None], small_camera, 0.1, 5.5,
                             backend=backend)
        state = empty_state(grid, sphere_free_voxels(grid, centre, 0.2, 0.05))
        integrate(state, grid, depth[0], g.T_world_cam[view], small_camera, 5.5, 1)
        z = world_cells(grid, np.flatnonzero(state == OCCUPIED))[:, 2]
        assert z.min() == 54, (backend, np.unique(z[z < 56], return_counts=True))
        assert (z == 54).sum() > 500, backend  # the floor's layer (and the walls' foot)


def test_thin_slab_seen_from_both_sides_occupies_one_layer_on_each_side(small_camera):
    """A 5 cm slab on lattice faces (x from 0.30 to 0.35 m) seen from a centre on each
    side: the layer before each of its faces is occupied, the slab's own layer is not."""
    slab = lattice_box((6, -30, 0), (7, 30, 50), inward=False)
    floor = lattice_box((-40, -50, -2), (50, 50, 0), inward=False)
    mesh = trimesh.util.concatenate([slab, floor])
    centres = [np.array([-0.83, 0.11, 1.3]), np.array([1.47, -0.09, 1.3])]
    grid, state, _, _, _ = observe(mesh, centres, small_camera)
    cells = world_cells(grid, np.flatnonzero(state == OCCUPIED))
    # the slab's two big faces, away from its edges and from the floor
    face = (np.abs(cells[:, 1]) < 25) & (cells[:, 2] > 3) & (cells[:, 2] < 45)
    face &= (cells[:, 0] >= 3) & (cells[:, 0] <= 10)
    layers, counts = np.unique(cells[face, 0], return_counts=True)
    assert layers.tolist() == [5, 7], (layers, counts)
    assert counts.min() > 300
    # the floor: its top at z = 0 occupies only the layer above it
    floor_cells = cells[cells[:, 2] < 1]
    assert len(floor_cells) > 500 and set(floor_cells[:, 2].tolist()) == {0}
