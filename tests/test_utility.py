"""The utility map's grid, partitions and the 64 x 64 network inputs."""

import numpy as np
import pytest

from nbv.camera import Camera
from nbv.utility import (
    base_gains,
    half_masks,
    map_angles_deg,
    map_rays_cam,
    resize_input,
    scaled_depth_box,
    scaled_depth_input,
    triangle_masks,
    utility_input,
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
    """CNN4D's input: the utility input cut into its four triangles (nbv.inputs)."""
    from nbv.inputs import build_inputs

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


def test_scaled_depth_box_of_the_default_camera():
    assert scaled_depth_box(DEFAULT_CAMERA) == (15, 46, 14, 51)
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    s = scaled_depth_input(depth, DEFAULT_CAMERA)
    assert s[15:46, 14:51].min() == pytest.approx(2.0) and s.sum() == pytest.approx(2.0 * 31 * 37)
