"""Shared fixtures: tiny rooms and configurations with known answers."""

from __future__ import annotations

import os
import re
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402

from nbv.common.camera import Camera
from nbv.common.config import load_params  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
MORSE = DATA / "morse_apartment.ply"
CONFORMANCE = DATA / "views642.json"  # copy of the shared conformance table


def write_params(tmp_path: Path, mutate) -> Path:
    """A copy of the project's params.yaml in ``tmp_path``, after ``mutate(raw dict)``."""
    import yaml

    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    mutate(raw)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


TINY = {"camera": {"width": 80, "height": 60, "fx": 65.05, "fy": 65.12, "cx": 38.77, "cy": 33.18},
        "subdivisions": 1, "neighbour_radius_m": 0.15}


def mesh_params(tmp_path, rooms: dict, tiny: bool = False, name: str = "params.yaml"):
    """DataParams of the project's params.yaml with ``rooms`` ({name: mesh_rooms entry})
    as the only rooms; ``tiny``: 80 x 60 pixels, 42 views, three levels."""
    from nbv.common.config_data import load_data_params

    def mutate(r):
        r["rooms"] = list(rooms)
        r["scenes"]["mesh_rooms"] = {k: {"up_axis": "z", "unit_scale": 1.0, "centre_m": None,
                                         "winding": "auto", **v} for k, v in rooms.items()}
        if tiny:
            r["base"]["camera"] = TINY["camera"]
            r["base"]["sphere"].update(subdivisions=TINY["subdivisions"],
                                       neighbour_radius_m=TINY["neighbour_radius_m"])
            r["samples"]["levels"] = [0.0, 0.5, 1.0]

    folder = tmp_path / name.removesuffix(".yaml")
    folder.mkdir(exist_ok=True)
    path = write_params(folder, mutate)
    return path, load_data_params(path)


def params_section(name: str, **changes):
    """Section ``name`` of the project's params.yaml, as its typed dataclass, with
    ``changes`` applied (tests start from the defaults, which live in params.yaml only)."""
    import typing

    import yaml

    from nbv.common.config import Params, from_dict

    raw = {**yaml.safe_load((ROOT / "params.yaml").read_text())[name], **changes}
    return from_dict(typing.get_type_hints(Params)[name], raw, name)


@pytest.fixture(scope="session")
def params():
    """The project's own params.yaml."""
    return load_params(ROOT / "params.yaml")


@pytest.fixture(scope="session")
def small_camera() -> Camera:
    """The default camera scaled down 8x (80 x 60 pixels), same field of view."""
    s = 1 / 8
    return Camera(width=80, height=60, fx=520.40 * s, fy=520.93 * s, cx=310.12 * s,
                  cy=265.40 * s)


def box_room(extents=(4.0, 5.0, 3.0)) -> trimesh.Trimesh:
    """A closed box room, floor at z = 0, centred on x = y = 0, faces pointing inward."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation([0.0, 0.0, extents[2] / 2])
    box.invert()  # normals face the inside of the room, as a room's walls do
    return box


@pytest.fixture
def box_mesh() -> trimesh.Trimesh:
    return box_room()


def write_mesh(mesh: trimesh.Trimesh, path: Path) -> Path:
    mesh.export(str(path))
    return path


def rng_pose(rng: np.random.Generator) -> np.ndarray:
    """A random camera pose near the box room's centre."""
    from nbv.scenes.views import outward_rotations

    d = rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3] = outward_rotations((d / np.linalg.norm(d))[None])[0]
    T[:3, 3] = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(1.2, 1.8)]
    return T


# The figure a refusal for a centre inside geometry gives: the share of the probe's rays
# that hit back faces, which ray casting decides in floating point at the solid's edges
# and seams, so that it differs between CPUs (95% to 100% seen for a closed solid).
BACKFACE_SHARE = re.compile(r"\(inside-geometry test: (\d+)% of rays from it hit back faces")


def assert_mostly_back_faces(message: str) -> None:
    """The refusal's back-face share, read from ``message``, is that of a centre inside a
    closed solid (at least 80%, far above the 50% the test allows): a range, not the
    figure of one CPU."""
    share = int(BACKFACE_SHARE.search(message).group(1))
    assert 80 <= share <= 100, message
