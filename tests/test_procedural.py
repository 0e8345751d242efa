"""Tests of the procedural room generator (nbv/scenes/procedural.py)."""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import open3d as o3d
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from nbv.common.config import Procedural
from nbv.scenes.build import min_capture_clearance_m
from nbv.scenes.procedural import FURNITURE_KINDS, generate_room

CFG = Procedural(side_m=(3.5, 7.0), height_m=(2.5, 3.0), n_furniture=(6, 10),
                 wall_thickness_m=0.1, clearance_m=0.6)
CAP_H = 1.5
NEED_M = 0.35  # sphere radius 0.2 + free margin 0.05 + near limit 0.1
SEEDS = [[0], [1], [2], [3], [4, 17], [5, 3]]


@lru_cache(maxsize=None)
def room(seed: tuple[int, ...], shape: str = "auto", cfg: Procedural = CFG):
    return generate_room(list(seed), cfg, shape, CAP_H, NEED_M)


def rooms():
    out = [room(tuple(s)) for s in SEEDS]
    out += [room((9,), "rect"), room((9,), "L")]
    return out


def scene_of(r):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(r.mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(r.mesh.faces.astype(np.uint32)))
    return scene


def cast(scene, origins, dirs):
    rays = np.concatenate([np.broadcast_to(origins, dirs.shape), dirs], axis=1)
    return scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()


