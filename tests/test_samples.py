"""Samples: combinations, the fast path against the straightforward one, labels, workers."""

import dataclasses
import math

import numpy as np
import pytest

from nbv.history.oracle import label_from_gains
from nbv.history.reference import reference_sample
from nbv.history.room_volume import observe_room
from nbv.history.samples import RoomContext, process_views, room_samples, view_combinations
from nbv.history.utility import DEFAULT_MAP, INPUT_SIZE, MapGeometry, scaled_depth_box, utility_inputs
from nbv.history.volume import make_grid, sphere_free_voxels
from nbv.scenes.build import build_scene
from nbv.scenes.frames import quantise_depth
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

LEVELS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


@pytest.mark.parametrize("n, per_view, ks", [(6, 34, [0, 1, 2, 4, 5, 6]), (7, 36, [0, 1, 3, 4, 6, 7]),
                                             (8, 42, [0, 2, 3, 5, 6, 8]), (10, 42, [0, 2, 4, 6, 8, 10])])
def test_combinations_per_view(n, per_view, ks):
    plan = view_combinations(n, LEVELS, 10, 2020, "room", 5)
    assert len(plan) == per_view
    for li, k in enumerate(ks):
        combos = [c for l, _, c in plan if l == li]
        assert all(len(c) == k for c in combos)
        assert len(set(combos)) == len(combos) == min(10, math.comb(n, k))
        assert all(list(c) == sorted(c) and max(c, default=0) < n for c in combos)


def test_combination_draws_are_seeded_per_room_and_view():
    a = view_combinations(8, LEVELS, 10, 2020, "room_a", 3)
    assert a == view_combinations(8, LEVELS, 10, 2020, "room_a", 3)
    assert a != view_combinations(8, LEVELS, 10, 2020, "room_b", 3)
    assert a != view_combinations(8, LEVELS, 10, 2020, "room_a", 4)
    assert a != view_combinations(8, LEVELS, 10, 2021, "room_a", 3)


def test_samples_per_room_with_the_default_sphere():
    g = make_view_graph()
    total = sum(len(view_combinations(len(g.neighbours_of(v)), LEVELS, 10, 0, "r", v))
                for v in range(g.n_views))
    assert total == 23964


def test_labels_ties_and_all_zero():
    assert label_from_gains(np.array([3, 9, 9, 1])) == (1, 2, False)
    assert label_from_gains(np.array([0, 0, 0, 0])) == (0, 4, True)
    assert label_from_gains(np.array([-1, 0, 5, 5])) == (2, 2, False)
    assert label_from_gains(np.array([-1, 0, 0, -1])) == (1, 2, True)
    drawn = {label_from_gains(np.array([4, 4, 0, 4]), "random", np.random.default_rng(s))[0]
             for s in range(20)}
    assert drawn == {0, 1, 3}
    with pytest.raises(ValueError):
        label_from_gains(np.array([-1, -1, -1, -1]))


@pytest.fixture(scope="module")
def room(params, small_camera):
    """A procedural room's 642 views at 80 x 60 pixels and its observations."""
    scene = build_scene("room_002", params)
    g = make_view_graph(scene.centre_m)
    depth = render_views(scene.mesh, g.T_world_cam, small_camera, 0.1, 5.5)
    grid = make_grid(scene.mesh.bounds, scene.centre_m, 0.2, 5.5, small_camera, 0.05)
    sphere = sphere_free_voxels(grid, scene.centre_m, 0.2, 0.05)
    obs = observe_room(grid, depth, g.T_world_cam, small_camera, 5.5, 1, sphere)
    ctx = RoomContext(room="room_002", obs=obs, T_world_cam=g.T_world_cam,
                      neighbours=g.neighbours, move=g.move, levels=LEVELS,
                      max_combinations=10, seed=2020, depth_max_m=5.5, tie_break="first",
                      geometry=DEFAULT_MAP, lookahead=2, input_size=INPUT_SIZE)
    return dict(graph=g, depth=depth, grid=grid, sphere=sphere, obs=obs, ctx=ctx)


