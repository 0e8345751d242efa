"""Scene loading, normalisation, capture centres and their errors."""

import json

import numpy as np
import pytest
import trimesh

from nbv.scenes.build import (
    SceneError,
    build_scene,
    check_mesh_arrays,
    choose_centre,
    load_mesh_file,
    probe_points,
    read_scene,
    validate_centre,
    write_scene,
)

from .conftest import MORSE, box_room, write_mesh


def test_missing_unreadable_and_empty_files_name_the_file(tmp_path):
    with pytest.raises(SceneError, match="nope.ply: mesh file not found"):
        load_mesh_file(tmp_path / "nope.ply")
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    with pytest.raises(SceneError, match="junk.ply"):
        load_mesh_file(junk)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(SceneError, match="empty.obj"):
        load_mesh_file(empty)


def test_non_finite_vertices_are_rejected(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], dtype=float)
    with pytest.raises(SceneError, match="1 vertices are not finite"):
        check_mesh_arrays(v, np.array([[0, 1, 2]]), "x.ply")
    obj = tmp_path / "nan.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    with pytest.raises(SceneError, match="nan.obj"):
        load_mesh_file(obj)


@pytest.mark.parametrize("fmt", ["ply", "obj", "glb", "stl", "off"])
def test_formats_load_to_the_same_mesh(tmp_path, box_mesh, fmt):
    path = write_mesh(box_mesh, tmp_path / f"room.{fmt}")
    mesh = load_mesh_file(path)
    np.testing.assert_allclose(mesh.bounds, box_mesh.bounds, atol=1e-6)
    assert mesh.area == pytest.approx(box_mesh.area, rel=1e-6)


def test_up_axis_and_unit_scale(tmp_path):
    # A room authored y-up in millimetres: 4000 x 3000 (height, along y) x 5000.
    room_mm = trimesh.creation.box(extents=(4000, 3000, 5000))
    room_mm.apply_translation([0, 1500, 0])
    path = write_mesh(room_mm, tmp_path / "room_mm.ply")
    mesh = load_mesh_file(path, up_axis="y", unit_scale=0.001)
    np.testing.assert_allclose(mesh.extents, [4.0, 5.0, 3.0], atol=1e-9)
    assert mesh.bounds[0, 2] == pytest.approx(0.0) and mesh.bounds[1, 2] == pytest.approx(3.0)
    # the rotation is proper: volume (orientation) preserved, not mirrored
    assert mesh.volume == pytest.approx(60.0, rel=1e-9)
    for axis in ["x", "-x", "-y", "-z"]:
        m = load_mesh_file(path, up_axis=axis, unit_scale=0.001)
        assert m.volume == pytest.approx(60.0, rel=1e-9)
    with pytest.raises(SceneError, match="up_axis"):
        load_mesh_file(path, up_axis="w")


def test_automatic_centre_of_a_box_room():
    room = box_room((2.5, 2.5, 3.0))  # walls nearer than floor and ceiling
    c = choose_centre(room, 1.5, 0.35, 5.5, "box")
    assert c[2] == pytest.approx(1.5)
    assert np.abs(c[:2]).max() <= 0.1  # the freest point at 1.5 m is the middle
    validate_centre(room, c, 0.35, 5.5, "box")


def test_room_too_small_for_the_sphere():
    tiny = box_room((0.6, 0.6, 3.0))
    with pytest.raises(SceneError, match="room too small for the capture sphere"):
        choose_centre(tiny, 1.5, 0.35, 5.5, "tiny.ply")


def test_centre_outside_bounds_inside_geometry_or_too_close(box_mesh):
    with pytest.raises(SceneError, match="outside the mesh bounds"):
        validate_centre(box_mesh, [9.0, 0.0, 1.5], 0.35, 5.5, "box.ply")
    with pytest.raises(SceneError, match="has 0.200 m clearance"):
        validate_centre(box_mesh, [1.8, 0.0, 1.5], 0.35, 5.5, "box.ply")
    wardrobe = trimesh.creation.box(extents=(1.6, 1.6, 2.0))
    wardrobe.apply_translation([0.5, 0.5, 1.0])
    room = trimesh.util.concatenate([box_mesh, wardrobe])
    with pytest.raises(SceneError, match="inside geometry"):
        validate_centre(room, [0.5, 0.5, 1.5], 0.35, 5.5, "box.ply")


def test_probe_tells_inside_a_room_from_outside(box_mesh):
    p = probe_points(box_mesh, np.array([[0.0, 0.0, 1.5], [10.0, 0.0, 1.5]]), 5.5)
    assert p["floor_below"].tolist() == [True, False]
    assert p["horizontal_hits"][0] == 1.0 and p["backface_fraction"][0] == 0.0


def test_morse_apartment_gets_a_free_centre(params, tmp_path):
    from nbv.scenes.build import min_capture_clearance_m

    scene = build_scene("morse", params)
    assert scene.provenance["centre_chosen"] == "automatic"
    p = probe_points(scene.mesh, scene.centre_m[None], 5.5)
    assert p["clearance_m"][0] >= min_capture_clearance_m(params.base, params.samples.free_margin_m)
    assert p["floor_below"][0]
    assert scene.centre_m[2] == pytest.approx(scene.bounds_m[0, 2] + 1.5)
    write_scene(scene, tmp_path / "morse")
    back = read_scene(tmp_path / "morse")
    np.testing.assert_allclose(back.mesh.vertices, scene.mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.mesh.faces, scene.mesh.faces)
    np.testing.assert_allclose(back.centre_m, scene.centre_m)
    meta = json.loads((tmp_path / "morse" / "scene.json").read_text())
    assert meta["source"] == "mesh" and len(meta["sha256"]) == 64
    assert meta["path"].endswith(MORSE.name)


def test_read_scene_errors_name_the_file(tmp_path):
    with pytest.raises(SceneError, match="scene.json: scene metadata not found"):
        read_scene(tmp_path)
    (tmp_path / "scene.json").write_text("{not json")
    with pytest.raises(SceneError, match="not valid JSON"):
        read_scene(tmp_path)