def fibonacci_dirs(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def ceiling_of(r) -> float:
    return float(r.mesh.bounds[1, 2] - CFG.wall_thickness_m)


# --------------------------------------------------------------------------- #
def test_deterministic():
    a = generate_room([42, 7], CFG, "auto", CAP_H, NEED_M)
    b = generate_room([42, 7], CFG, "auto", CAP_H, NEED_M)
    assert a.mesh.vertices.dtype == np.float64
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    assert np.array_equal(a.centre_m, b.centre_m)
    assert a.furniture == b.furniture and a.openings == b.openings
    assert a.footprint.equals_exact(b.footprint, 0.0)
    c = generate_room([43, 7], CFG, "auto", CAP_H, NEED_M)
    assert (a.mesh.vertices.shape != c.mesh.vertices.shape
            or not np.array_equal(a.mesh.vertices, c.mesh.vertices))
    # Global numpy seeding has no influence.
    np.random.seed(0)
    d = generate_room([42, 7], CFG, "auto", CAP_H, NEED_M)
    assert np.array_equal(a.mesh.vertices, d.mesh.vertices)


def test_shapes():
    shapes = {room((s,)).shape for s in range(12)}
    assert shapes == {"rect", "L"}
    rect, ell = room((9,), "rect"), room((9,), "L")
    assert rect.shape == "rect" and ell.shape == "L"
    assert len(rect.footprint.exterior.coords) == 5
    assert rect.footprint.convex_hull.area == pytest.approx(rect.footprint.area)
    assert len(ell.footprint.exterior.coords) == 7
    assert ell.footprint.convex_hull.area > ell.footprint.area + 0.5  # not convex
    for r in (rect, ell):
        assert r.footprint.is_valid and r.footprint.exterior.is_ccw
        x0, y0, x1, y1 = r.footprint.bounds
        assert CFG.side_m[0] <= x1 - x0 <= CFG.side_m[1]
        assert CFG.side_m[0] <= y1 - y0 <= CFG.side_m[1]
        assert CFG.height_m[0] - 1e-9 <= ceiling_of(r) <= CFG.height_m[1] + 1e-9
        assert r.mesh.bounds[0, 2] == pytest.approx(-CFG.wall_thickness_m)


def test_mesh_size_and_winding():
    for r in rooms():
        assert 0 < len(r.mesh.faces) <= 20_000
        assert r.mesh.is_winding_consistent
        assert r.mesh.volume > 0  # outward normals
        json.dumps(r.openings)
        json.dumps(r.furniture)


def test_furniture():
    assert len(FURNITURE_KINDS) >= 8 and len(set(FURNITURE_KINDS)) == len(FURNITURE_KINDS)
    seen = set()
    for r in rooms():
        n_lo, n_hi = CFG.n_furniture
        assert n_lo <= len(r.furniture) <= n_hi
        polys = [Polygon(f["footprint_m"]) for f in r.furniture]
        for f, p in zip(r.furniture, polys):
            assert f["kind"] in FURNITURE_KINDS
            assert len(f["footprint_m"]) == 4 and p.is_valid
            assert r.footprint.contains(p)
            assert 0.2 < f["height_m"] < ceiling_of(r)
            seen.add(f["kind"])
        for i in range(len(polys)):
            for j in range(i + 1, len(polys)):
                assert polys[i].distance(polys[j]) > 0.04
        # Every mesh vertex strictly inside the room belongs to a piece: inside its
        # footprint and not above its height.
        v = r.mesh.vertices
        inside = shapely.contains_xy(r.footprint.buffer(-1e-6), v[:, 0], v[:, 1])
        covered = np.zeros(len(v), bool)
        for f, p in zip(r.furniture, polys):
            covered |= (shapely.contains_xy(p.buffer(1e-6), v[:, 0], v[:, 1])
                        & (v[:, 2] <= f["height_m"] + 1e-9) & (v[:, 2] >= -1e-9))
        assert np.all(covered[inside])
        # Doors keep a free swing area: no furniture within 0.7 m in front of a door.
        for o in r.openings:
            if o["kind"] == "door":
                c, n = np.array(o["centre_m"]), np.array(o["normal_m"])
                front = Point(*(c - 0.7 * n))
                assert all(p.distance(front) > 0.05 for p in polys)
    assert len(seen) >= 6


def test_small_room_still_reaches_minimum():
    cfg = Procedural(side_m=(3.5, 3.6), height_m=(2.5, 2.6), n_furniture=(6, 8),
                     wall_thickness_m=0.1, clearance_m=0.6)
    for s in range(4):
        for shape in ("rect", "L"):
            r = generate_room([s], cfg, shape, CAP_H, NEED_M)
            assert 6 <= len(r.furniture) <= 8


def test_openings():
    for r in rooms():
        kinds = [o["kind"] for o in r.openings]
        assert "door" in kinds and "window" in kinds
        edges = list(zip(r.footprint.exterior.coords[:-1], r.footprint.exterior.coords[1:]))
        spans = []
        for o in r.openings:
            if o["kind"] == "door":
                assert 0.8 <= o["width_m"] <= 1.0 and o["bottom_m"] == 0.0
                assert 1.9 <= o["top_m"] <= 2.1
            else:
                assert 0.8 <= o["bottom_m"] <= 1.0 and 1.9 <= o["top_m"] <= 2.2
            assert o["top_m"] < ceiling_of(r)
            p0, p1 = map(np.array, edges[o["wall"]])
            u = (p1 - p0) / np.linalg.norm(p1 - p0)
            s = float(np.dot(np.array(o["centre_m"]) - p0, u))
            assert LineString([p0, p1]).distance(Point(o["centre_m"])) < 1e-9
            a, b = s - o["width_m"] / 2, s + o["width_m"] / 2
            assert a >= 0.2 and b <= np.linalg.norm(p1 - p0) - 0.2  # away from corners
            spans.append((o["wall"], a, b))
        for i in range(len(spans)):
            for j in range(i + 1, len(spans)):
                wi, ai, bi = spans[i]
                wj, aj, bj = spans[j]
                assert wi != wj or bi < aj or bj < ai


def test_capture_centre_clearance():
    for r in rooms():
        assert r.centre_m.shape == (3,) and r.centre_m.dtype == np.float64
        assert r.centre_m[2] == CAP_H
        assert ceiling_of(r) >= CAP_H + CFG.clearance_m
        c2 = Point(r.centre_m[:2])
        assert r.footprint.contains(c2)
        assert r.footprint.exterior.distance(c2) >= CFG.clearance_m
        assert all(Polygon(f["footprint_m"]).distance(c2) >= CFG.clearance_m for f in r.furniture)
        scene = scene_of(r)
        dist = scene.compute_distance(o3d.core.Tensor(r.centre_m[None].astype(np.float32))).numpy()
        assert dist[0] >= CFG.clearance_m - 1e-5


def test_closed_room_escapes_only_through_openings():
    dirs = fibonacci_dirs(4000)
    for r in rooms():
        scene = scene_of(r)
        t = cast(scene, r.centre_m, dirs)
        escaped = ~np.isfinite(t)
        assert 0 < escaped.mean() < 0.25  # mostly closed, some view out of an opening
        # Each escaping ray leaves the footprint through an opening.
        boundary = r.footprint.exterior
        for d in dirs[escaped]:
            far = r.centre_m[:2] + 30 * d[:2] / np.linalg.norm(d[:2])
            hit = LineString([r.centre_m[:2], far]).intersection(boundary)
            pts = [hit] if hit.geom_type == "Point" else list(hit.geoms)
            p = min(pts, key=lambda q: q.distance(Point(r.centre_m[:2])))
            z = r.centre_m[2] + d[2] * p.distance(Point(r.centre_m[:2])) / np.linalg.norm(d[:2])
            q = np.array([p.x, p.y])
            assert any(np.linalg.norm(np.array(o["centre_m"]) - q) <= o["width_m"] / 2 + 1e-6
                       and o["bottom_m"] - 1e-6 <= z <= o["top_m"] + 1e-6 for o in r.openings)


def test_rays_through_windows_escape_and_walls_block():
    for r in rooms():
        scene = scene_of(r)
        for o in r.openings:
            c, n = np.array(o["centre_m"]), np.array(o["normal_m"])
            mid = 0.5 * (o["bottom_m"] + o["top_m"])
            origin = np.array([*(c - 0.3 * n), mid])
            out = np.array([[n[0], n[1], 0.0]])
            assert not np.isfinite(cast(scene, origin, out)[0]), o
            if o["kind"] == "window":  # below the sill is wall
                low = np.array([*(c - 0.005 * n), o["bottom_m"] / 2])
                assert cast(scene, low, out)[0] == pytest.approx(0.005, abs=1e-4)
            # Above the opening is wall too.
            high = np.array([*(c - 0.005 * n), 0.5 * (o["top_m"] + ceiling_of(r))])
            assert cast(scene, high, out)[0] == pytest.approx(0.005, abs=1e-4)
            # Beside the opening (past its end, still on the wall) is wall.
            u = np.array([-n[1], n[0]])
            side = np.array([*(c - 0.005 * n + u * (o["width_m"] / 2 + 0.1)), mid])
            assert cast(scene, side, out)[0] == pytest.approx(0.005, abs=1e-4)


def test_corners_closed():
    # From just inside each corner, rays at the corner and at the walls near it all hit
    # within the wall thickness (no gap where two walls meet).
    t = CFG.wall_thickness_m
    for r in rooms():
        scene = scene_of(r)
        pts = np.array(r.footprint.exterior.coords[:-1])
        for k, v in enumerate(pts):
            prev, nxt = pts[k - 1], pts[(k + 1) % len(pts)]
            a = (prev - v) / np.linalg.norm(prev - v)
            b = (nxt - v) / np.linalg.norm(nxt - v)
            bis = (a + b) / np.linalg.norm(a + b)
            start2 = v + 0.15 * bis
            if not r.footprint.contains(Point(start2)):
                start2 = v - 0.15 * bis  # reflex corner: the room is on the other side
            assert r.footprint.contains(Point(start2))
            for z in (0.05, 1.0, ceiling_of(r) - 0.05):
                start = np.array([*start2, z])
                for target in (v, v + 0.1 * a, v + 0.1 * b, v + 0.02 * a, v + 0.02 * b):
                    d = np.array([*(target - start2), 0.0])
                    dist = np.linalg.norm(d)
                    hit = cast(scene, start, (d / dist)[None])[0]
                    assert np.isfinite(hit) and hit <= dist + 1.5 * t


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"scenes\.procedural\.clearance_m"):
        generate_room([0], CFG, "auto", CAP_H, min_clearance_m=0.65)
    small = Procedural(side_m=(1.0, 1.2), height_m=(2.5, 3.0), n_furniture=(6, 10),
                       wall_thickness_m=0.1, clearance_m=0.6)
    with pytest.raises(ValueError, match=r"scenes\.procedural\.side_m"):
        generate_room([0], small, "rect", CAP_H, NEED_M)
    low = Procedural(side_m=(3.5, 7.0), height_m=(1.8, 2.0), n_furniture=(6, 10),
                     wall_thickness_m=0.1, clearance_m=0.6)
    with pytest.raises(ValueError, match=r"scenes\.procedural\.height_m"):
        generate_room([0], low, "rect", CAP_H, NEED_M)
    with pytest.raises(ValueError, match="shape"):
        generate_room([0], CFG, "round", CAP_H, NEED_M)