def test_fast_path_equals_straightforward_path(room, small_camera):
    g = room["graph"]
    views = [0, 18, 48, 42]  # 10, 6, 7 and 8 neighbours; 18 looks straight up
    out = process_views(room["ctx"], views)
    assert len(out["view"]) == 42 + 34 + 36 + 42
    for s in range(len(out["view"])):
        v = int(out["view"][s])
        hist = [int(x) for x in out["history"][s] if x >= 0]
        assert set(hist) <= set(g.neighbours_of(v).tolist())
        umap, gains = reference_sample(room["depth"], g.T_world_cam, small_camera, room["grid"],
                                       room["sphere"], g.move, v, hist, 5.5, 1, 2, DEFAULT_MAP)
        np.testing.assert_array_equal(out["utility_map"][s], umap)
        np.testing.assert_array_equal(out["gains"][s], gains)
        label, n_tied, all_zero = label_from_gains(gains)
        assert (out["label"][s], out["n_tied"][s], out["all_zero"][s]) == (label, n_tied, all_zero)
    assert out["utility_map"].any() and (out["gains"] > 0).any()


def test_utility_is_low_inside_the_cameras_own_frustum(room, small_camera):
    out = process_views(room["ctx"], [40, 41])
    r0, r1, c0, c1 = scaled_depth_box(small_camera, 64)
    utility = utility_inputs(out["utility_map"])  # the network input the file derives
    inside = utility[:, r0 + 2:r1 - 2, c0 + 2:c1 - 2]
    assert inside.mean() < 0.02 < utility.mean()


def test_more_history_explores_more(room):
    out = process_views(room["ctx"], list(range(100, 110)))
    by_level = [out["gains"][out["level_index"] == li].clip(0).sum(1).mean() for li in range(6)]
    assert by_level[0] > by_level[-1]  # a fuller history leaves less to gain
    maps = [out["utility_map"][out["level_index"] == li].mean() for li in range(6)]
    assert maps[0] > maps[-1]


@pytest.mark.e2e
def test_workers_and_dask_give_identical_arrays(room):
    ctx = room["ctx"]
    small = RoomContext(**{**ctx.__dict__, "T_world_cam": ctx.T_world_cam[:24]})
    one = room_samples(small, jobs=1)
    two = room_samples(small, jobs=2, chunk=5)
    for k in one:
        np.testing.assert_array_equal(one[k], two[k])
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        far = room_samples(small, scheduler=cluster.scheduler_address, chunk=7)
    for k in one:
        np.testing.assert_array_equal(one[k], far[k])


# --------------------------------------------------------------------------- #
# The samples stage on a small sphere: default pixel stride, tie_break, all_zero
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def staged(params, small_camera, tmp_path_factory):
    """room_002 on a 42-view sphere at 80 x 60 pixels, written as the scene and render
    folders the samples stage reads, and the params it runs with. Most views see
    nothing (their depth is set to 0, as through a window), so that many samples have
    tied and all-zero gains."""
    import dataclasses

    from nbv.scenes.build import write_scene
    from nbv.scenes.frames import FRAMES_FILE, write_frames

    root = tmp_path_factory.mktemp("staged")
    scene = build_scene("room_002", params)
    g = make_view_graph(scene.centre_m, subdivisions=1, neighbour_radius_m=0.15)
    depth = render_views(scene.mesh, g.T_world_cam, small_camera, 0.1, 5.5)
    depth[np.random.default_rng(0).random(g.n_views) < 0.6] = 0
    write_scene(scene, root / "scene")
    write_frames(root / "render" / FRAMES_FILE, depth, g, small_camera,
                 {"room": "room_002", "centre_m": scene.centre_m, "backend": "open3d"})
    assert params.samples.pixel_stride == 2  # the default this section tests
    # the stage reads the render file's depth: in its 0.1 mm steps
    return dict(root=root, graph=g, depth=quantise_depth(depth), scene=scene,
                params=lambda **kw: dataclasses.replace(
                    params, samples=dataclasses.replace(params.samples, **kw)))


