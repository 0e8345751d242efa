"""Samples: combinations, the fast path against the straightforward one, labels, workers."""

import math

import numpy as np
import pytest

from nbv.oracle import label_from_gains
from nbv.render import render_views
from nbv.room_volume import observe_room
from nbv.samples import RoomContext, process_views, reference_sample, room_samples, view_combinations
from nbv.scenes import build_scene
from nbv.utility import scaled_depth_box
from nbv.views import make_view_graph
from nbv.volume import make_grid, sphere_free_voxels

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
                      neighbours=g.neighbours, move=g.move, move2=g.move2, levels=LEVELS,
                      max_combinations=10, seed=2020, depth_max_m=5.5, tie_break="first")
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
                                       room["sphere"], g.move, g.move2, v, hist, 5.5, 1)
        np.testing.assert_array_equal(out["utility_map"][s], umap)
        np.testing.assert_array_equal(out["gains"][s], gains)
        label, n_tied, all_zero = label_from_gains(gains)
        assert (out["label"][s], out["n_tied"][s], out["all_zero"][s]) == (label, n_tied, all_zero)
    assert out["utility_map"].any() and (out["gains"] > 0).any()


def test_utility_is_low_inside_the_cameras_own_frustum(room, small_camera):
    out = process_views(room["ctx"], [40, 41])
    r0, r1, c0, c1 = scaled_depth_box(small_camera, 64)
    inside = out["utility"][:, r0 + 2:r1 - 2, c0 + 2:c1 - 2]
    assert inside.mean() < 0.02 < out["utility"].mean()


def test_more_history_explores_more(room):
    out = process_views(room["ctx"], list(range(100, 110)))
    by_level = [out["gains"][out["level_index"] == li].clip(0).sum(1).mean() for li in range(6)]
    assert by_level[0] > by_level[-1]  # a fuller history leaves less to gain
    maps = [out["utility_map"][out["level_index"] == li].mean() for li in range(6)]
    assert maps[0] > maps[-1]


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
