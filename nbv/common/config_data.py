"""Typed, frozen configuration: the loader, and the sections the data stages read.

Every section of ``params.yaml`` is a frozen dataclass. Loading is strict: an
unknown key, a missing key or a value of the wrong type raises ``ConfigError``
naming the key (``render.backend: expected one of ...``). Range checks live in
each dataclass's ``validate`` method, so a stage never sees an impossible value.

This module holds the sections of the data stages (``base``, ``rooms``, ``scenes``,
``render``, ``samples``, ``cluster``) and ``load_data_params``, which validates those
sections and only the names of the others. The learning sections (``dataset``, ``train``,
``evaluate``, ``explore``, ``onpolicy``) and the whole file live in ``nbv.common.config``. The
split keeps a change to a learning parameter's code from rerunning the scenes, render
and samples stages (DVC reruns a stage when any module it imports changes).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from nbv.common.camera import Camera

SECTIONS = ("base", "rooms", "scenes", "render", "samples", "cluster", "dataset", "train",
            "evaluate", "explore", "onpolicy")
"""Every top-level key of ``params.yaml``, in file order."""
DATA_SECTIONS = SECTIONS[:6]
"""The sections the data stages (scenes, render, samples) read."""


class ConfigError(ValueError):
    """A parameter is missing, unknown, of the wrong type or out of range."""


# --------------------------------------------------------------------------- #
# Sections
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Sphere:
    """The capture sphere of docs/method.md section 2."""

    radius_m: float
    neighbour_radius_m: float
    subdivisions: int
    capture_height_m: float

    def validate(self, key: str) -> None:
        _positive(self, key, "radius_m", "neighbour_radius_m", "capture_height_m")
        if not 0 <= self.subdivisions <= 6:
            raise ConfigError(f"{key}.subdivisions: must be in 0..6, got {self.subdivisions}")


@dataclass(frozen=True)
class Base:
    """Shared by every stage."""

    seed: int
    camera: Camera
    sphere: Sphere
    depth_min_m: float
    depth_max_m: float
    voxel_size_m: float

    def validate(self, key: str) -> None:
        _positive(self.camera, f"{key}.camera", "width", "height", "fx", "fy")
        _positive(self, key, "depth_min_m", "depth_max_m", "voxel_size_m")
        if self.depth_min_m >= self.depth_max_m:
            raise ConfigError(f"{key}.depth_min_m: must be below depth_max_m "
                              f"({self.depth_min_m} >= {self.depth_max_m})")


@dataclass(frozen=True)
class Procedural:
    """Generator settings shared by all procedural rooms (docs/method.md section 3)."""

    side_m: tuple[float, float]
    """Range of the footprint's bounding-box sides, metres."""
    height_m: tuple[float, float]
    """Range of the floor-to-ceiling height, metres."""
    n_furniture: tuple[int, int]
    """Range (inclusive) of furniture pieces per room."""
    wall_thickness_m: float
    clearance_m: float
    """Free space required around the capture centre (docs/method.md: at least 0.5 m)."""
    columns: int = 0
    """Free-standing floor-to-ceiling box columns per room (0: none, nothing drawn)."""
    partitions: int = 0
    """Interior partition walls per room, each leaving a gap (0: none, nothing drawn)."""

    def validate(self, key: str) -> None:
        for name in ("side_m", "height_m", "n_furniture"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"{key}.{name}: need 0 < min <= max, got [{lo}, {hi}]")
        _positive(self, key, "wall_thickness_m", "clearance_m")
        _check_structures(self, key)


PROCEDURAL_SIDE_LIMITS_M = (2.5, 40.0)
"""The footprint sides a procedural room's ``side_m`` override may ask for."""
PROCEDURAL_HEIGHT_LIMITS_M = (2.2, 6.0)
"""The ceiling heights a procedural room's ``height_m`` override may ask for."""
PROCEDURAL_FURNITURE_MAX = 40
"""The most furniture pieces a procedural room's ``n_furniture`` override may ask for."""
PROCEDURAL_COLUMNS_MAX = 16
PROCEDURAL_PARTITIONS_MAX = 6


