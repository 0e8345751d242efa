"""The utility map's grid, partitions and the 64 x 64 network inputs."""

import numpy as np
import pytest

from nbv.common.camera import Camera
from nbv.history.utility import (
    base_gains,
    half_masks,
    map_angles_deg,
    map_rays_cam,
    resize_input,
    scaled_depth_box,
    scaled_depth_input,
    triangle_masks,
    utility_input,
    utility_inputs,
)

DEFAULT_CAMERA = Camera(640, 480, 520.40, 520.93, 310.12, 265.40)


def test_map_grid_angles_and_rays():
    az, el = map_angles_deg()
    assert az.shape == (110, 120)
    assert az[0, 0] == pytest.approx(-53.55) and az[0, -1] == pytest.approx(53.55)
    assert el[0, 0] == pytest.approx(49.05) and el[-1, 0] == pytest.approx(-49.05)
    rays = map_rays_cam()
    np.testing.assert_allclose(np.linalg.norm(rays, axis=2), 1.0)
    assert rays[0, 60, 1] < 0 < rays[-1, 60, 1]  # row 0 looks up (camera -y)
    assert rays[55, 0, 0] < 0 < rays[55, -1, 0]  # column 0 looks left


def test_triangles_at_map_and_input_resolution():
    m = triangle_masks(110, 120)
    assert m.sum(axis=(1, 2)).tolist() == [3300] * 4
    assert (m.sum(axis=0) == 1).all()  # no pixel centre on a diagonal at 110 x 120
    m64 = triangle_masks(64, 64)
    assert m64.sum(axis=(1, 2)).tolist() == [1056] * 4
    assert (m64.sum(axis=0) > 1).sum() == 128 and (m64.sum(axis=0) >= 1).all()
    assert m64[0, 0, 32] and m64[1, 63, 32] and m64[2, 32, 0] and m64[3, 32, 63]


def test_halves_and_base_gains():
    h = half_masks(110, 120)
    assert h.sum(axis=(1, 2)).tolist() == [6600] * 4
    umap = np.zeros((110, 120), dtype=np.uint8)
    umap[:10, 50:70] = 1  # a patch at the top centre
    assert base_gains(umap).tolist() == [200, 0, 0, 0]
    assert base_gains(umap, halves=True).tolist() == [200, 0, 100, 100]


def test_four_triangle_channels_zero_outside_their_triangle():
    """CNN4D's input: the utility input cut into its four triangles (nbv.learn.inputs)."""
    from nbv.learn.inputs import build_inputs

    img = np.arange(1, 64 * 64 + 1, dtype=np.float32).reshape(64, 64) / 4096
    parts = build_inputs("CNN4D", {"utility": img[None]}, 5.5)[0]
    assert parts.shape == (4, 64, 64)
    masks = triangle_masks(64, 64)
    for k in range(4):
        np.testing.assert_array_equal(parts[k][masks[k]], img[masks[k]])
        assert parts[k][~masks[k]].max() == 0
    assert (parts > 0).sum(axis=0).min() >= 1  # every pixel is in some triangle


def test_resize_input_is_area_average():
    umap = np.zeros((110, 120), dtype=np.uint8)
    umap[:, :60] = 1
    u = utility_input(umap)
    assert u.shape == (64, 64) and u.dtype == np.float32
    assert u.min() >= 0 and u.max() <= 1
    assert u.mean() == pytest.approx(0.5, abs=1e-6)
    umap[:, 60] = 1  # an edge off the output grid becomes fractional
    u = utility_input(umap)
    assert resize_input(umap).max() > 1  # float32 area averaging overshoots; the input is clipped
    assert 0 < u[0, 32] < 1 and u[0, 31] == pytest.approx(1) and u[0, 33] == 0