def run_samples_stage(staged, monkeypatch, name: str, **samples_changes):
    import stages.samples as stage
    from nbv.history.samplefile import SAMPLES_FILE, read_samples

    monkeypatch.setattr("stages.samples.load_data_params",
                        lambda path: staged["params"](**samples_changes))
    out = staged["root"] / name
    stage.main(["--room", "room_002", "--scene", str(staged["root"] / "scene"),
                "--render", str(staged["root"] / "render"), "--out", str(out)])
    arrays, _ = read_samples(out / SAMPLES_FILE)
    return arrays


@pytest.fixture(scope="module")
def flagged(staged):
    mp = pytest.MonkeyPatch()
    try:
        yield run_samples_stage(staged, mp, "flag")
    finally:
        mp.undo()


def test_fast_path_at_the_default_pixel_stride(staged, flagged, small_camera):
    g, scene = staged["graph"], staged["scene"]
    grid = make_grid(scene.mesh.bounds, scene.centre_m, 0.2, 5.5, small_camera, 0.05)
    sphere = sphere_free_voxels(grid, scene.centre_m, 0.2, 0.05)
    a = flagged
    assert len(a["view"]) == sum(len(view_combinations(len(g.neighbours_of(v)), LEVELS, 10,
                                                       2020, "room_002", v))
                                 for v in range(g.n_views))
    for s in range(0, len(a["view"]), 7):
        v = int(a["view"][s])
        hist = [int(x) for x in a["history"][s] if x >= 0]
        umap, gains = reference_sample(staged["depth"], g.T_world_cam, small_camera, grid,
                                       sphere, g.move, v, hist, 5.5, 2, 2, DEFAULT_MAP)
        np.testing.assert_array_equal(a["utility_map"][s], umap)
        np.testing.assert_array_equal(a["gains"][s], gains)
    # stride 2 is not stride 1: the test can tell them apart
    s = int(np.flatnonzero(a["gains"].max(axis=1) > 100)[0])
    hist = [int(x) for x in a["history"][s] if x >= 0]
    _, g1 = reference_sample(staged["depth"], g.T_world_cam, small_camera, grid, sphere,
                             g.move, int(a["view"][s]), hist, 5.5, 1, 2, DEFAULT_MAP)
    assert not np.array_equal(g1, a["gains"][s])


def test_tie_break_random_through_the_stage(staged, flagged, monkeypatch):
    from nbv.history.samples import room_seed

    rnd = run_samples_stage(staged, monkeypatch, "random", tie_break="random")
    a = flagged
    for k in ("view", "level_index", "combination", "gains", "n_tied", "all_zero",
              "utility_map"):
        np.testing.assert_array_equal(rnd[k], a[k])
    tied = np.flatnonzero(a["n_tied"] > 1)
    assert len(tied) >= 20, len(tied)
    np.testing.assert_array_equal(rnd["label"][a["n_tied"] == 1], a["label"][a["n_tied"] == 1])
    for s in tied:
        g = a["gains"][s]
        best = np.flatnonzero((g == g[g >= 0].max()) & (g >= 0))
        assert a["label"][s] == best[0]  # "first"
        rng = np.random.default_rng(room_seed(2020, "room_002") + [
            int(a["view"][s]), int(a["level_index"][s]), int(a["combination"][s]), 1])
        assert rnd["label"][s] == rng.choice(best)
    assert (rnd["label"][tied] != a["label"][tied]).any()


def test_all_zero_drop_through_the_stage(staged, flagged, monkeypatch):
    dropped = run_samples_stage(staged, monkeypatch, "drop", all_zero="drop")
    a = flagged
    keep = ~a["all_zero"]
    assert a["all_zero"].sum() >= 5 and not dropped["all_zero"].any()
    for k in ("view", "level", "history", "gains", "label", "n_tied", "utility_map", "utility"):
        np.testing.assert_array_equal(dropped[k], a[k][keep])
    np.testing.assert_array_equal(dropped["depth"], a["depth"])  # per view: all kept
    import json

    summary = json.loads((staged["root"] / "drop" / "summary.json").read_text())
    assert summary["samples"] == int(keep.sum()) and summary["all_zero"] == 0