def test_built_rooms_keep_the_lattice_faces_and_each_occupies_one_layer(params, small_camera):
    """build_scene keeps the generator's room as generated (no offset): its floor at
    z = 0 and its walls through the origin lie on faces of the 5 cm lattice, and
    integrated (42 views, the back-off of nbv.history.volume.HIT_BACKOFF_M) each of them
    occupies only the voxel layer on the room's side (cell 0), never the one behind
    it (cell -1), where float rounding put about half of their hits before."""
    from nbv.history.volume import OCCUPIED, make_grid, observe_frames, sphere_free_voxels
    from nbv.scenes.build import build_scene, procedural_seed
    from nbv.scenes.render import render_views
    from nbv.scenes.views import make_view_graph

    scene = build_scene("room_001", params)
    assert "generator_offset_m" not in scene.provenance
    rp = params.scenes.room("room_001")
    gen = generate_room(procedural_seed(params.base.seed, rp.seed), params.scenes.procedural,
                        rp.shape, params.base.sphere.capture_height_m,
                        min_capture_clearance_m(params.base, params.samples.free_margin_m))
    np.testing.assert_array_equal(scene.mesh.vertices, gen.mesh.vertices)
    np.testing.assert_array_equal(scene.centre_m, gen.centre_m)
    foot = np.asarray(scene.provenance["footprint_m"])
    assert foot[:, 0].min() == 0 and foot[:, 1].min() == 0  # walls on the planes x, y = 0

    g = make_view_graph(scene.centre_m, subdivisions=1, neighbour_radius_m=0.15)
    depth = render_views(scene.mesh, g.T_world_cam, small_camera, 0.1, 5.5)
    grid = make_grid(scene.mesh.bounds, scene.centre_m, 0.2, 5.5, small_camera, 0.05)
    sphere = sphere_free_voxels(grid, scene.centre_m, 0.2, 0.05)
    obs = observe_frames(grid, depth, g.T_world_cam, small_camera, 5.5, 1, sphere)
    flat = np.flatnonzero(obs.state(range(g.n_views)) == OCCUPIED)
    cells = np.stack(np.unravel_index(flat, grid.shape), axis=1) + grid.origin_index
    # leave out the openings' reveals (the wall's thickness, seen through a window)
    centres = (cells + 0.5) * 0.05
    near_opening = np.zeros(len(cells), bool)
    for o in scene.provenance["openings"]:
        c, n = np.array(o["centre_m"]), np.array(o["normal_m"])
        along = np.abs((centres[:, :2] - c) @ np.array([-n[1], n[0]]))
        across = np.abs((centres[:, :2] - c) @ n)
        near_opening |= ((along < o["width_m"] / 2 + 0.1) & (across < 0.3)
                         & (centres[:, 2] > o["bottom_m"] - 0.1) & (centres[:, 2] < o["top_m"] + 0.1))
    assert near_opening.sum() < 0.05 * len(cells)
    cells = cells[~near_opening]
    for a in range(3):  # x = 0 and y = 0 walls, the floor: their layers are cell 0
        assert cells[:, a].min() == 0, (a, np.unique(cells[:, a], return_counts=True))
        assert (cells[:, a] == 0).sum() > 100, a