def _check_structures(obj: Any, key: str) -> None:
    for name, most in (("columns", PROCEDURAL_COLUMNS_MAX),
                       ("partitions", PROCEDURAL_PARTITIONS_MAX)):
        value = getattr(obj, name)
        if value is not None and not (isinstance(value, int) and 0 <= value <= most):
            raise ConfigError(f"{key}.{name}: must be in 0..{most}, got {value!r}")


@dataclass(frozen=True)
class ProceduralRoom:
    """A seeded procedural room (``scenes.procedural_rooms.<name>``). The optional
    overrides (null: the shared ``scenes.procedural`` value) apply to this room only."""

    seed: int
    shape: Literal["auto", "rect", "L", "U", "T", "plus"] = "auto"
    """Footprint: rectangular, L, U, T or plus-shaped, or drawn from the seed (auto: rect
    or L only)."""
    side_m: tuple[float, float] | None = None
    """Range of the footprint's bounding-box sides, within 2.5..40 m (a hall: [10, 40])."""
    height_m: tuple[float, float] | None = None
    """Range of the floor-to-ceiling height, within 2.2..6 m."""
    n_furniture: tuple[int, int] | None = None
    """Range (inclusive) of furniture pieces, within 0..40 (0: an empty room)."""
    columns: int | None = None
    """Free-standing box columns (0..16)."""
    partitions: int | None = None
    """Interior partition walls with a gap (0..6)."""

    def validate(self, key: str) -> None:
        for name, (lo_ok, hi_ok) in (("side_m", PROCEDURAL_SIDE_LIMITS_M),
                                     ("height_m", PROCEDURAL_HEIGHT_LIMITS_M),
                                     ("n_furniture", (0, PROCEDURAL_FURNITURE_MAX))):
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = value
            if not lo_ok <= lo <= hi <= hi_ok:
                raise ConfigError(f"{key}.{name}: need {lo_ok} <= min <= max <= {hi_ok}, "
                                  f"got [{lo}, {hi}]")
        _check_structures(self, key)


@dataclass(frozen=True)
class MeshRoom:
    """A user's mesh file (``scenes.mesh_rooms.<name>``): anything trimesh loads."""

    path: str
    """Mesh file, relative to the project root (a DVC dependency of its scene)."""
    up_axis: Literal["x", "y", "z", "-x", "-y", "-z"] = "z"
    unit_scale: float = 1.0
    """Metres per mesh unit (0.001 for a mesh in millimetres)."""
    centre_m: tuple[float, float, float] | None = None
    """Capture centre in the normalised world frame; null chooses one automatically."""
    winding: Literal["auto", "keep", "flip"] = "auto"
    """Which way the faces point: auto decides from the mesh (``nbv.scenes.build.winding_vote``)
    and flips a mesh whose faces point away from its rooms; keep or flip force it."""

    def validate(self, key: str) -> None:
        if not self.path:
            raise ConfigError(f"{key}.path: a mesh room needs a path")
        _positive(self, key, "unit_scale")


@dataclass(frozen=True)
class House:
    """A mesh holding several rooms (``scenes.houses.<name>``, ``nbv.scenes.houses``): one capture
    centre per room, given or proposed; its rooms are ``scenes.house_rooms`` entries."""

    path: str
    """Mesh file, relative to the project root (a DVC dependency of the house stage)."""
    up_axis: Literal["x", "y", "z", "-x", "-y", "-z"] = "z"
    unit_scale: float = 1.0
    winding: Literal["auto", "keep", "flip"] = "auto"
    centres: Literal["auto"] | tuple[tuple[float, float, float], ...] = "auto"
    """auto: proposed room by room on every storey (``nbv.scenes.houses``); or the list of
    capture centres, world metres."""
    count: int = 4
    """auto: at most this many centres."""
    min_separation_m: float = 2.0
    """auto: centres at least this far apart."""

    def validate(self, key: str) -> None:
        if not self.path:
            raise ConfigError(f"{key}.path: a house needs a path")
        _positive(self, key, "unit_scale", "min_separation_m")
        if self.count < 1:
            raise ConfigError(f"{key}.count: must be >= 1, got {self.count}")
        if self.centres != "auto" and not self.centres:
            raise ConfigError(f"{key}.centres: auto, or list at least one centre")