@pytest.mark.e2e
def test_dask_path_of_frame_observation(room, small_camera):
    """observe_room on a Dask cluster (each task carries its own frames' depth) gives
    the in-process observations, list for list."""
    distributed = pytest.importorskip("distributed")
    g, grid, sphere = room["graph"], room["grid"], room["sphere"]
    frames = slice(0, 60)
    here = observe_room(grid, room["depth"][frames], g.T_world_cam[frames], small_camera, 5.5,
                        2, sphere)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        far = observe_room(grid, room["depth"][frames], g.T_world_cam[frames], small_camera,
                           5.5, 2, sphere, scheduler=cluster.scheduler_address, chunk=7)
    for k in ("free", "free_ptr", "occ", "occ_ptr", "sphere_free"):
        np.testing.assert_array_equal(getattr(far, k), getattr(here, k))
    assert here.n_frames == 60 and len(here.occ) > 1000


# --------------------------------------------------------------------------- #
# The design settings (nbv.common.design): look-ahead, field of view, input size
# --------------------------------------------------------------------------- #
VIEWS = [0, 18, 48, 42]  # 10, 6, 7 and 8 neighbours; 18 looks straight up


@pytest.fixture(scope="module")
def default_views(room):
    return process_views(room["ctx"], VIEWS)


def test_lookahead_changes_gains_and_labels_not_maps(room, default_views, small_camera):
    """K = 1, 2, 3: the maps stay, the gains grow with K (more frames can only occupy
    more voxels), some labels move; each equals the straightforward path with that K."""
    out = {2: default_views}
    for k in (1, 3):
        out[k] = process_views(dataclasses.replace(room["ctx"], lookahead=k), VIEWS)
        np.testing.assert_array_equal(out[k]["utility_map"], out[2]["utility_map"])
    g = {k: out[k]["gains"].astype(np.int64) for k in out}
    assert (g[1] <= g[2]).all() and (g[2] <= g[3]).all()
    assert (g[1] < g[2]).any() and (g[2] < g[3]).any()
    assert (out[1]["label"] != out[2]["label"]).any() and (out[3]["label"] != out[2]["label"]).any()
    gr = room["graph"]
    for k in (1, 3):
        for s in range(0, len(out[k]["view"]), 23):
            v = int(out[k]["view"][s])
            hist = [int(x) for x in out[k]["history"][s] if x >= 0]
            _, gains = reference_sample(room["depth"], gr.T_world_cam, small_camera, room["grid"],
                                        room["sphere"], gr.move, v, hist, 5.5, 1, k, DEFAULT_MAP)
            np.testing.assert_array_equal(out[k]["gains"][s], gains)


def test_one_step_field_of_view_changes_maps_not_labels(room, default_views, small_camera):
    """The one-step map (82.8 x 72 degrees) is the two-step map's centre, 80 x 92 rays;
    the labels do not depend on the map."""
    one = MapGeometry(82.8, 72.0, 0.9)
    out = process_views(dataclasses.replace(room["ctx"], geometry=one), VIEWS)
    assert out["utility_map"].shape == (len(default_views["view"]), 80, 92)
    assert utility_inputs(out["utility_map"]).shape[1:] == (64, 64)
    for k in ("gains", "label", "n_tied", "history"):
        np.testing.assert_array_equal(out[k], default_views[k])
    centre = default_views["utility_map"][:, 15:95, 14:106]
    assert (out["utility_map"] == centre).mean() > 0.999  # the same rays, to rounding
    assert not np.array_equal(utility_inputs(out["utility_map"]),
                              utility_inputs(default_views["utility_map"]))
    gr = room["graph"]
    for s in range(0, len(out["view"]), 31):
        v = int(out["view"][s])
        hist = [int(x) for x in out["history"][s] if x >= 0]
        umap, _ = reference_sample(room["depth"], gr.T_world_cam, small_camera, room["grid"],
                                   room["sphere"], gr.move, v, hist, 5.5, 1, 2, one)
        np.testing.assert_array_equal(out["utility_map"][s], umap)


