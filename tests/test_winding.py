"""Meshes wound either way (docs/scenes.md "Winding"): reversed, mixed, undecidable, and a
centre inside a closed solid in both windings."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nbv.scenes.build import SceneError, build_scene, winding_vote

from .conftest import assert_mostly_back_faces, box_room, mesh_params

MIXED_SEEDS = (3, 5, 13, 16)  # draws of the 10% reversed faces


def reversed_copy(mesh: trimesh.Trimesh, share: float = 1.0, seed: int = 0) -> trimesh.Trimesh:
    """``mesh`` with every face (``share`` = 1) or a seeded random ``share`` of its faces
    wound the other way."""
    faces = np.asarray(mesh.faces).copy()
    pick = np.random.default_rng(seed).random(len(faces)) < share if share < 1 else slice(None)
    faces[pick] = faces[pick][:, ::-1]
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=faces, process=False)


@pytest.fixture(scope="module")
def written_room(params, tmp_path_factory):
    """A procedural room (room_000) written out as a mesh file, as it is and reversed."""
    folder = tmp_path_factory.mktemp("written")
    mesh = build_scene("room_000", params).mesh
    paths = {"original": folder / "room.ply", "reversed": folder / "room_reversed.ply"}
    mesh.export(str(paths["original"]))
    reversed_copy(mesh).export(str(paths["reversed"]))
    for seed in MIXED_SEEDS:
        paths[f"mixed_{seed}"] = folder / f"room_mixed_{seed}.ply"
        reversed_copy(mesh, 0.10, seed).export(str(paths[f"mixed_{seed}"]))
    return paths


def _run_stages(params_path, out, capsys) -> str:
    from stages import render, samples, scenes

    common = ["--params", str(params_path), "--room", "flat"]
    scenes.main([*common, "--out", str(out / "scene")])
    render.main([*common, "--scene", str(out / "scene"), "--out", str(out / "render")])
    samples.main([*common, "--scene", str(out / "scene"), "--render", str(out / "render"),
                  "--out", str(out / "samples")])
    return capsys.readouterr().out


def test_reversed_room_gives_the_same_centre_depth_and_samples(written_room, tmp_path, capsys):
    """Every face reversed, ``winding: auto``: flipped back, then the same automatic
    centre, the same depth and the same samples (the scenes, render and samples stages
    on 42 views of 80 x 60 pixels, three levels)."""
    import json

    out = {}
    for kind in ["original", "reversed"]:
        path, _ = mesh_params(tmp_path, {"flat": {"path": str(written_room[kind])}}, tiny=True,
                              name=f"{kind}.yaml")
        out[kind] = _run_stages(path, tmp_path / kind, capsys)
    assert "flat: faces flipped (winding: auto;" in out["reversed"]
    assert "flipped" not in out["original"]
    meta = {k: json.loads((tmp_path / k / "scene" / "scene.json").read_text())
            for k in out}
    assert meta["original"]["winding"]["decided"] == "keep"
    assert meta["reversed"]["winding"]["decided"] == "flip"
    assert meta["reversed"]["winding"]["front_vote"] == pytest.approx(
        1 - meta["original"]["winding"]["front_vote"], abs=1e-3)
    assert meta["original"]["centre_chosen"] == "automatic"
    assert meta["reversed"]["centre_m"] == meta["original"]["centre_m"]
    for f in ["scene/mesh.ply", "render/render.h5", "samples/samples.h5", "samples/dome.npz"]:
        assert (tmp_path / "reversed" / f).read_bytes() == (tmp_path / "original" / f).read_bytes(), f


def test_reversed_room_kept_as_it_is_finds_no_room(written_room, tmp_path):
    """The same reversed file with ``winding: keep`` (the failure the winding vote
    fixes): the room reads as solid; the only points left that pass the inside-geometry
    test are inside the furniture, too small for the sphere."""
    _, p = mesh_params(tmp_path, {"flat": {"path": str(written_room["reversed"]),
                                           "winding": "keep"}})
    with pytest.raises(SceneError, match="room too small for the capture sphere"):
        build_scene("flat", p)


def test_ten_percent_reversed_at_random_is_accepted_with_the_same_centre(written_room, tmp_path):
    """Four random draws of 10% of the faces; in three of them the floor triangle below
    the centre is one of those reversed (a floor test that asked for an upward-facing
    surface below moved the centre)."""
    rooms = {"a": {"path": str(written_room["original"])},
             **{f"m{seed}": {"path": str(written_room[f"mixed_{seed}"])} for seed in MIXED_SEEDS}}
    _, p = mesh_params(tmp_path, rooms)
    a = build_scene("a", p)
    for seed in MIXED_SEEDS:
        b = build_scene(f"m{seed}", p)
        assert not np.array_equal(a.mesh.faces, b.mesh.faces)  # kept as it is, mixed
        vote = b.provenance["winding"]
        assert vote["decided"] == "keep"
        assert vote["front_vote"] >= 0.65, (seed, vote)
        np.testing.assert_array_equal(b.centre_m, a.centre_m, err_msg=f"seed {seed}")


def _half_and_half_box() -> trimesh.Trimesh:
    """A box room with one of the two triangles of each side wound the other way."""
    room = box_room()
    _, first = np.unique(room.face_normals.round(6), axis=0, return_index=True)
    faces = np.asarray(room.faces).copy()
    faces[first] = faces[first][:, ::-1]
    return trimesh.Trimesh(vertices=room.vertices, faces=faces, process=False)


def test_half_and_half_box_is_refused_naming_file_shares_and_key(tmp_path):
    path = tmp_path / "half.ply"
    _half_and_half_box().export(str(path))
    _, p = mesh_params(tmp_path, {"box": {"path": str(path)}})
    with pytest.raises(SceneError) as info:
        build_scene("box", p)
    message = str(info.value)
    assert message.startswith(f"{path} (scenes.mesh_rooms.box): cannot tell which way the "
                              "faces point (winding test)")
    assert "50% see mostly front faces and 50% mostly back faces (50% of all ray hits" in message
    assert "Set scenes.mesh_rooms.box.winding to keep or flip" in message
    # forced, it is not refused for its winding
    _, p = mesh_params(tmp_path, {"box": {"path": str(path), "winding": "keep",
                                          "centre_m": [0.0, 0.0, 1.5]}}, name="forced.yaml")
    assert build_scene("box", p).provenance["winding"]["decided"] == "keep"


def test_centre_inside_a_closed_cabinet_is_refused_in_both_windings(tmp_path):
    cabinet = trimesh.creation.box(extents=(1.4, 1.4, 2.4))  # a closed solid, faces out
    cabinet.apply_translation([0.8, 0.8, 1.2])
    room = trimesh.util.concatenate([box_room(), cabinet])
    inside = [0.8, 0.8, 1.5]  # 0.7 m from the cabinet's sides: only its faces tell
    paths = {"as_is": tmp_path / "cabinet.ply", "reversed": tmp_path / "cabinet_reversed.ply"}
    room.export(str(paths["as_is"]))
    reversed_copy(room).export(str(paths["reversed"]))
    assert winding_vote(room)["front_vote"] > 0.9
    for kind, path in paths.items():
        _, p = mesh_params(tmp_path, {"cab": {"path": str(path), "centre_m": inside}}, name=kind)
        with pytest.raises(SceneError) as info:
            build_scene("cab", p)
        message = str(info.value)
        assert "is inside geometry (inside-geometry test: " in message, (kind, message)
        assert_mostly_back_faces(message)  # a range: the share differs between CPUs
        assert "change scenes.mesh_rooms.cab.centre_m" in message
    # what made the reversed copy's refusal: its faces were flipped back first
    _, p = mesh_params(tmp_path, {"cab": {"path": str(paths["reversed"]), "centre_m": inside,
                                          "winding": "keep"}}, name="kept")
    assert build_scene("cab", p).provenance["winding"]["decided"] == "keep"
