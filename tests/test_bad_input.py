"""The bad-input table of docs/bad-input.md: each bad input is refused with an error naming the
file (or the key); a damaged file is an error, never data.

Damaged files: missing, cut short, one byte flipped in the middle of the stored data,
and a sweep flipping one byte at each of many positions across the whole file: every
read either raises the reader's error naming the file or returns exactly what was
written (a byte the format does not use), never other data.
"""

from __future__ import annotations

import re
import zipfile

import h5py
import numpy as np
import pytest
import torch

from nbv.common.config import ConfigError, load_params
from nbv.history.samplefile import SamplesError, read_samples
from nbv.learn.checkpoint import CheckpointError, load_checkpoint
from nbv.learn.shards import ShardError, read_shard
from nbv.scenes.build import SceneError, build_scene, load_mesh_file, validate_centre
from nbv.scenes.frames import FramesError, read_frames, write_frames
from nbv.scenes.views import make_view_graph

from .conftest import BACKFACE_SHARE, assert_mostly_back_faces, box_room, mesh_params, write_params
from .fixtures_samples import build_small_dataset, synthetic_depth, write_room_samples

SWEEP = 120  # byte positions flipped per file


# --------------------------------------------------------------------------- #
# The four files, their readers and what "the same content" means
# --------------------------------------------------------------------------- #
def _frames_content(fr):
    g = fr.graph
    return [fr.depth_m, g.T_world_cam, g.neighbours, g.move, g.move2, fr.camera.K,
            repr(sorted(fr.attrs.items(), key=lambda kv: kv[0]))]


def _arrays_content(result):
    arrays, attrs = result
    return [*(arrays[k] for k in sorted(arrays)), repr(sorted(attrs.items()))]


def _checkpoint_content(ck):
    return [*(ck.state_dict[k].numpy() for k in sorted(ck.state_dict)),
            repr((ck.model, ck.net_config, ck.train_config, ck.seed, ck.epoch, ck.metrics))]


def _same(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y for x, y in zip(a, b))


@pytest.fixture(scope="module")
def files(tmp_path_factory, small_camera):
    """{kind: (path, reader, error class, content function, largest array)}."""
    root = tmp_path_factory.mktemp("files")
    graph = make_view_graph([0, 0, 1.5], subdivisions=1, neighbour_radius_m=0.15)
    rng = np.random.default_rng(0)
    depth = np.stack([synthetic_depth(rng) for _ in range(graph.n_views)])
    render = root / "render.h5"
    write_frames(render, depth, graph, small_camera, {"room": "r", "depth_max_m": 5.5})
    samples = root / "samples.h5"
    write_room_samples(samples, "room_a")
    _, out, manifest = build_small_dataset(root / "ds")
    shard = out / manifest["shards"]["train"][0]
    from .test_train import config, quadrant_data, train_model

    torch.set_num_threads(1)
    train_model("CNNDepth", quadrant_data(32, 1, 0), quadrant_data(16, 1, 1), config(epochs=1),
                root / "model", seed=7, progress=False)
    return {
        "render": (render, read_frames, FramesError, _frames_content, "depth_steps"),
        "samples": (samples, read_samples, SamplesError, _arrays_content, "utility_bits"),
        "shard": (shard, read_shard, ShardError, _arrays_content, "utility_map"),
        "checkpoint": (root / "model" / "model.pt", load_checkpoint, CheckpointError,
                       _checkpoint_content, None),
    }


KINDS = ["render", "samples", "shard", "checkpoint"]


