"""The three-state volume: numba vs reference, walls, free space, union rule, coverage."""

import numpy as np
import pytest

from nbv.history.reference import integrate_reference, traverse_reference
from nbv.history.volume import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VolumeError,
    coverage,
    dome_surface,
    empty_state,
    integrate,
    make_grid,
    observe_frames,
    sphere_free_voxels,
)
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

from .conftest import box_room

CENTRE = np.array([0.113, 0.271, 1.5])


@pytest.fixture(scope="module")
def box(small_camera):
    """A 4 x 5 x 3 m box room (walls off voxel boundaries), 42 views at 80 x 60
    pixels, its grid and observations."""
    mesh = box_room((4.02, 5.02, 3.0))
    mesh.apply_translation([0.0, 0.0, 0.013])
    graph = make_view_graph(CENTRE, subdivisions=1, neighbour_radius_m=0.15)
    depth = render_views(mesh, graph.T_world_cam, small_camera, 0.1, 5.5)
    grid = make_grid(mesh.bounds, CENTRE, 0.2, 5.5, small_camera, 0.05)
    sphere = sphere_free_voxels(grid, CENTRE, 0.2, 0.05)
    obs = observe_frames(grid, depth, graph.T_world_cam, small_camera, 5.5, 1, sphere)
    return dict(mesh=mesh, graph=graph, depth=depth, grid=grid, sphere=sphere, obs=obs)


def test_numba_and_reference_agree_voxel_for_voxel(box, small_camera):
    g = box["grid"]
    rng = np.random.default_rng(3)
    for f in rng.choice(box["graph"].n_views, 4, replace=False):
        a = empty_state(g, box["sphere"])
        b = a.copy()
        integrate(a, g, box["depth"][f], box["graph"].T_world_cam[f], small_camera, 5.5, 1)
        integrate_reference(b, g, box["depth"][f], box["graph"].T_world_cam[f], small_camera,
                            5.5, 1)
        assert np.count_nonzero(a == OCCUPIED) > 100
        np.testing.assert_array_equal(a, b)


def test_traversal_visits_face_adjacent_voxels_in_order(box):
    g = box["grid"]
    d = np.array([0.6, -0.3, 0.2])
    vox = traverse_reference(CENTRE, d, 2.0, g)
    cells = np.stack(np.unravel_index(vox, g.shape), axis=1)
    assert np.all(np.abs(np.diff(cells, axis=0)).sum(axis=1) == 1)  # one face at a time
    assert cells[0].tolist() == g.index_of(CENTRE[None])[0].tolist()
    assert cells[-1].tolist() == g.index_of((CENTRE + 2.0 * d * 0.999)[None])[0].tolist()


def _wall_distance(points, mesh):
    lo, hi = mesh.bounds
    return np.minimum(points - lo, hi - points).min(axis=1)


def test_box_walls_become_occupied_and_nothing_lies_behind_them(box):
    g, mesh = box["grid"], box["mesh"]
    state = box["obs"].state(range(box["graph"].n_views))
    occ = np.flatnonzero(state == OCCUPIED)
    centres = g.centres_m(occ)
    # every occupied voxel holds a wall: its centre within half a voxel diagonal
    assert np.all(np.abs(_wall_distance(centres, mesh)) <= 0.05 * np.sqrt(3) / 2 + 1e-9)
    # the walls seen are covered: most voxels holding the wall x = 2.01 near the
    # capture height are occupied
    cells = np.stack(np.unravel_index(np.arange(g.n_voxels), g.shape), axis=1)
    c = (cells + g.origin_index + 0.5) * 0.05
    band = (np.abs(c[:, 0] - 2.01) < 0.025) & (np.abs(c[:, 2] - 1.5) < 0.5) & (np.abs(c[:, 1]) < 1)
    assert band.sum() > 100 and (state[band] == OCCUPIED).mean() > 0.95
    # free space never appears behind a surface: outside the room all is unknown
    outside = np.any((c < mesh.bounds[0] - 0.05) | (c > mesh.bounds[1] + 0.05), axis=1)
    assert outside.sum() > 0 and np.all(state[outside] == UNKNOWN)
    # inside, away from the walls, the dome sees everything as free
    inside = _wall_distance(c, mesh) > 0.1
    assert (state[inside] == FREE).mean() > 0.99


def test_sphere_starts_free(box):
    state = empty_state(box["grid"], box["sphere"])
    centres = box["grid"].centres_m(np.flatnonzero(state == FREE))
    assert np.all(np.linalg.norm(centres - CENTRE, axis=1) <= 0.25 + 1e-12)
    assert len(centres) > 4 / 3 * np.pi * 0.2 ** 3 / 0.05 ** 3


def test_union_rule_is_order_independent_and_matches_frame_by_frame(box, small_camera):
    g, obs = box["grid"], box["obs"]
    frames = [5, 17, 30, 2]
    one = empty_state(g, box["sphere"])
    for f in frames:
        integrate(one, g, box["depth"][f], box["graph"].T_world_cam[f], small_camera, 5.5, 1)
    two = empty_state(g, box["sphere"])
    for f in frames[::-1]:
        integrate(two, g, box["depth"][f], box["graph"].T_world_cam[f], small_camera, 5.5, 1)
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(obs.state(frames), one)
    np.testing.assert_array_equal(obs.occupied(frames), np.flatnonzero(one == OCCUPIED))


def test_coverage(box):
    obs = box["obs"]
    dome = dome_surface(obs)
    assert coverage(obs, range(obs.n_frames), dome) == 1.0
    assert coverage(obs, [], dome) == 0.0
    a = coverage(obs, [0], dome)
    b = coverage(obs, [0, 7], dome)
    c = coverage(obs, [0, 7, 20, 33], dome)
    assert 0 < a <= b <= c < 1


def test_grid_memory_bound_names_the_parameter(small_camera):
    with pytest.raises(VolumeError, match="base.voxel_size_m=0.01"):
        make_grid(np.array([[-5, -5, 0], [5, 5, 3.0]]), CENTRE, 0.2, 5.5, small_camera, 0.01,
                  max_voxels=10_000_000)


def test_grid_is_anchored_at_the_origin(box):
    g = box["grid"]
    assert np.array_equal(g.origin_index, np.floor(g.origin_index * 0.05 / 0.05))
    p = np.array([[0.0, 0.0, 0.0], [0.049, 0.051, 1.0]])
    assert (g.index_of(p) + g.origin_index).tolist() == [[0, 0, 0], [0, 1, 20]]
