"""User mesh files in the world frame: a glTF scene graph (nodes, transforms, instances,
y up, as Habitat's exports) loads as the same geometry written as a z-up PLY."""

import numpy as np
import pytest
import trimesh

from nbv.scenes.render import make_renderer
from nbv.scenes.scenefile import load_mesh_file

from .conftest import box_room

# glTF's frame is +y up; ours +z up. Y_FROM_Z turns a z-up world into a y-up one.
Y_FROM_Z = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, -1.0, 0, 0], [0, 0, 0, 1.0]])


def _rigid(angle_rad, axis, translation, scale=(1.0, 1.0, 1.0)) -> np.ndarray:
    T = trimesh.transformations.rotation_matrix(angle_rad, axis)
    T[:3, 3] = translation
    return T @ np.diag([*scale, 1.0])


def _moved(mesh: trimesh.Trimesh, T: np.ndarray) -> np.ndarray:
    return np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]


def _house():
    """(a glTF scene, y up, several nodes; the same geometry as one z-up mesh).

    A root node moves and turns the house (in the y-up frame); under it the room, a
    table whose node scales it unevenly, a group node holding two instances of one
    chair, and a point cloud (not a triangle mesh: dropped)."""
    room = box_room((4.0, 5.0, 3.0))                        # z up, floor at z = 0
    table = trimesh.creation.box(extents=[1.2, 0.75, 0.8])  # local frames: y up
    chair = trimesh.creation.box(extents=[0.45, 0.9, 0.45])
    root = _rigid(0.4, [0, 1, 0], [0.4, 0.0, -0.3])         # turn about the vertical (y)
    table_node = _rigid(0.2, [0, 1, 0], [0.5, 0.375, 0.4], scale=(1.25, 1.0, 0.9))
    group = _rigid(-0.3, [0, 1, 0], [-1.0, 0.0, 0.0])
    seats = [_rigid(0.0, [0, 1, 0], [0.0, 0.45, 1.5]), _rigid(1.2, [0, 1, 0], [0.2, 0.45, -1.2])]

    scene = trimesh.Scene()
    scene.graph.update(frame_to="root", frame_from=scene.graph.base_frame, matrix=root)
    # the room is stored in its node's local frame: (root @ room_node) undoes itself
    room_node = _rigid(-0.7, [1, 0, 0], [0.1, -0.2, 0.3])
    room_world_y = _moved(room, Y_FROM_Z)                   # where the room must end up
    to_local = np.linalg.inv(root @ room_node)
    local_room = trimesh.Trimesh(_moved(trimesh.Trimesh(room_world_y, room.faces, process=False),
                                        to_local), room.faces, process=False)
    scene.add_geometry(local_room, geom_name="room", node_name="room", parent_node_name="root",
                       transform=room_node)
    scene.add_geometry(table, geom_name="table", node_name="table", parent_node_name="root",
                       transform=table_node)
    scene.graph.update(frame_to="chairs", frame_from="root", matrix=group)
    scene.add_geometry(chair, geom_name="chair", node_name="chair_0", parent_node_name="chairs",
                       transform=seats[0])
    scene.graph.update(frame_to="chair_1", frame_from="chairs", matrix=seats[1],
                       geometry="chair")  # a second instance of the same mesh
    scene.add_geometry(trimesh.PointCloud([[40.0, 40.0, 40.0]]), geom_name="marker",
                       node_name="marker", parent_node_name="root")

    Z_FROM_Y = np.linalg.inv(Y_FROM_Z)
    parts = [(room.vertices, room.faces),
             (_moved(table, Z_FROM_Y @ root @ table_node), table.faces)]
    parts += [(_moved(chair, Z_FROM_Y @ root @ group @ seat), chair.faces) for seat in seats]
    offsets = np.cumsum([0] + [len(v) for v, _ in parts])[:-1]
    flat = trimesh.Trimesh(np.concatenate([v for v, _ in parts]),
                           np.concatenate([f + o for (_, f), o in zip(parts, offsets)]),
                           process=False)
    return scene, flat


@pytest.fixture(scope="module")
def house_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("house")
    scene, flat = _house()
    scene.export(str(d / "house.glb"))
    flat.export(str(d / "house.ply"))
    return d / "house.glb", d / "house.ply", flat


def _farthest(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance from a point of ``a`` to the nearest of ``b``, both ways."""
    from scipy.spatial import cKDTree

    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max())


def _gltf_json(glb) -> dict:
    import json
    import struct

    data = glb.read_bytes()
    n = struct.unpack("<I", data[12:16])[0]  # the first chunk of a GLB is its JSON
    return json.loads(data[20:20 + n])


def test_glb_scene_graph_loads_as_the_ply(house_files):
    glb, ply, flat = house_files
    nodes = {n["name"]: n for n in _gltf_json(glb)["nodes"]}
    assert nodes["chair_0"]["mesh"] == nodes["chair_1"]["mesh"]  # one mesh, two instances
    assert all("matrix" in nodes[k] for k in ("root", "room", "table", "chairs", "chair_1"))
    a = load_mesh_file(glb, up_axis="y")
    b = load_mesh_file(ply, up_axis="z")
    assert len(a.faces) == len(b.faces) == 12 * 4           # room, table, two chairs
    np.testing.assert_allclose(a.bounds, b.bounds, atol=1e-5)
    np.testing.assert_allclose(b.bounds, [[-2, -2.5, 0], [2, 2.5, 3]], atol=1e-6)
    assert _farthest(a.vertices, flat.vertices) < 1e-5  # float32 in the GLB
    # furniture stands on the floor: the table top (4 corners) at 0.75 m, the chairs'
    # (2 x 4) at 0.9 m, each piece under its nodes' chain of transforms
    assert np.isclose(a.vertices[:, 2], 0.75, atol=1e-5).sum() == 4
    assert np.isclose(a.vertices[:, 2], 0.9, atol=1e-5).sum() == 8
    # the file's own frame is not ours: read as z up, the house lies on its side
    side = load_mesh_file(glb, up_axis="z")
    assert side.extents[2] == pytest.approx(5.0, abs=1e-5) != a.extents[2]


def test_glb_renders_the_same_depth_as_the_ply(house_files, small_camera):
    glb, ply, _ = house_files
    from nbv.scenes.views import outward_rotations

    T = np.eye(4)
    d = np.array([0.6, 0.3, -0.45])  # down towards the table and a chair
    T[:3, :3] = outward_rotations((d / np.linalg.norm(d))[None])[0]
    T[:3, 3] = [-0.8, -0.9, 1.5]
    depth = [make_renderer(load_mesh_file(p, up_axis=u), small_camera, 0.1, 5.5).render(T)
             for p, u in ((glb, "y"), (ply, "z"))]
    hit = (depth[0] > 0) & (depth[1] > 0)
    assert hit.mean() > 0.95
    assert np.abs(depth[0] - depth[1])[hit].max() < 1e-4
    assert ((depth[0] > 0) != (depth[1] > 0)).mean() < 1e-3
    # the furniture is in view: the depth is not just the room's
    bare = make_renderer(box_room((4.0, 5.0, 3.0)), small_camera, 0.1, 5.5).render(T)
    assert (np.abs(bare - depth[1]) > 0.05).mean() > 0.05
