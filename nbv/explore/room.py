"""A room ready to explore: its view graph, per-frame observations, dome and each
view's network depth inputs (docs/method.md section 10). Read by the simulator
(``nbv.explore.simulate``) and the strategies (``nbv.explore.strategies``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nbv.common import design
from nbv.common.camera import Camera
from nbv.history.room_volume import DOME_FILE, read_dome, room_volume
from nbv.history.samplefile import SAMPLES_FILE, SamplesError, read_samples
from nbv.history.samples import view_inputs
from nbv.history.utility import DEFAULT_MAP, INPUT_SIZE, MapGeometry
from nbv.history.volume import FrameObservations, Grid, dome_surface
from nbv.scenes.frames import FRAMES_FILE, read_frames
from nbv.scenes.scenefile import read_scene
from nbv.scenes.views import ViewGraph


class ExploreError(ValueError):
    """The exploration inputs are inconsistent (names the file or parameter)."""


# --------------------------------------------------------------------------- #
# A room ready to explore
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class ExploreRoom:
    """Everything a run reads of one room.

    Attributes:
        name: room name.
        graph: ``nbv.scenes.views.ViewGraph`` of the capture sphere (moves).
        camera: ``nbv.common.camera.Camera`` of the depth frames.
        obs: per-frame observations (free / occupied voxel lists) on the room's grid.
        dome: sorted int64 flat indices of the dome surface (100% coverage).
        depth_input, scaled_depth_input: (V, S, S) float32 metres, each view's network
            depth inputs (``nbv.history.samples.view_inputs``, what samples.h5 stores).
        depth_max_m: sensor range (utility and Count rays walk it).
        centre_m: (3,) capture centre, world metres.
        geometry: the utility map's angular grid (``samples.map_fov_deg``,
            ``samples.map_step_deg``).
        input_size: S, the side of the network inputs (``samples.input_size``).
    """

    name: str
    graph: ViewGraph
    camera: Camera
    obs: FrameObservations
    dome: np.ndarray
    depth_input: np.ndarray
    scaled_depth_input: np.ndarray
    depth_max_m: float
    centre_m: np.ndarray
    geometry: MapGeometry = DEFAULT_MAP
    input_size: int = INPUT_SIZE
    in_dome: np.ndarray = field(repr=False, default=None)

    def __post_init__(self):
        if self.in_dome is None:
            mask = np.zeros(self.obs.grid.n_voxels, dtype=bool)
            mask[self.dome] = True
            object.__setattr__(self, "in_dome", mask)

    @property
    def grid(self) -> Grid:
        return self.obs.grid

    @property
    def n_views(self) -> int:
        return self.graph.n_views


def make_room(name: str, depth_m: np.ndarray, graph: ViewGraph, camera: Camera,
              obs: FrameObservations, depth_max_m: float, centre_m,
              dome: np.ndarray | None = None, geometry: MapGeometry = DEFAULT_MAP,
              input_size: int = INPUT_SIZE) -> ExploreRoom:
    """An ``ExploreRoom`` from full-resolution depth (only its input_size x input_size
    inputs are kept). ``dome`` defaults to the surface of all frames
    (``nbv.history.volume.dome_surface``)."""
    assert depth_m.shape == (graph.n_views, camera.height, camera.width), depth_m.shape
    inputs = view_inputs(depth_m, camera, input_size, geometry)
    return ExploreRoom(name=name, graph=graph, camera=camera, obs=obs,
                       dome=dome_surface(obs) if dome is None else np.asarray(dome, np.int64),
                       depth_input=inputs["depth"], scaled_depth_input=inputs["scaled_depth"],
                       depth_max_m=float(depth_max_m), centre_m=np.asarray(centre_m, np.float64),
                       geometry=geometry, input_size=int(input_size))


def load_room(name: str, scene_dir, render_dir, samples_dir, base, samples_cfg, jobs: int = 1,
              progress: bool = False, scheduler=None) -> ExploreRoom:
    """Read a room's render and dome, observe every frame once (as the samples stage
    does, ``samples`` parameters; on ``jobs`` local processes or a Dask ``scheduler``)
    and check that the observations give the stored dome and that the room's samples
    file has the design settings of ``samples_cfg``."""
    try:
        read_samples(Path(samples_dir) / SAMPLES_FILE, [], design.data_settings(samples_cfg))
    except SamplesError as exc:
        raise ExploreError(str(exc)) from None
    scene = read_scene(scene_dir)
    frames = read_frames(Path(render_dir) / FRAMES_FILE)
    dome_path = Path(samples_dir) / DOME_FILE
    grid, dome = read_dome(dome_path)
    cfg = dataclasses.replace(samples_cfg, jobs=jobs)
    vol = room_volume(frames, scene.bounds_m, base, cfg, progress=progress, scheduler=scheduler)
    if (vol.grid.shape != grid.shape or not np.array_equal(vol.grid.origin_index, grid.origin_index)
            or vol.grid.voxel_size_m != grid.voxel_size_m):
        raise ExploreError(f"{dome_path}: grid {grid.shape} differs from the one the room's "
                           f"scene and base parameters give ({vol.grid.shape}); rerun the "
                           "samples stage")
    if not np.array_equal(dome_surface(vol.obs), dome):
        raise ExploreError(f"{dome_path}: the dome surface differs from the observations of "
                           f"{render_dir} with the current samples parameters; rerun the "
                           "samples stage")
    room = make_room(name, frames.depth_m, frames.graph, frames.camera, vol.obs,
                     base.depth_max_m, frames.attrs["centre_m"], dome,
                     MapGeometry.of(samples_cfg.map_fov_deg, samples_cfg.map_step_deg),
                     samples_cfg.input_size)
    del frames
    return room