@pytest.mark.parametrize("n", [1, 3, 4, 9])
def test_utility_inputs_of_many_maps_equal_one_at_a_time(n):
    """utility_inputs (four maps a call as channels) gives utility_input's floats for
    every map, whatever the count; on random, blocky and edge-on-grid maps, at the
    default and another map geometry and input size."""
    rng = np.random.default_rng(n)
    for shape, size in (((110, 120), 64), ((80, 92), 32)):
        maps = (rng.random((n, *shape)) < 0.4).astype(np.uint8)
        maps[0, :, : shape[1] // 2 + 1] = 1                  # an edge off the output grid
        blocky = np.kron(rng.random((n, 11, 12)) < 0.5, np.ones((10, 10), np.uint8))
        maps[:, :110, :120] |= blocky[:, : shape[0], : shape[1]].astype(np.uint8)
        got = utility_inputs(maps, size)
        assert got.shape == (n, size, size) and got.dtype == np.float32
        for m, g in zip(maps, got):
            np.testing.assert_array_equal(g, utility_input(m, size))


def test_scaled_depth_box_of_the_default_camera():
    assert scaled_depth_box(DEFAULT_CAMERA) == (15, 46, 14, 51)
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    s = scaled_depth_input(depth, DEFAULT_CAMERA)
    assert s[15:46, 14:51].min() == pytest.approx(2.0) and s.sum() == pytest.approx(2.0 * 31 * 37)


# --------------------------------------------------------------------------- #
# The ray-traced map on hand-built voxel states with known answers
# --------------------------------------------------------------------------- #
from nbv.history.utility import (  # noqa: E402
    MAP_H,
    MAP_W,
    map_rays_world,
    utility_map,
    utility_map_reference,
)
from nbv.history.volume import FREE, OCCUPIED, UNKNOWN, Grid  # noqa: E402

# Camera forward = world +x, right = world -y, down = world -z.
LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def pose(R, o):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, o
    return T


def both_maps(state, grid, T, max_range=5.5):
    fast = utility_map(state, grid, T, max_range)
    np.testing.assert_array_equal(fast, utility_map_reference(state, grid, T, max_range))
    return fast


def cube_grid(half_cells: int, v: float) -> Grid:
    return Grid(origin_index=np.full(3, -half_cells, np.int64), shape=(2 * half_cells,) * 3,
                voxel_size_m=v)


def x_index(grid, x_m):
    """Grid cells (all y, z) of the voxel layer holding x = x_m."""
    i = int(np.floor(x_m / grid.voxel_size_m)) - grid.origin_index[0]
    return np.s_[i, :, :]


def test_unknown_before_occupied_is_one_occupied_before_unknown_is_zero():
    grid = cube_grid(30, 0.1)  # 6 m cube, camera at its centre looking along +x
    T = pose(LOOK_X, [0.05, 0.05, 0.05])
    state = np.full(grid.shape, FREE, np.uint8)
    state[x_index(grid, 1.05)] = UNKNOWN
    state[x_index(grid, 2.05)] = OCCUPIED
    assert both_maps(state.ravel(), grid, T).all()  # every ray crosses x = 1 m in the grid
    state[x_index(grid, 1.05)] = OCCUPIED
    state[x_index(grid, 2.05)] = UNKNOWN
    assert not both_maps(state.ravel(), grid, T).any()
    state[x_index(grid, 2.05)] = FREE  # free to max range: 0 too
    assert not both_maps(state.ravel(), grid, T).any()


@pytest.mark.parametrize("radius, expected", [(5.3, 1), (5.6, 0)])
def test_the_rays_stop_at_5_5_m(radius, expected):
    """Free within ``radius`` of the camera, unknown beyond: a ray reaches its first
    unknown voxel within radius + half a voxel diagonal, and never before
    radius - that; 5.3 m reaches it (1 everywhere), 5.6 m does not (0)."""
    v = 0.1
    grid = cube_grid(60, v)  # 12 m cube
    o = np.array([0.05, 0.05, 0.05])
    c = (np.stack(np.meshgrid(*[np.arange(-60, 60)] * 3, indexing="ij"), -1) + 0.5) * v
    state = np.where(np.linalg.norm(c - o, axis=-1) < radius, FREE, UNKNOWN).astype(np.uint8)
    m = both_maps(state.ravel(), grid, pose(LOOK_X, o))
    assert np.all(m == expected)
    # the range is a parameter: 5.6 m is reached with 5.7 m rays
    if expected == 0:
        assert both_maps(state.ravel(), grid, pose(LOOK_X, o), max_range=5.7).all()


def test_leaving_the_grid_is_zero():
    """The grid ends 0.5 m to either side (y) of the camera, an unknown layer at
    x = 1 m: columns whose rays reach x = 1 m inside the grid see it (1), those that
    leave through the side first do not (0), whatever lies beyond."""
    v = 0.05
    grid = Grid(origin_index=np.array([-10, -10, -60]), shape=(60, 20, 120), voxel_size_m=v)
    o = np.array([0.025, 0.025, 0.025])
    state = np.full(grid.shape, FREE, np.uint8)
    state[x_index(grid, 1.025)] = UNKNOWN
    m = both_maps(state.ravel(), grid, pose(LOOK_X, o))
    az, _ = map_angles_deg()
    offset = np.tan(np.radians(az[0])) * 1.0  # world y offset at x = 1 m, per column
    assert m[:, np.abs(offset) < 0.40].all()
    assert not m[:, np.abs(offset) > 0.60].any()
    # a camera outside the grid: every ray leaves it at once
    assert not both_maps(state.ravel(), grid, pose(LOOK_X, [-1.0, 0.0, 0.0])).any()


def test_a_ray_grazing_a_voxel_edge_cannot_slip_between_its_two_voxels():
    """A map ray passing exactly through the edge x = y = 0 (moving +x, +y) goes from
    voxel (-1, -1) into (0, 0) through one of (0, -1) and (-1, 0): with both occupied
    it is blocked (0), with both unknown it sees one (1); an unknown (0, 0) behind two
    occupied ones stays unseen."""
    from nbv.scenes.views import outward_rotations

    f = np.array([1.0, 1.0, 0.2])
    R = outward_rotations((f / np.linalg.norm(f))[None])[0]
    pixel = 55 * MAP_W + 60
    d = map_rays_world(pose(R, [0, 0, 0]))[pixel]
    assert d[0] > 0.5 and d[1] > 0.5
    v = 0.05
    P = np.array([0.0, 0.0, 0.5 * v])  # on the edge, half way up voxel layer z = 0
    o = P - 1.0 * d
    grid = cube_grid(40, v)
    T = pose(R, o)
    cell = lambda i, j, k: (i + 40, j + 40, k + 40)  # noqa: E731
    state = np.full(grid.shape, FREE, np.uint8)
    state[cell(0, 0, 0)] = UNKNOWN
    state[cell(0, -1, 0)] = state[cell(-1, 0, 0)] = OCCUPIED
    assert both_maps(state.ravel(), grid, T).ravel()[pixel] == 0
    state[cell(0, -1, 0)] = state[cell(-1, 0, 0)] = UNKNOWN
    state[cell(0, 0, 0)] = FREE
    assert both_maps(state.ravel(), grid, T).ravel()[pixel] == 1
    assert MAP_H * MAP_W == 13200
