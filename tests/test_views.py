"""The 642 viewpoints: conventions pinned and the shared conformance table reproduced."""

import json

import numpy as np
import pytest

from nbv.common.names import DIRECTIONS
from nbv.scenes.views import NO_MOVE, make_view_graph, outward_rotations

from .conftest import CONFORMANCE


@pytest.fixture(scope="module")
def graph():
    return make_view_graph()


def test_count_radius_and_outward_axes(graph):
    assert graph.n_views == 642
    np.testing.assert_allclose(np.linalg.norm(graph.positions_m, axis=1), 0.20, atol=1e-12)
    z = graph.R_world_cam[:, :, 2]
    np.testing.assert_allclose(z, graph.positions_m / 0.20, atol=1e-12)


def test_rotations_are_proper_orthonormal(graph):
    R = graph.R_world_cam
    np.testing.assert_allclose(np.einsum("vji,vjk->vik", R, R), np.tile(np.eye(3), (642, 1, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_image_up_is_world_z_projected(graph):
    R = graph.R_world_cam
    up = -R[:, :, 1]  # camera -y
    z = R[:, :, 2]
    tilted = np.abs(z[:, 2]) < 1 - 1e-9
    # image up lies in the plane of the optical axis and world z, on z's side
    assert np.all(up[tilted, 2] > 0)
    np.testing.assert_allclose(np.einsum("vi,vi->v", np.cross(z, up)[tilted],
                                         np.tile([0, 0, 1.0], (tilted.sum(), 1))), 0, atol=1e-12)
    # straight up / down: world +y is up
    vertical = ~tilted
    assert vertical.sum() == 2
    assert np.all(up[vertical, 1] > 0.999)


def test_vertical_view_falls_back_to_world_y():
    R = outward_rotations(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(-R[:, :, 1], [[0, 1, 0], [0, 1, 0]], atol=1e-12)


def test_neighbour_count_distribution(graph):
    counts = np.bincount(graph.neighbour_counts(), minlength=11)
    assert counts[6] == 150 and counts[7] == 300 and counts[8] == 180 and counts[10] == 12
    assert counts.sum() == 642
    d = np.linalg.norm(graph.positions_m[:, None] - graph.positions_m[None], axis=2)
    for v in range(0, 642, 37):
        nb = graph.neighbours_of(v)
        assert v not in nb and np.all(d[v, nb] <= 0.05)
        assert np.all(np.delete(d[v], np.r_[nb, v]) > 0.05)


def test_moves_stay_in_neighbour_set_and_all_exist(graph):
    for v in range(642):
        nb = set(graph.neighbours_of(v).tolist())
        for m in range(4):
            assert graph.move[v, m] in nb
            assert graph.move2[v, m] in set(graph.neighbours_of(graph.move[v, m]).tolist())
    assert np.all(graph.move != NO_MOVE) and np.all(graph.move2 != NO_MOVE)


def test_up_move_from_horizontal_view_raises_camera(graph):
    horizontal = np.flatnonzero(np.abs(graph.R_world_cam[:, 2, 2]) < 1e-9)
    assert len(horizontal) > 10
    up, down = DIRECTIONS.index("up"), DIRECTIONS.index("down")
    z = graph.positions_m[:, 2]
    assert np.all(z[graph.move[horizontal, up]] > z[horizontal] + 0.01)
    assert np.all(z[graph.move[horizontal, down]] < z[horizontal] - 0.01)
    # left/right keep the height of a horizontal view's ring roughly and turn the camera
    left, right = DIRECTIONS.index("left"), DIRECTIONS.index("right")
    x = graph.R_world_cam[horizontal, :, 0]  # camera right in world
    off_r = graph.positions_m[graph.move[horizontal, right]] - graph.positions_m[horizontal]
    off_l = graph.positions_m[graph.move[horizontal, left]] - graph.positions_m[horizontal]
    assert np.all(np.einsum("vi,vi->v", off_r, x) > 0.01)
    assert np.all(np.einsum("vi,vi->v", off_l, x) < -0.01)


def test_one_move_turns_at_most_about_14_degrees(graph):
    z = graph.R_world_cam[:, :, 2]
    cos = np.einsum("vi,vmi->vm", z, z[graph.move])
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 14.5


def test_reproduces_conformance_table_exactly(graph):
    ref = json.loads(CONFORMANCE.read_text())
    np.testing.assert_allclose(graph.positions_m, np.array(ref["positions_m"]), atol=1e-9)
    np.testing.assert_allclose(graph.R_world_cam, np.array(ref["R_world_cam"]), atol=1e-9)
    assert [graph.neighbours_of(v).tolist() for v in range(642)] == ref["neighbours"]
    for m, name in enumerate(DIRECTIONS):
        one = [NO_MOVE if t is None else t for t in ref["move"][name]]
        two = [NO_MOVE if t is None else t for t in ref["move_two_step"][name]]
        assert graph.move[:, m].tolist() == one, name
        assert graph.move2[:, m].tolist() == two, name


def test_graph_does_not_depend_on_capture_centre(graph):
    moved = make_view_graph(centre_m=(3.7, -12.25, 1.5))
    np.testing.assert_allclose(moved.positions_m - [3.7, -12.25, 1.5], graph.positions_m,
                               atol=1e-12)
    assert np.array_equal(moved.move, graph.move) and np.array_equal(moved.move2, graph.move2)
    assert np.array_equal(moved.neighbours, graph.neighbours)


def test_neighbour_radius_too_small_is_an_error():
    with pytest.raises(ValueError, match="base.sphere.neighbour_radius_m"):
        make_view_graph(neighbour_radius_m=0.001)