def _middle_of_data(path, key) -> int:
    """Offset of a byte in the middle of the stored data of ``key`` (HDF5) or of the
    largest member of a checkpoint's zip archive."""
    if key is None:
        with zipfile.ZipFile(path) as zf:
            info = max(zf.infolist(), key=lambda i: i.compress_size)
            # local header: 30 bytes + name + extra field, then the data
            with open(path, "rb") as f:
                f.seek(info.header_offset + 26)
                n, m = np.frombuffer(f.read(4), "<u2")
            return info.header_offset + 30 + int(n) + int(m) + info.compress_size // 2
    with h5py.File(path, "r") as f:
        ds = f[key]
        chunk = ds.id.get_chunk_info(ds.id.get_num_chunks() // 2)
        return chunk.byte_offset + chunk.size // 2


def _refused(path, reader, error):
    with pytest.raises(error) as info:
        reader(path)
    assert str(path) in str(info.value), str(info.value)
    return str(info.value)


@pytest.mark.parametrize("kind", KINDS)
def test_missing_file_names_it(files, kind, tmp_path):
    _, reader, error, _, _ = files[kind]
    assert "not found" in _refused(tmp_path / "nowhere.h5", reader, error)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_truncated_file_is_refused_naming_it(files, kind, keep, tmp_path):
    path, reader, error, _, _ = files[kind]
    src = path.read_bytes()
    cut = tmp_path / f"cut_{path.name}"
    cut.write_bytes(src[: int(len(src) * keep)])
    _refused(cut, reader, error)


@pytest.mark.parametrize("kind", KINDS)
def test_flipped_byte_in_the_data_is_refused_naming_it(files, kind, tmp_path):
    path, reader, error, content, key = files[kind]
    src = bytearray(path.read_bytes())
    at = _middle_of_data(path, key)
    src[at] ^= 0x10
    bad = tmp_path / f"flipped_{path.name}"
    bad.write_bytes(bytes(src))
    message = _refused(bad, reader, error)
    assert "checksum" in message or "corrupt" in message or "CRC" in message, message


@pytest.mark.parametrize("kind", KINDS)
def test_no_flipped_byte_is_read_as_data(files, kind, tmp_path):
    path, reader, error, content, _ = files[kind]
    src = path.read_bytes()
    want = content(reader(path))
    refused = unchanged = 0
    for at in np.linspace(0, len(src) - 1, SWEEP).astype(int):
        b = bytearray(src)
        b[at] ^= 0xFF
        bad = tmp_path / f"x_{path.name}"
        bad.write_bytes(bytes(b))
        try:
            got = content(reader(bad))
        except error as exc:
            assert str(bad) in str(exc)
            refused += 1
            continue
        assert _same(got, want), f"{kind}: byte {at} of {len(src)} flipped was read as data"
        unchanged += 1
    assert refused >= 0.9 * SWEEP, (refused, unchanged)


# --------------------------------------------------------------------------- #
# The other rows: mesh, centre, params, strategy name
# --------------------------------------------------------------------------- #
def test_bad_mesh_names_the_file(tmp_path):
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    for path, what in [(tmp_path / "nope.ply", "mesh file not found"), (junk, "")]:
        with pytest.raises(SceneError) as info:
            load_mesh_file(path)
        assert str(path) in str(info.value) and what in str(info.value)


@pytest.mark.parametrize("centre, what", [([9.0, 0.0, 1.5], "outside the mesh bounds"),
                                          ([1.8, 0.0, 1.5], "clearance")])
def test_bad_centre_names_the_mesh(centre, what):
    with pytest.raises(SceneError) as info:
        validate_centre(box_room(), centre, 0.35, 5.5, "rooms/box.ply")
    assert str(info.value).startswith("rooms/box.ply: ") and what in str(info.value)


def _room_with(*parts):
    import trimesh

    return trimesh.util.concatenate([box_room(), *parts])


def _wardrobe():
    import trimesh

    w = trimesh.creation.box(extents=(1.6, 1.6, 2.0))
    w.apply_translation([0.5, 0.5, 1.0])
    return w


def _half_and_half():
    from .test_winding import _half_and_half_box

    return _half_and_half_box()


def _floor_and_one_wall():
    """An open scene: a floor and one wall (faces up and into the scene)."""
    import trimesh

    v = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0], [-3, -3, 3], [-3, 3, 3]],
                 dtype=float)
    return trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [0, 2, 3], [0, 3, 5], [0, 5, 4]],
                           process=False)


# mesh, the room's entry, what the message must hold: the test that failed, its measured
# figure, the key that would change it
MESH_REFUSALS = {
    "missing file": (None, {}, ["mesh file not found", "(scenes.mesh_rooms.r.path)"]),
    "winding undecided": (_half_and_half, {}, [
        "(winding test)", "50% see mostly front faces", "scenes.mesh_rooms.r.winding"]),
    "centre outside": (box_room, {"centre_m": [9.0, 0.0, 1.5]}, [
        "(bounds test)", "is outside the mesh bounds [-2.0, -2.5, 0.0]..[2.0, 2.5, 3.0]",
        "change scenes.mesh_rooms.r.centre_m"]),
    "centre too close": (box_room, {"centre_m": [1.8, 0.0, 1.5]}, [
        "(clearance test)", "has 0.200 m clearance", "change scenes.mesh_rooms.r.centre_m"]),
    "centre inside geometry": (lambda: _room_with(_wardrobe()), {"centre_m": [0.5, 0.5, 1.5]}, [
        BACKFACE_SHARE,
        "change scenes.mesh_rooms.r.centre_m", "scenes.mesh_rooms.r.winding"]),
    "no room found": (_floor_and_one_wall, {}, [
        "3600 have a surface below (floor test)", "3600 are not inside geometry",
        "of horizontal directions (horizontal test; best 50%)",
        "Check scenes.mesh_rooms.r.up_axis and scenes.mesh_rooms.r.unit_scale"]),
    "room too small": (lambda: box_room((0.6, 0.6, 3.0)), {}, [
        "(clearance test)", "has 0.250 m clearance", "give scenes.mesh_rooms.r.centre_m"]),
    "bounds hold no grid point": (box_room, {"unit_scale": 0.001}, [
        "bounds [-0.002, -0.002, 0.0]..[0.002, 0.002, 0.003] hold no candidate capture centre",
        "scenes.mesh_rooms.r.unit_scale"]),
}


@pytest.mark.parametrize("case", list(MESH_REFUSALS))
def test_mesh_room_refusal_names_the_test_its_figure_and_the_key(case, tmp_path):
    make, entry, parts = MESH_REFUSALS[case]
    path = tmp_path / "room.ply"
    if make is not None:
        make().export(str(path))
    _, p = mesh_params(tmp_path, {"r": {"path": str(path), **entry}})
    with pytest.raises(SceneError) as info:
        build_scene("r", p)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert all(part.search(message) if isinstance(part, re.Pattern) else part in message
               for part in parts), message
    if BACKFACE_SHARE in parts:
        assert_mostly_back_faces(message)


def test_bad_params_name_the_file_and_key(tmp_path):
    path = write_params(tmp_path, lambda r: r["render"].update(backend="blender"))
    with pytest.raises(ConfigError) as info:
        load_params(path)
    assert str(path) in str(info.value) and "render.backend: expected one of" in str(info.value)


def test_unknown_strategy_names_the_file_and_key(tmp_path):
    path = write_params(tmp_path, lambda r: r["explore"].update(strategies=["Random", "Greedy"]))
    with pytest.raises(ConfigError) as info:
        load_params(path)
    assert str(path) in str(info.value)
    assert "explore.strategies: unknown strategy 'Greedy'" in str(info.value)
