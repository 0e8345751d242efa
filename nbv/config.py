"""Typed, frozen configuration loaded from ``params.yaml``.

Every section of ``params.yaml`` is a frozen dataclass. Loading is strict: an
unknown key, a missing key or a value of the wrong type raises ``ConfigError``
naming the key (``render.backend: expected one of ...``). Range checks live in
each dataclass's ``validate`` method, so a stage never sees an impossible value.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from .camera import Camera
from .names import HANDCRAFTED_STRATEGIES, MODELS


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

    def validate(self, key: str) -> None:
        for name in ("side_m", "height_m", "n_furniture"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"{key}.{name}: need 0 < min <= max, got [{lo}, {hi}]")
        _positive(self, key, "wall_thickness_m", "clearance_m")


@dataclass(frozen=True)
class ProceduralRoom:
    """A seeded procedural room (``scenes.procedural_rooms.<name>``)."""

    seed: int
    shape: Literal["auto", "rect", "L"] = "auto"
    """Footprint: rectangular, L-shaped, or drawn from the seed (auto)."""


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

    def validate(self, key: str) -> None:
        if not self.path:
            raise ConfigError(f"{key}.path: a mesh room needs a path")
        _positive(self, key, "unit_scale")


@dataclass(frozen=True)
class Scenes:
    procedural: Procedural
    procedural_rooms: dict[str, ProceduralRoom]
    mesh_rooms: dict[str, MeshRoom]

    def validate(self, key: str) -> None:
        both = set(self.procedural_rooms) & set(self.mesh_rooms)
        if both:
            raise ConfigError(f"{key}.mesh_rooms.{sorted(both)[0]}: also defined in "
                              f"{key}.procedural_rooms")
        for name in [*self.procedural_rooms, *self.mesh_rooms]:
            if not name or not name.replace("_", "").replace("-", "").isalnum():
                raise ConfigError(f"{key}: room name {name!r}: use letters, digits, '_' "
                                  "and '-' only (names become folder names)")

    def room(self, name: str) -> ProceduralRoom | MeshRoom:
        if name in self.procedural_rooms:
            return self.procedural_rooms[name]
        if name in self.mesh_rooms:
            return self.mesh_rooms[name]
        raise ConfigError(f"rooms: {name!r} is defined in neither scenes.procedural_rooms "
                          "nor scenes.mesh_rooms")


@dataclass(frozen=True)
class Render:
    backend: Literal["open3d", "pyrender"]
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
    jobs: int
    """Worker processes per room (fork); 1 = in-process."""
    scheduler: str | None
    """Dask distributed scheduler address (tcp://host:8786); null = local processes."""

    def validate(self, key: str) -> None:
        if not self.levels:
            raise ConfigError(f"{key}.levels: list at least one level")
        for i, level in enumerate(self.levels):
            if not 0.0 <= level <= 1.0:
                raise ConfigError(f"{key}.levels[{i}]: must be in [0, 1], got {level}")
        if self.max_combinations < 1:
            raise ConfigError(f"{key}.max_combinations: must be >= 1, got {self.max_combinations}")
        for name in ("pixel_stride", "jobs", "max_grid_voxels"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{key}.{name}: must be >= 1, got {getattr(self, name)}")
        if self.free_margin_m < 0:
            raise ConfigError(f"{key}.free_margin_m: must be >= 0, got {self.free_margin_m}")


@dataclass(frozen=True)
class Dataset:
    """The ``dataset`` section of ``params.yaml``."""

    train_rooms: tuple[str, ...]
    """Rooms whose samples make the dataset; never a room held out for exploration."""
    split_by: Literal["view", "room", "sample"]
    """The unit no two splits share. ``view``: every sample of one (room, view) in one
    split, each room's views cut 70/15/15; ``room``: whole rooms go to one split (needs
    enough rooms for the fractions to mean something); ``sample``: each class cut
    70/15/15 sample by sample, the paper's protocol, which puts one view's depth (and
    overlapping histories) in train, val and test alike."""
    fractions: tuple[float, float, float]
    """Train, validation, test; sum to 1 (the paper's 75-15-15 sums to 105)."""
    cap_per_class: int | None
    """At most this many samples per class in the whole dataset (the paper: 100000)."""
    shard_size: int
    """Samples per shard (the last shard of a split holds the rest)."""
    compression: Literal["none", "lzf", "gzip"]
    """Lossless HDF5 filter of the shards (shuffle + Fletcher-32 always on)."""

    def validate(self, key: str) -> None:
        if not self.train_rooms:
            raise ConfigError(f"{key}.train_rooms: list at least one room")
        if len(set(self.train_rooms)) != len(self.train_rooms):
            raise ConfigError(f"{key}.train_rooms: a room is listed twice: "
                              f"{list(self.train_rooms)}")
        if any(f < 0 for f in self.fractions) or not self.fractions[0] > 0:
            raise ConfigError(f"{key}.fractions: need train > 0 and val, test >= 0, "
                              f"got {list(self.fractions)}")
        if abs(sum(self.fractions) - 1.0) > 1e-6:
            raise ConfigError(f"{key}.fractions: must sum to 1, got {list(self.fractions)} "
                              f"(sum {sum(self.fractions):g})")
        if self.cap_per_class is not None and self.cap_per_class < 1:
            raise ConfigError(f"{key}.cap_per_class: must be >= 1 or null, "
                              f"got {self.cap_per_class}")
        if self.shard_size < 1:
            raise ConfigError(f"{key}.shard_size: must be >= 1, got {self.shard_size}")
        needed = sum(f > 0 for f in self.fractions)
        if self.split_by == "room" and len(self.train_rooms) < needed:
            raise ConfigError(f"{key}.split_by: 'room' needs at least {needed} train rooms "
                              f"(one per split with a fraction > 0), got "
                              f"{len(self.train_rooms)}")


@dataclass(frozen=True)
class Train:
    """How the models are trained (``train`` in params.yaml)."""

    models: tuple[str, ...]
    """Models to train, each a name of ``nbv.names.MODELS``; the DVC foreach list."""
    epochs: int
    batch_size: int
    batch_size_per_model: dict[str, int]
    """Overrides of ``batch_size`` for some models (the authors: 128 for CNNDepth)."""
    lr: float
    """SGD learning rate (the paper: 1e-3)."""
    momentum: float
    """SGD momentum (the paper: 0.9)."""
    device: Literal["auto", "cpu", "cuda"]
    """auto = CUDA when torch sees a GPU, else the CPU."""
    num_threads: int
    """CPU threads for torch (0 = torch's default, one per core)."""
    max_train_samples: int | None
    """Train on a seeded random subset of this many samples (null = the whole split)."""
    max_val_samples: int | None
    """Validate on a seeded random subset of this many samples (null = the whole split)."""
    mlp_weights_path: str | None
    """torchvision resnet101 ImageNet state dict for the MLP models: a local .pth file,
    ``imagenet`` (torchvision's file, downloaded when online) or null (skip them)."""
    mlp_input_size: int
    """Side each 64 x 64 channel is resized to (bilinear) before ResNet-101: 64 = not
    resized (the paper resizes every input to 64 x 64), 224 = ImageNet's resolution."""

    def validate(self, key: str) -> None:
        if not self.models:
            raise ConfigError(f"{key}.models: list at least one model")
        if len(set(self.models)) != len(self.models):
            raise ConfigError(f"{key}.models: a model is listed twice: {list(self.models)}")
        known = ", ".join(MODELS)
        for m in self.models:
            if m not in MODELS:
                raise ConfigError(f"{key}.models: unknown model {m!r} (known: {known})")
        for m, b in self.batch_size_per_model.items():
            if m not in MODELS:
                raise ConfigError(f"{key}.batch_size_per_model.{m}: unknown model (known: {known})")
            if b < 1:
                raise ConfigError(f"{key}.batch_size_per_model.{m}: must be >= 1, got {b}")
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{key}.{name}: must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"{key}.lr: must be > 0, got {self.lr}")
        if not 0 <= self.momentum < 1:
            raise ConfigError(f"{key}.momentum: must be in [0, 1), got {self.momentum}")
        if self.num_threads < 0:
            raise ConfigError(f"{key}.num_threads: must be >= 0, got {self.num_threads}")
        for name in ("max_train_samples", "max_val_samples"):
            v = getattr(self, name)
            if v is not None and v < 2:
                raise ConfigError(f"{key}.{name}: must be null or >= 2, got {v}")
        if self.mlp_input_size < 32:
            raise ConfigError(f"{key}.mlp_input_size: must be >= 32 (ResNet-101 downsamples "
                              f"32 times), got {self.mlp_input_size}")

    def batch_size_for(self, model: str) -> int:
        return self.batch_size_per_model.get(model, self.batch_size)


@dataclass(frozen=True)
class Evaluate:
    """How the test split is run (``evaluate`` in params.yaml)."""

    batch_size: int
    device: Literal["auto", "cpu", "cuda"]
    """auto = CUDA when torch sees a GPU, else the CPU."""
    num_threads: int
    """CPU threads for torch (0 = torch's default, one per core)."""
    max_test_samples: int | None
    """Evaluate on a seeded random subset of this many test (and unseen-room) samples
    (null = all)."""
    unseen_rooms: tuple[str, ...] | None
    """Rooms that never entered the dataset whose samples every model is also scored
    on (balanced like a split); null = the exploration rooms (``explore.rooms``),
    [] = none."""

    def validate(self, key: str) -> None:
        if self.unseen_rooms is not None and len(set(self.unseen_rooms)) != len(self.unseen_rooms):
            raise ConfigError(f"{key}.unseen_rooms: a room is listed twice: "
                              f"{list(self.unseen_rooms)}")
        if self.batch_size < 1:
            raise ConfigError(f"{key}.batch_size: must be >= 1, got {self.batch_size}")
        if self.num_threads < 0:
            raise ConfigError(f"{key}.num_threads: must be >= 0, got {self.num_threads}")
        if self.max_test_samples is not None and self.max_test_samples < 1:
            raise ConfigError(f"{key}.max_test_samples: must be null or >= 1, "
                              f"got {self.max_test_samples}")


@dataclass(frozen=True)
class Explore:
    """The exploration benchmark (docs/method.md section 10)."""

    rooms: tuple[str, ...]
    """Rooms held out for exploration: never in the dataset."""
    starts: tuple[int, ...]
    """Start views of every run (docs/method.md section 10: horizontal, about 72 degrees apart);
    each must be a view id of the room's sphere (checked at run time)."""
    steps: int
    """Moves per run; coverage is recorded after the start view and after every move."""
    strategies: tuple[str, ...]
    """Strategies to run: ``nbv.names.HANDCRAFTED_STRATEGIES`` and model names
    (``models/<name>/model.pt``)."""
    count_pixel_stride: int
    """Count casts the depth camera's pixel rays at rows/columns 0, s, 2s, ... of the image."""
    combgain_ray_stride: int
    """CombGain's entropy gain walks every s-th row and column of the utility-map rays."""
    combgain_cnn_weight: float
    """CombGain = gain / best gain + this weight * CNNDepth's probability: CNNDepth decides
    between directions whose gains are within this share of the best."""
    early_step: int
    """The step at which findings compare "early" exploration speed."""
    close_margin: float
    """Two final coverages within this margin count as "close" in the findings."""
    approach_ratio: float
    """A final coverage at least this share of OracleDepth2's "approaches" it (findings)."""
    jobs: int
    """Worker processes over (room, start) runs (fork); 1 = in-process. Results do not
    depend on it; decision timings are only comparable at 1."""

    def validate(self, key: str) -> None:
        if not self.rooms:
            raise ConfigError(f"{key}.rooms: list at least one room")
        if not self.starts:
            raise ConfigError(f"{key}.starts: list at least one start view")
        if len(set(self.starts)) != len(self.starts):
            raise ConfigError(f"{key}.starts: a start view is listed twice: {list(self.starts)}")
        for i, s in enumerate(self.starts):
            if s < 0:
                raise ConfigError(f"{key}.starts[{i}]: a view id is >= 0, got {s}")
        if not self.strategies:
            raise ConfigError(f"{key}.strategies: list at least one strategy")
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError(f"{key}.strategies: a strategy is listed twice: "
                              f"{list(self.strategies)}")
        known = (*HANDCRAFTED_STRATEGIES, *MODELS)
        for name in self.strategies:
            if name not in known:
                raise ConfigError(f"{key}.strategies: unknown strategy {name!r} "
                                  f"(known: {', '.join(known)})")
        for name in ("steps", "count_pixel_stride", "combgain_ray_stride", "jobs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{key}.{name}: must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.early_step <= self.steps:
            raise ConfigError(f"{key}.early_step: must be in 0..steps ({self.steps}), "
                              f"got {self.early_step}")
        if not 0 <= self.close_margin <= 1:
            raise ConfigError(f"{key}.close_margin: must be in [0, 1], got {self.close_margin}")
        if self.combgain_cnn_weight < 0:
            raise ConfigError(f"{key}.combgain_cnn_weight: must be >= 0, "
                              f"got {self.combgain_cnn_weight}")
        if not 0 < self.approach_ratio <= 1:
            raise ConfigError(f"{key}.approach_ratio: must be in (0, 1], got {self.approach_ratio}")


@dataclass(frozen=True)
class Params:
    """The whole ``params.yaml``."""

    base: Base
    rooms: tuple[str, ...]
    """The rooms the pipeline renders (and later samples); each defined in scenes."""
    scenes: Scenes
    render: Render
    samples: Samples
    dataset: Dataset
    train: Train
    evaluate: Evaluate
    explore: Explore

    def validate(self, key: str) -> None:
        if not self.rooms:
            raise ConfigError("rooms: list at least one room")
        if len(set(self.rooms)) != len(self.rooms):
            raise ConfigError(f"rooms: a room is listed twice: {list(self.rooms)}")
        for name in self.rooms:
            self.scenes.room(name)
        for section, listed in (("dataset.train_rooms", self.dataset.train_rooms),
                                ("explore.rooms", self.explore.rooms),
                                ("evaluate.unseen_rooms", self.evaluate.unseen_rooms or ())):
            for name in listed:
                if name not in self.rooms:
                    raise ConfigError(f"{section}: {name!r} is not in rooms {list(self.rooms)}")
        both = set(self.dataset.train_rooms) & set(self.explore.rooms)
        if both:
            raise ConfigError(f"dataset.train_rooms: {sorted(both)[0]!r} is also an exploration "
                              "room (explore.rooms); held-out rooms never enter the dataset")
        both = set(self.dataset.train_rooms) & set(self.unseen_rooms)
        if both:
            raise ConfigError(f"evaluate.unseen_rooms: {sorted(both)[0]!r} is a training room "
                              "(dataset.train_rooms); unseen rooms never enter the dataset")

    @property
    def unseen_rooms(self) -> tuple[str, ...]:
        """The rooms the evaluate stage scores besides the test split (``evaluate.unseen_rooms``,
        null = ``explore.rooms``)."""
        if self.evaluate.unseen_rooms is None:
            return tuple(self.explore.rooms)
        return tuple(self.evaluate.unseen_rooms)


# --------------------------------------------------------------------------- #
# Loading
# --------------------------------------------------------------------------- #
def load_params(path: str | Path = "params.yaml") -> Params:
    """Load and validate ``params.yaml``; raises ConfigError naming the file and key."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameter file not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    try:
        return from_dict(Params, raw)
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


def section_hash(section: Any) -> str:
    """Stable short hash of a config section (written into outputs' metadata)."""
    blob = json.dumps(dataclasses.asdict(section), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