@dataclass(frozen=True)
class HouseRoom:
    """One room of a house (``scenes.house_rooms.<house>_<centre>``): the house's mesh
    with its capture centre ``centre`` (0-based, in the house's ``house.json`` order)."""

    house: str
    centre: int


HOUSE_HEIGHT_LIMITS_M = (2.2, 6.0)
"""The ceiling heights a procedural house may draw (``scenes.house_generator.height_m``)."""
HOUSE_ROOMS_LIMITS = (2, 6)
"""The room counts a procedural house may draw (``scenes.house_generator.rooms``)."""


@dataclass(frozen=True)
class HouseGenerator:
    """Generator settings shared by all procedural houses (``scenes.house_generator``,
    ``nbv.scenes.procedural_houses``). The defaults are those of ``params.yaml``."""

    rooms: tuple[int, int] = (2, 6)
    """Range (inclusive) of rooms per house, over all its storeys (within 2..6)."""
    side_m: tuple[float, float] = (3.5, 6.0)
    """Range of a room's sides, metres (a room may be stretched to fill its storey)."""
    height_m: tuple[float, float] = (2.4, 3.0)
    """Range of a storey's floor-to-ceiling height, metres (within 2.2..6)."""
    corridor_m: tuple[float, float] = (1.2, 1.6)
    """Range of the width of the corridor between two rows of rooms, metres."""
    two_storey_prob: float = 0.4
    """Probability of two storeys (joined by a stair) for a house whose storeys is auto."""
    open_plan_prob: float = 0.25
    """Probability that a wall between two neighbouring rooms is a wide opening instead of
    a door or a plain wall (an open-plan space)."""
    n_furniture: tuple[int, int] = (3, 6)
    """Range (inclusive) of furniture pieces per room."""
    wall_thickness_m: float = 0.1
    clearance_m: float = 0.6
    """Free space kept around each room's middle (furniture stays out of it)."""

    def validate(self, key: str) -> None:
        lo, hi = self.rooms
        if not HOUSE_ROOMS_LIMITS[0] <= lo <= hi <= HOUSE_ROOMS_LIMITS[1]:
            raise ConfigError(f"{key}.rooms: need {HOUSE_ROOMS_LIMITS[0]} <= min <= max <= "
                              f"{HOUSE_ROOMS_LIMITS[1]}, got [{lo}, {hi}]")
        for name in ("side_m", "height_m", "corridor_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"{key}.{name}: need 0 < min <= max, got [{lo}, {hi}]")
        lo, hi = self.height_m
        if not (HOUSE_HEIGHT_LIMITS_M[0] <= lo and hi <= HOUSE_HEIGHT_LIMITS_M[1]):
            raise ConfigError(f"{key}.height_m: must lie within {list(HOUSE_HEIGHT_LIMITS_M)} "
                              f"m, got [{lo}, {hi}]")
        if self.side_m[0] < 2.5:
            raise ConfigError(f"{key}.side_m: a room side must be at least 2.5 m (a door, a "
                              f"stair and the capture clearance), got {self.side_m[0]}")
        if self.corridor_m[0] < 0.9:
            raise ConfigError(f"{key}.corridor_m: a corridor must be at least 0.9 m wide, "
                              f"got {self.corridor_m[0]}")
        for name in ("two_storey_prob", "open_plan_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{key}.{name}: must be in [0, 1], got {getattr(self, name)}")
        lo, hi = self.n_furniture
        if not 0 <= lo <= hi:
            raise ConfigError(f"{key}.n_furniture: need 0 <= min <= max, got [{lo}, {hi}]")
        _positive(self, key, "wall_thickness_m", "clearance_m")


@dataclass(frozen=True)
class ProceduralHouse:
    """A seeded procedural house (``scenes.procedural_houses.<name>``): a house generated
    from ``base.seed`` and its own seed; its rooms are ``scenes.house_rooms`` entries."""

    seed: int
    storeys: Literal["auto", 1, 2] = "auto"
    """1 or 2, or drawn from the seed (auto: two with ``two_storey_prob``)."""
    rooms: int | None = None
    """Number of rooms (2..6); null draws it from ``scenes.house_generator.rooms``."""
    count: int = 8
    """At most this many capture centres (proposed as for a mesh house, centres: auto)."""
    min_separation_m: float = 2.0
    """Centres at least this far apart."""

    def validate(self, key: str) -> None:
        if isinstance(self.storeys, bool):
            raise ConfigError(f"{key}.storeys: expected one of ['auto', 1, 2], got {self.storeys!r}")
        if self.rooms is not None and not (HOUSE_ROOMS_LIMITS[0] <= self.rooms
                                           <= HOUSE_ROOMS_LIMITS[1]):
            raise ConfigError(f"{key}.rooms: must be in {HOUSE_ROOMS_LIMITS[0]}.."
                              f"{HOUSE_ROOMS_LIMITS[1]} (or null), got {self.rooms}")
        if self.storeys == 2 and self.rooms is not None and self.rooms < 2:
            raise ConfigError(f"{key}.rooms: two storeys need at least 2 rooms")
        if self.count < 1:
            raise ConfigError(f"{key}.count: must be >= 1, got {self.count}")
        _positive(self, key, "min_separation_m")


@dataclass(frozen=True)
class Scenes:
    procedural: Procedural
    procedural_rooms: dict[str, ProceduralRoom]
    mesh_rooms: dict[str, MeshRoom]
    houses: dict[str, House] = dataclasses.field(default_factory=dict)
    house_rooms: dict[str, HouseRoom] = dataclasses.field(default_factory=dict)
    house_generator: HouseGenerator = dataclasses.field(default_factory=HouseGenerator)
    """Settings of the procedural houses' generator (``nbv.scenes.procedural_houses``)."""
    procedural_houses: dict[str, ProceduralHouse] = dataclasses.field(default_factory=dict)
    """Seeded procedural houses, built like ``houses`` (same folder, same house rooms)."""

    def validate(self, key: str) -> None:
        kinds = {"procedural_rooms": self.procedural_rooms, "mesh_rooms": self.mesh_rooms,
                 "house_rooms": self.house_rooms}
        seen: dict[str, str] = {}
        for kind, rooms in kinds.items():
            for name in rooms:
                if name in seen:
                    raise ConfigError(f"{key}.{kind}.{name}: also defined in {key}.{seen[name]}")
                seen[name] = kind
        for name in self.procedural_houses:
            if name in self.houses:
                raise ConfigError(f"{key}.procedural_houses.{name}: also defined in "
                                  f"{key}.houses (a house has one name)")
            if name in seen:
                raise ConfigError(f"{key}.procedural_houses.{name}: also the name of a room "
                                  f"in {key}.{seen[name]}; give the house another name")
        for name in [*seen, *self.houses, *self.procedural_houses]:
            if not name or not name.replace("_", "").replace("-", "").isalnum():
                raise ConfigError(f"{key}: room name {name!r}: use letters, digits, '_' "
                                  "and '-' only (names become folder names)")
        for name, entry in self.house_rooms.items():
            where = f"{key}.house_rooms.{name}"
            if entry.house not in self.houses and entry.house not in self.procedural_houses:
                raise ConfigError(f"{where}.house: {entry.house!r} is not in {key}.houses "
                                  f"or {key}.procedural_houses")
            if entry.centre < 0:
                raise ConfigError(f"{where}.centre: must be >= 0, got {entry.centre}")
            if name != f"{entry.house}_{entry.centre}":
                raise ConfigError(f"{where}: a house room is named <house>_<centre>: "
                                  f"{entry.house}_{entry.centre}")

    def room(self, name: str) -> ProceduralRoom | MeshRoom | HouseRoom:
        if name in self.procedural_rooms:
            return self.procedural_rooms[name]
        if name in self.mesh_rooms:
            return self.mesh_rooms[name]
        if name in self.house_rooms:
            return self.house_rooms[name]
        hint = ""
        if name in self.houses or name in self.procedural_houses:
            hint = (f"; {name!r} is a house: list its rooms, scenes.house_rooms entries "
                    f"{name}_0, {name}_1, ... (python -m nbv.app.cli houses {name} prints them)")
        raise ConfigError(f"rooms: {name!r} is defined in none of scenes.procedural_rooms, "
                          f"scenes.mesh_rooms and scenes.house_rooms{hint}")

    def house_is_procedural(self, name: str) -> bool:
        """True for a house of ``procedural_houses``, False for one of ``houses``;
        ConfigError naming the key for a name that is neither."""
        if name in self.procedural_houses:
            return True
        if name in self.houses:
            return False
        raise ConfigError(f"scenes: {name!r} is in neither scenes.houses nor "
                          "scenes.procedural_houses")

    def room_kind(self, name: str) -> str:
        """The kind of room ``name`` (``ROOM_KINDS``; the exploration benchmark reports
        per kind): ``procedural`` (``procedural_rooms``), ``mesh`` (``mesh_rooms``), and
        for ``house_rooms`` ``procedural_house`` when its house is a procedural house,
        ``mesh_house`` when it is a mesh of ``houses``. ConfigError for an undefined room."""
        if name in self.procedural_rooms:
            return "procedural"
        if name in self.mesh_rooms:
            return "mesh"
        if name in self.house_rooms:
            procedural = self.house_is_procedural(self.house_rooms[name].house)
            return "procedural_house" if procedural else "mesh_house"
        self.room(name)  # raises, naming where a room is defined
        raise AssertionError(name)


ROOM_KINDS = ("procedural", "mesh", "procedural_house", "mesh_house")
"""The kinds ``Scenes.room_kind`` gives, in the order the exploration reports list them."""


@dataclass(frozen=True)
class Render:
    backend: Literal["auto", "open3d", "pyrender"]
    """auto: pyrender for meshes of at most ``nbv.scenes.render.AUTO_PYRENDER_MAX_FACES`` faces,
    open3d above (``nbv.scenes.render.choose_backend``)."""
    pyrender_platform: Literal["osmesa", "egl"]
    jobs: int
    """Worker processes per room (1 = in-process; Open3D then uses every core)."""
    compression: Literal["none", "lzf", "gzip"]
    """HDF5 filter for the depth stack (lossless; shuffle is always on)."""

    def validate(self, key: str) -> None:
        if self.jobs < 1:
            raise ConfigError(f"{key}.jobs: must be >= 1, got {self.jobs}")


@dataclass(frozen=True)
class Samples:
    """The samples stage (docs/method.md sections 5 to 7)."""

    levels: tuple[float, ...]
    """Reconstruction levels: the share of a view's neighbours in its history."""
    max_combinations: int
    """Histories per (view, level): all combinations when there are at most this many."""
    pixel_stride: int
    """Integrate rows and columns 0, s, 2s, ... of each depth image."""
    free_margin_m: float
    """Voxels within sphere radius + this margin of the capture centre start free."""
    tie_break: Literal["first", "random"]
    """Label of tied best gains: first of up, down, left, right, or a seeded draw."""
    all_zero: Literal["flag", "drop"]
    """Samples whose gains are all 0: keep them flagged (the dataset drops them) or drop."""
    max_grid_voxels: int
    """Memory bound of the dense voxel grid (3 bytes a voxel at peak)."""
    jobs: int | Literal["auto"]
    """Workers per room: threads for the frames' observations, processes (fork) for the
    views; 1 = in-process; auto = one per core (``workers``)."""
    map_fov_deg: tuple[float, float]
    """The utility map's field of view, horizontal and vertical degrees, centred on the
    optical axis (the authors' two-step neighbourhood: [108, 99]; one step: [82.8, 72])."""
    map_step_deg: float
    """Angle between neighbouring map rays; the map is fov / step rays (0.9: 110 x 120)."""
    lookahead: int
    """K of the label: the views 1..K moves ahead are integrated (1, 2 or 3:
    OracleDepth, OracleDepth2, OracleDepth3)."""
    input_size: int
    """Side of the networks' square inputs (the utility map and depth resized to it)."""

    @property
    def workers(self) -> int:
        """``jobs`` as a count: ``auto`` is the machine's cores (``os.cpu_count``)."""
        return (os.cpu_count() or 1) if self.jobs == "auto" else self.jobs

    def validate(self, key: str) -> None:
        if not self.map_step_deg > 0:
            raise ConfigError(f"{key}.map_step_deg: must be > 0, got {self.map_step_deg}")
        for i, (name, fov) in enumerate(zip(("horizontal", "vertical"), self.map_fov_deg)):
            if not 0 < fov < 180:
                raise ConfigError(f"{key}.map_fov_deg[{i}]: the {name} field of view must be "
                                  f"in (0, 180) degrees, got {fov}")
            n = fov / self.map_step_deg
            if abs(n - round(n)) > 1e-6:
                raise ConfigError(f"{key}.map_fov_deg[{i}]: {fov} is not a whole number of "
                                  f"map_step_deg ({self.map_step_deg})")
        if self.lookahead not in (1, 2, 3):
            raise ConfigError(f"{key}.lookahead: must be 1, 2 or 3 (OracleDepth, OracleDepth2, "
                              f"OracleDepth3), got {self.lookahead}")
        if self.input_size < 8:
            raise ConfigError(f"{key}.input_size: must be >= 8 (the networks halve it three "
                              f"times), got {self.input_size}")
        if not self.levels:
            raise ConfigError(f"{key}.levels: list at least one level")
        for i, level in enumerate(self.levels):
            if not 0.0 <= level <= 1.0:
                raise ConfigError(f"{key}.levels[{i}]: must be in [0, 1], got {level}")
        if self.max_combinations < 1:
            raise ConfigError(f"{key}.max_combinations: must be >= 1, got {self.max_combinations}")
        for name in ("pixel_stride", "max_grid_voxels") + (("jobs",) if self.jobs != "auto" else ()):
            if getattr(self, name) < 1:
                raise ConfigError(f"{key}.{name}: must be >= 1, got {getattr(self, name)}")
        if self.free_margin_m < 0:
            raise ConfigError(f"{key}.free_margin_m: must be >= 0, got {self.free_margin_m}")


@dataclass(frozen=True)
class Cluster:
    """Where the heavy work of render, samples and explore runs; never what it computes
    (no stage lists this section as a DVC parameter, no output records it)."""

    scheduler: str | None
    """Dask distributed scheduler address (``tcp://host:8786``, ``tls://host:8786``);
    null = this machine (``render.jobs``, ``samples.jobs``, ``explore.jobs``)."""
    tls_ca_file: str | None
    """PEM file of the authority that signed the scheduler's and workers' certificates;
    null (with the two below) = Dask's own configuration (``distributed.comm.tls``)."""
    tls_client_cert: str | None
    """PEM certificate this client presents (it may hold the key too)."""
    tls_client_key: str | None
    """PEM private key of ``tls_client_cert``, when not in that file."""

    def validate(self, key: str) -> None:
        s = self.scheduler
        if s is not None and "://" not in s:
            raise ConfigError(f"{key}.scheduler: expected an address like tcp://host:8786 "
                              f"or tls://host:8786, got {s!r}")
        files = {n: getattr(self, n) for n in ("tls_ca_file", "tls_client_cert",
                                               "tls_client_key")}
        given = [n for n, v in files.items() if v is not None]
        if not given:
            return
        if s is None or not s.startswith("tls://"):
            raise ConfigError(f"{key}.{given[0]}: TLS files need a tls:// scheduler, "
                              f"got scheduler {s!r}")
        for n in ("tls_ca_file", "tls_client_cert"):
            if files[n] is None:
                raise ConfigError(f"{key}.{n}: missing (a TLS client needs tls_ca_file and "
                                  "tls_client_cert)")
        for n in given:
            if not Path(files[n]).is_file():
                raise ConfigError(f"{key}.{n}: {files[n]}: file not found")


@dataclass(frozen=True)
class DataParams:
    """The sections of ``params.yaml`` the data stages read (``DATA_SECTIONS``)."""

    base: Base
    rooms: tuple[str, ...]
    """The rooms the pipeline renders (and later samples); each defined in scenes."""
    scenes: Scenes
    render: Render
    samples: Samples
    cluster: Cluster

    def validate(self, key: str) -> None:
        if not self.rooms:
            raise ConfigError("rooms: list at least one room")
        if len(set(self.rooms)) != len(self.rooms):
            raise ConfigError(f"rooms: a room is listed twice: {list(self.rooms)}")
        for name in self.rooms:
            self.scenes.room(name)


# --------------------------------------------------------------------------- #
# Loading
# --------------------------------------------------------------------------- #
def read_params_file(path: str | Path) -> dict:
    """The raw mapping of a parameter file; ConfigError naming the file when it is
    missing, not YAML, not a mapping, or has a top-level key outside ``SECTIONS``."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameter file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: <top level>: expected a mapping, got {type(raw).__name__}")
    for name in raw:
        if name not in SECTIONS:
            raise ConfigError(f"{path}: {name}: unknown key (known: {', '.join(SECTIONS)})")
    return raw


def load_data_params(path: str | Path = "params.yaml") -> DataParams:
    """Load and validate the data stages' sections of ``params.yaml`` (the other
    sections' names are checked, their contents by ``nbv.common.config.load_params``)."""
    raw = read_params_file(path)
    try:
        return from_dict(DataParams, {k: v for k, v in raw.items() if k in DATA_SECTIONS})
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def from_dict(cls: type, data: Any, key: str = "") -> Any:
    """Build dataclass ``cls`` from plain data, strictly (see module docstring)."""
    where = key or "<top level>"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name in data:
        if name not in fields:
            raise ConfigError(f"{_join(key, name)}: unknown key "
                              f"(known: {', '.join(fields)})")
    values = {}
    for name, f in fields.items():
        sub = _join(key, str(name))
        if name in data:
            values[name] = _coerce(hints[name], data[name], sub)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{sub}: missing key")
    obj = cls(**values)
    if hasattr(obj, "validate"):
        obj.validate(where)
    return obj


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, key)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        errors = []
        for a in options:
            try:
                return _coerce(a, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: {value!r} matches none "
                          f"of {[getattr(a, '__name__', str(a)) for a in options]}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{key}: expected one of {list(args)}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__}")
        return {str(k): _coerce(args[1], v, f"{key}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise TypeError(f"{key}: unsupported annotation {tp!r}")  # programming error


def _positive(obj: Any, key: str, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{key}.{name}: must be > 0, got {value}")


def section_hash(section: Any, implied: dict | None = None) -> str:
    """Stable short hash of a config section (written into outputs' metadata). Keys
    whose value equals their value in ``implied`` are left out (``nbv.common.design``: the
    settings at their implied values hash as before they were parameters)."""
    data = dataclasses.asdict(section)
    for name, value in (implied or {}).items():
        if name in data and _same(data[name], value):
            del data[name]
    blob = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b