def test_input_size_changes_the_inputs_only(room, default_views, small_camera):
    from nbv.history.samples import view_inputs

    out = process_views(dataclasses.replace(room["ctx"], input_size=32), VIEWS)
    assert "utility" not in out  # derived from the map on reading, at the file's size
    for k in ("utility_map", "gains", "label"):
        np.testing.assert_array_equal(out[k], default_views[k])
    v = view_inputs(room["depth"][:3], small_camera, 32, DEFAULT_MAP)
    assert v["depth"].shape == v["scaled_depth"].shape == (3, 32, 32)
    assert v["depth"].max() > 0


def test_samples_file_stores_packed_maps_and_derives_the_input(tmp_path):
    """nbv-samples/2 on disk: ``utility_bits`` (the binary map packed 8 pixels a byte)
    and no ``utility``; ``read_samples`` and ``read_rows`` give back the map and the
    network input the samples stage computed (utility_input of the map), the same
    floats; an nbv-samples/1 file (every key stored) reads the same arrays."""
    import h5py

    from nbv.history.samplefile import read_rows, read_samples, write_samples
    from nbv.history.utility import utility_input

    from .fixtures_samples import synthetic_room_arrays

    arrays = synthetic_room_arrays("room_a", 12, 3, 0)
    arrays["utility"] = np.stack([utility_input(m) for m in arrays["utility_map"]])
    attrs = {"room": "room_a", "n_views": 12, "seed": 0, "params_hash": "x", "depth_max_m": 5.5}
    new = tmp_path / "new.h5"
    write_samples(new, arrays, attrs)
    n, (h, w) = len(arrays["view"]), arrays["utility_map"].shape[1:]
    with h5py.File(new, "r") as f:
        assert f.attrs["schema"] == "nbv-samples/2"
        assert "utility" not in f and "utility_map" not in f
        assert f["utility_bits"].shape == (n, h, -(-w // 8)) and f["utility_bits"].dtype == np.uint8
    got, _ = read_samples(new)
    for k, a in arrays.items():
        assert np.array_equal(got[k], a), k
    block = read_rows(new, ("utility", "utility_map"), 2, 7)
    assert np.array_equal(block["utility"], arrays["utility"][2:7])
    assert np.array_equal(block["utility_map"], arrays["utility_map"][2:7])
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        for k, a in arrays.items():
            f.create_dataset(k, data=a)
        f.attrs.update({**attrs, "schema": "nbv-samples/1"})
    again, _ = read_samples(old)
    assert all(np.array_equal(again[k], a) for k, a in arrays.items())
    assert new.stat().st_size < old.stat().st_size


def test_the_samples_file_does_not_depend_on_the_workers(staged, monkeypatch):
    """``samples.jobs`` 1 and 2 (threads for the observations, processes for the views)
    write the same arrays and the same attributes, the parameter hash included."""
    import h5py

    from nbv.history.samplefile import SAMPLES_FILE

    one = run_samples_stage(staged, monkeypatch, "jobs1", jobs=1)
    two = run_samples_stage(staged, monkeypatch, "jobs2", jobs=2)
    assert one.keys() == two.keys()
    for k in one:
        np.testing.assert_array_equal(one[k], two[k])
    attrs = []
    for name in ("jobs1", "jobs2"):
        with h5py.File(staged["root"] / name / SAMPLES_FILE) as f:
            attrs.append({k: (v.tolist() if hasattr(v, "tolist") else v)
                          for k, v in f.attrs.items()})
    assert attrs[0] == attrs[1] and "params_hash" in attrs[0]
