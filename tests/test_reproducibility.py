"""What is promised across machines (docs/reproducibility.md), checked on whatever machine
runs the tests: no figure here was copied from another machine's output.

Another CPU cannot be run here, so its effect is bounded from above by what one machine
can make: the two renderers (Open3D's ray casting and pyrender's rasteriser round and
sample silhouettes differently, a larger difference than two CPUs give one renderer),
and a render with 5% of its pixels moved by one 0.1 mm step (one float32 ulp, the
difference of two CPUs' rounding, moves about 0.15% after the render file's rounding:
``bench/perturb.py``). The promise: depth to one 0.1 mm step but at silhouettes, and
OracleDepth2 labels equal in at least 99% of samples.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nbv.history.room_volume import room_volume
from nbv.history.samples import build_room_samples
from nbv.scenes.build import build_scene
from nbv.scenes.frames import DEPTH_STEP_M, Frames, quantise_depth
from nbv.scenes.render import render_views
from nbv.scenes.views import make_view_graph

from .conftest import ROOT

LABELS_EQUAL_AT_LEAST = 0.99  # the promised share of equal labels
MOVED_SHARE = 0.05            # pixels moved by one step in the modelled other machine


@pytest.fixture(scope="module", params=["room_000", "morse"])
def room(request, params):
    """(room, base params at 80 x 60 pixels and 42 views, samples params, scene, graph,
    {backend: depth as the render file stores it})."""
    base = params.base
    camera = base.camera.scaled(1 / 8)  # 80 x 60
    sphere = dataclasses.replace(base.sphere, subdivisions=1, neighbour_radius_m=0.15)
    base = dataclasses.replace(base, camera=camera, sphere=sphere)
    scene = build_scene(request.param, params, ROOT)
    graph = make_view_graph(scene.centre_m, sphere.radius_m, sphere.neighbour_radius_m,
                            sphere.subdivisions)
    depth = {be: quantise_depth(render_views(scene.mesh, graph.T_world_cam, camera,
                                             base.depth_min_m, base.depth_max_m, be,
                                             params.render.pyrender_platform, 1))
             for be in ("open3d", "pyrender")}
    return request.param, base, params.samples, scene, graph, depth


def _labels(room, depth) -> np.ndarray:
    _, base, cfg, scene, graph, _ = room
    frames = Frames(depth_m=depth, graph=graph, camera=base.camera,
                    attrs={"centre_m": np.asarray(scene.centre_m)})
    return build_room_samples("x", frames, room_volume(frames, scene.bounds_m, base, cfg),
                              base, cfg)["label"]


def test_two_renderers_agree_to_one_depth_step_but_at_silhouettes(room):
    a, b = room[5]["open3d"], room[5]["pyrender"]
    apart = np.abs(a.astype(np.float64) - b)
    assert (a != b).mean() < 0.10  # most pixels the same 0.1 mm step (3 to 5% differ)
    # more than one step apart: only where one renderer sees the near and the other the
    # far surface of an edge (0.001 to 0.006% of pixels)
    assert (apart > 1.5 * DEPTH_STEP_M).mean() < 0.001


def test_labels_hold_when_the_depth_moves_by_a_step(room):
    """Labels from either renderer's depth, and from depth with 5% of its pixels one step
    up or down, equal the labels of the first in at least 99% of samples."""
    depth = room[5]["open3d"]
    rng = np.random.default_rng(0)
    step = np.where(rng.random(depth.shape) < 0.5, 1.0, -1.0) * DEPTH_STEP_M
    moved = quantise_depth(np.where((depth > 0) & (rng.random(depth.shape) < MOVED_SHARE),
                                    depth + step, depth).astype(np.float32))
    # the perturbation is there, after the file's rounding
    assert (moved != depth).mean() > 0.9 * MOVED_SHARE * (depth > 0).mean()
    reference = _labels(room, depth)
    for other in (room[5]["pyrender"], moved):
        assert (_labels(room, other) == reference).mean() >= LABELS_EQUAL_AT_LEAST
