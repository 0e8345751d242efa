"""``nbv show-room`` and ``nbv show-sample`` (nbv/app/cli.py) on a small rendered room."""

import numpy as np
import pytest

from nbv.app import cli
from nbv.history.room_volume import DOME_FILE, read_dome
from nbv.history.samplefile import SAMPLES_FILE, read_samples
from nbv.history.volume import make_grid, observe_frames, sphere_free_voxels
from nbv.scenes.build import build_scene, write_scene
from nbv.scenes.frames import FRAMES_FILE, quantise_depth, read_frames, write_frames
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

from .conftest import ROOT


@pytest.fixture(scope="module")
def data(params, small_camera, tmp_path_factory):
    """room_002 on a 42-view sphere at 80 x 60 pixels: scene, render and samples
    folders as the stages write them."""
    import stages.samples as stage

    root = tmp_path_factory.mktemp("cli")
    scene = build_scene("room_002", params)
    g = make_view_graph(scene.centre_m, subdivisions=1, neighbour_radius_m=0.15)
    depth = render_views(scene.mesh, g.T_world_cam, small_camera, 0.1, 5.5)
    write_scene(scene, root / "scenes" / "room_002")
    write_frames(root / "renders" / "room_002" / FRAMES_FILE, depth, g, small_camera,
                 {"room": "room_002", "centre_m": scene.centre_m, "backend": "open3d",
                  "sphere_radius_m": 0.2, "depth_max_m": 5.5})
    stage.main(["--params", str(ROOT / "params.yaml"), "--room", "room_002",
                "--scene", str(root / "scenes" / "room_002"),
                "--render", str(root / "renders" / "room_002"),
                "--out", str(root / "samples" / "room_002")])
    # what the render file holds (0.1 mm steps) is what the commands draw
    return dict(root=root, scene=scene, graph=g, depth=quantise_depth(depth),
                camera=small_camera)


def capture(monkeypatch, name):
    import nbv.app.viz

    seen = {}

    def fake(path, *args, **kwargs):
        seen.update(path=path, args=args, kwargs=kwargs)
        return path

    monkeypatch.setattr(nbv.app.viz, name, fake)
    return seen


def test_show_room_draws_the_asked_views(data, monkeypatch, tmp_path, capsys):
    root = data["root"]
    common = ["show-room", "room_002", "--scenes", str(root / "scenes"),
              "--renders", str(root / "renders")]
    seen = capture(monkeypatch, "room_overview_png")
    cli.main([*common, "--views", "3", "17", "40", "--out", str(tmp_path / "a.png")])
    mesh, centre, radius, depth, views, depth_max = seen["args"]
    assert views == [3, 17, 40] and radius == 0.2 and depth_max == 5.5
    np.testing.assert_array_equal(depth, data["depth"][[3, 17, 40]])
    np.testing.assert_allclose(centre, data["scene"].centre_m)
    assert len(mesh.faces) == len(data["scene"].mesh.faces)
    with pytest.raises(SystemExit, match=r"--views: \[42\] not in 0..41"):
        cli.main([*common, "--views", "3", "42"])
    monkeypatch.undo()
    out = tmp_path / "room.png"
    cli.main([*common, "--views", "3", "17", "40", "--out", str(out)])
    assert capsys.readouterr().out.strip().endswith("room.png")
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 200 and img.std() > 10


def test_show_sample_draws_the_sample_and_its_coverage(data, monkeypatch, tmp_path):
    root = data["root"]
    arrays, _ = read_samples(root / "samples" / "room_002" / SAMPLES_FILE)
    index = int(np.flatnonzero(arrays["level_index"] == 3)[5])  # a history of several views
    common = ["show-sample", "room_002", str(index), "--params", str(ROOT / "params.yaml"),
              "--samples", str(root / "samples"), "--renders", str(root / "renders")]
    seen = capture(monkeypatch, "sample_png")
    cli.main([*common, "--out", str(tmp_path / "s.png")])
    depth, umap, gains, label, title, dome_xy, hist_xy, cams_xy, cov, depth_max = seen["args"]
    v = int(arrays["view"][index])
    history = [v] + [int(x) for x in arrays["history"][index] if x >= 0]
    assert len(history) > 2 and f"view {v}" in title
    np.testing.assert_array_equal(depth, data["depth"][v])
    np.testing.assert_array_equal(umap, arrays["utility_map"][index])
    np.testing.assert_array_equal(gains, arrays["gains"][index])
    assert label == arrays["label"][index]
    # the coverage of the history, from the stage's own observations at its pixel stride
    grid, dome = read_dome(root / "samples" / "room_002" / DOME_FILE)
    fr = read_frames(root / "renders" / "room_002" / FRAMES_FILE)
    scene = data["scene"]
    assert grid.shape == make_grid(scene.mesh.bounds, scene.centre_m, 0.2, 5.5, data["camera"],
                                   0.05).shape
    obs = observe_frames(grid, fr.depth_m, fr.graph.T_world_cam, fr.camera, 5.5, 2,
                         sphere_free_voxels(grid, scene.centre_m, 0.2, 0.05))
    want = np.isin(obs.occupied(history), dome).sum() / len(dome)
    assert 0 < cov < 1 and cov == pytest.approx(want, abs=1e-12)
    np.testing.assert_allclose(cams_xy, data["graph"].positions_m[history][:, :2])
    with pytest.raises(SystemExit, match=r"index 99999 not in 0\.\."):
        cli.main(["show-sample", "room_002", "99999", "--params", str(ROOT / "params.yaml"),
                  "--samples", str(root / "samples"), "--renders", str(root / "renders")])
    monkeypatch.undo()
    out = tmp_path / "sample.png"
    cli.main([*common, "--out", str(out)])
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 200 and img.std() > 10
