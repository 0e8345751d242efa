"""Next-best-view strategies of the exploration benchmark (docs/method.md section 10).

A strategy scores the four directions (up, down, left, right, ``nbv.common.names.DIRECTIONS``)
at the current view from the current voxel state; higher is better. The simulator
(``nbv.explore.simulate``) ranks the directions by score (ties: the first of up, down, left,
right) and takes the best one whose move exists (``explore.revisits: avoid``: the best
one whose move leads to an unvisited view, if any); no strategy applies a revisit rule
of its own. Every strategy scores all four
directions; a direction without a move gets -1 where the strategy looks at the view
it leads to (Count, the oracles, CombGain), so it ranks last.

==============  ========================================================================
strategy        score of direction m at view v, state S
==============  ========================================================================
Random          a uniform draw in [0, 1) per direction, from a generator seeded with
                (base.seed, crc32(room), start, crc32("Random"))
BaseGain        sum of the (110 x 120 by default) utility map of (S, v) over triangle m
                (``nbv.history.utility.base_gains``; over half m when ``train.partition`` is
                halves)
BaseGainRec     the same over half m (top, bottom, left, right halves, overlapping)
Count           distinct unknown voxels seen by the depth camera's pixel rays (every
                ``count_pixel_stride``-th row and column, pixel centres) from the view
                j = move[v, m]: each unit ray walks 5.5 m from j's centre, counting unknown
                voxels, and stops at the first occupied voxel or the grid's edge (Quin
                et al. 2013, "unknown voxels visible from the candidate")
OracleDepthK    voxels that become occupied when the true depth of the views 1..K moves
                ahead in direction m (each move repeated in the new view's own frame) is
                integrated into S (``nbv.history.oracle.lookahead_frames``, the label's
                definition): OracleDepthK with K = ``samples.lookahead`` (2 by default)
                is the policy the models imitate
<model>         the trained network's logits on the inputs the dataset stores for the
                same state (``nbv.learn.inputs.build_inputs`` of the view's S x S depth, its
                scaled depth and ``utility_input`` of the utility map of (S, v), with the
                partition ``train.partition``; a model reading the visits, CNN5DVisits,
                also the run's visited views, ``Strategy.visited``)
CombGain        g_m / max(g) + w * p_m: g_m is an entropy gain at the view j = move[v, m],
                the mean, over the utility-map rays of j (every ``combgain_ray_stride``-th
                row and column), of the entropy the ray walks through before its first
                occupied voxel (1 bit per unknown voxel, 0 per known one: the union rule
                keeps no probabilities); p_m is CNNDepth's softmax probability and w =
                ``combgain_cnn_weight``, so the gain leads and CNNDepth decides between
                directions whose gains are within w of the best (Wang et al. 2019 use the
                learnt direction to resolve the hand-crafted metric's ambiguities); when
                every gain is 0, p alone ranks
==============  ========================================================================

The utility map of a decision is computed by ``nbv.history.utility.utility_map``: the same
rays, traversal and rule as ``nbv.history.utility.utility_map_reference``, stopping each ray at
the voxel that decides it instead of walking the full 5.5 m first. Tests require the
two maps to be identical, and every exploration run checks it at its first and last
decision.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import TYPE_CHECKING

import numba
import numpy as np

from nbv.history.oracle import NO_GAIN, lookahead_frames
from nbv.history.utility import base_gains, map_rays_cam, utility_input, utility_map
from nbv.history.volume import max_steps, traverse
from nbv.scenes.views import NO_MOVE

if TYPE_CHECKING:  # pragma: no cover
    from nbv.explore.room import ExploreRoom


class StrategySkipped(Exception):
    """A strategy cannot run here (its model is missing or was skipped by training)."""


# --------------------------------------------------------------------------- #
# Kernels
# --------------------------------------------------------------------------- #
@numba.njit(cache=True, nogil=True)
def _count_unknown_kernel(state, o, dirs, t_end, origin, shape, inv_v, buf, stamp, tag):
    """Distinct unknown voxels on the rays o + t dirs[r], each walked until its first
    occupied voxel, t_end or the grid's edge. ``stamp`` holds the last tag that counted
    a voxel."""
    total = 0
    for r in range(dirs.shape[0]):
        n = traverse(o, dirs[r], t_end, origin, shape, inv_v, buf)
        for q in range(n):
            x = buf[q]
            s = state[x]
            if s == 2:
                break
            if s == 0 and stamp[x] != tag:
                stamp[x] = tag
                total += 1
    return total


@numba.njit(cache=True, nogil=True)
def _entropy_kernel(state, o, dirs, t_end, origin, shape, inv_v, buf):
    """Total entropy (bits) on the rays, each walked until its first occupied voxel:
    1 bit per unknown voxel passed (not distinct across rays), 0 per known one."""
    total = 0.0
    for r in range(dirs.shape[0]):
        n = traverse(o, dirs[r], t_end, origin, shape, inv_v, buf)
        for q in range(n):
            s = state[buf[q]]
            if s == 2:
                break
            if s == 0:
                total += 1.0
    return total


@numba.njit(cache=True, nogil=True)
def _new_occupied_kernel(state, occ, occ_ptr, frames, stamp, tag):
    """Distinct voxels that the frames see occupied and ``state`` does not hold occupied."""
    count = 0
    for f in frames:
        for q in range(occ_ptr[f], occ_ptr[f + 1]):
            x = occ[q]
            if state[x] != 2 and stamp[x] != tag:
                stamp[x] = tag
                count += 1
    return count


# --------------------------------------------------------------------------- #
# Utility map of a decision
# --------------------------------------------------------------------------- #
def pixel_rays_unit(camera, stride: int) -> np.ndarray:
    """(R, 3) float64 unit camera-frame rays through the pixel centres of rows and
    columns 0, s, 2s, ... (rows first), as the depth camera sees them."""
    d = camera.pixel_rays(stride).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def count_unknown(state: np.ndarray, grid, T_world_cam: np.ndarray, rays_cam: np.ndarray,
                  max_range_m: float, stamp: np.ndarray, tag: int) -> int:
    """Distinct unknown voxels the unit camera-frame rays ``rays_cam`` of pose
    ``T_world_cam`` see before their first occupied voxel, within ``max_range_m`` (numba)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    buf = np.empty(max_steps(grid, max_range_m, 1.0), dtype=np.int64)
    return int(_count_unknown_kernel(state, T[:3, 3].copy(), rays_cam @ T[:3, :3].T,
                                     float(max_range_m), grid.origin_index,
                                     np.array(grid.shape, dtype=np.int64),
                                     1.0 / grid.voxel_size_m, buf, stamp, np.int32(tag)))


def entropy_gain(state: np.ndarray, grid, T_world_cam: np.ndarray, rays_cam: np.ndarray,
                 max_range_m: float) -> float:
    """Mean entropy (bits) per ray of the unit camera-frame rays of a pose (CombGain)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    buf = np.empty(max_steps(grid, max_range_m, 1.0), dtype=np.int64)
    total = _entropy_kernel(state, T[:3, 3].copy(), rays_cam @ T[:3, :3].T, float(max_range_m),
                            grid.origin_index, np.array(grid.shape, dtype=np.int64),
                            1.0 / grid.voxel_size_m, buf)
    return float(total / len(rays_cam))


def lookahead(graph, v: int, m: int, k: int) -> list[int]:
    """The views 1..k moves ahead of ``v`` in direction ``m`` (each move from the view
    reached, in its own frame), stopping where a move does not exist:
    ``nbv.history.oracle.lookahead_frames``, the labels' definition."""
    return lookahead_frames(graph.move, v, m, k)


def run_seed(seed: int, room: str, start: int, strategy: str) -> list[int]:
    """Entropy of a run's random draws: root seed, crc32(room), start view, crc32(strategy)."""
    return [int(seed), zlib.crc32(room.encode()), int(start), zlib.crc32(strategy.encode())]


# --------------------------------------------------------------------------- #
# Strategies
# --------------------------------------------------------------------------- #
class Strategy:
    """Base class: ``reset`` before each run, then ``scores`` once per decision."""

    name: str = ""
    uses_utility_map: bool = False
    visited: np.ndarray | None = None
    """(V,) bool, the views visited so far (the current one included): the run's
    ``Simulator.visited`` itself, updated in place, which ``run_episode`` binds after
    ``reset`` (None before). Only a model reading the visits (CNN5DVisits) looks at it."""

    def reset(self, room: "ExploreRoom", start: int, seed: int) -> None:
        self.room = room
        self.visited = None

    def scores(self, view: int, state: np.ndarray) -> np.ndarray:
        """(4,) float64 scores of up, down, left, right (higher is better)."""
        raise NotImplementedError

    def utility_map(self, view: int, state: np.ndarray) -> np.ndarray:
        room = self.room
        return utility_map(state, room.grid, room.graph.T_world_cam[view], room.depth_max_m,
                           room.geometry)

    def per_move(self, view: int, score_pose) -> np.ndarray:
        """(4,) ``score_pose(T_world_cam)`` of the pose each direction moves to, in
        direction order; ``NO_GAIN`` where the move does not exist."""
        graph = self.room.graph
        out = np.full(4, float(NO_GAIN))
        for m in range(4):
            j = int(graph.move[view, m])
            if j != NO_MOVE:
                out[m] = score_pose(graph.T_world_cam[j])
        return out


class RandomStrategy(Strategy):
    name = "Random"

    def reset(self, room, start, seed):
        super().reset(room, start, seed)
        self.rng = np.random.default_rng(run_seed(seed, room.name, start, self.name))

    def scores(self, view, state):
        return self.rng.random(4)


class BaseGain(Strategy):
    """Sum of the utility map per triangle (``halves=False``) or half (BaseGainRec)."""

    uses_utility_map = True

    def __init__(self, halves: bool = False, name: str | None = None):
        self.halves = halves
        self.name = name or ("BaseGainRec" if halves else "BaseGain")

    def scores(self, view, state):
        return base_gains(self.utility_map(view, state), halves=self.halves).astype(np.float64)


class _Stamped(Strategy):
    """A strategy with a per-room scratch grid of tags (distinct-voxel counting)."""

    def reset(self, room, start, seed):
        super().reset(room, start, seed)
        if getattr(self, "_stamp", None) is None or len(self._stamp) != room.grid.n_voxels:
            self._stamp = np.zeros(room.grid.n_voxels, dtype=np.int32)
            self._tag = 0

    def _next_tag(self) -> int:
        self._tag += 1
        if self._tag >= np.iinfo(np.int32).max:
            self._stamp[:] = 0
            self._tag = 1
        return self._tag


class Count(_Stamped):
    """Distinct unknown voxels visible from each candidate's next pose (Quin et al. 2013)."""

    name = "Count"

    def __init__(self, pixel_stride: int):
        self.pixel_stride = pixel_stride

    def reset(self, room, start, seed):
        super().reset(room, start, seed)
        self._rays = pixel_rays_unit(room.camera, self.pixel_stride)

    def scores(self, view, state):
        room = self.room
        return self.per_move(view, lambda T: count_unknown(
            state, room.grid, T, self._rays, room.depth_max_m, self._stamp, self._next_tag()))


class OracleDepth(_Stamped):
    """Voxels that become occupied with the true depth of the views 1..k moves ahead."""

    def __init__(self, k: int):
        assert k >= 1, k
        self.k = k
        self.name = "OracleDepth" if k == 1 else f"OracleDepth{k}"

    def gains(self, view: int, state: np.ndarray) -> np.ndarray:
        """(4,) int64 gains, -1 where the first move does not exist."""
        room = self.room
        out = np.full(4, NO_GAIN, dtype=np.int64)
        for m in range(4):
            frames = lookahead(room.graph, view, m, self.k)
            if frames:
                out[m] = _new_occupied_kernel(state, room.obs.occ, room.obs.occ_ptr,
                                              np.asarray(frames, dtype=np.int64), self._stamp,
                                              np.int32(self._next_tag()))
        return out

    def scores(self, view, state):
        return self.gains(view, state).astype(np.float64)


class Learned(Strategy):
    """A trained network (``models/<name>/model.pt``, or an on-policy round's
    ``models_onpolicy/<round>/<model>/model.pt`` named ``<model>@<round>``) on the
    dataset's inputs, their utility channels partitioned by ``partition``
    (``train.partition``)."""

    def __init__(self, name: str, net, partition: str = "triangles"):
        from nbv.common.names import split_round
        from nbv.learn.inputs import sources

        self.name = name
        self.model = split_round(name)[0]
        self.net = net
        self.partition = partition
        self.sources = sources(self.model)
        self.uses_utility_map = "utility" in self.sources
        self.uses_visits = "visits" in self.sources

    def inputs(self, view: int, state: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """((1, C, S, S) float32 network input, (H, W) uint8 utility map or None
        when the model reads no utility channel). A model reading the visits reads
        ``self.visited`` (``Strategy.visited``) and the room's moves (``visit_bits``)."""
        from nbv.learn.inputs import build_inputs, visit_bits

        room = self.room
        umap = self.utility_map(view, state) if self.uses_utility_map else None
        arrays = {"depth": room.depth_input[view][None],
                  "scaled_depth": room.scaled_depth_input[view][None],
                  "utility": None if umap is None else utility_input(umap, room.input_size)[None]}
        if self.uses_visits:
            if self.visited is None:
                raise ValueError(f"{self.name} reads the visited views: set Strategy.visited "
                                 "(run_episode binds Simulator.visited)")
            arrays["visits"] = visit_bits([view], self.visited[None], room.graph.move)
        x = build_inputs(self.model, {k: arrays[k] for k in self.sources}, room.depth_max_m,
                         self.partition)
        return x, umap

    def logits(self, view: int, state: np.ndarray) -> np.ndarray:
        import torch

        x, _ = self.inputs(view, state)
        with torch.inference_mode():
            t = torch.from_numpy(x).contiguous(memory_format=torch.channels_last)
            return self.net(t)[0].double().numpy()

    def scores(self, view, state):
        return self.logits(view, state)


class CombGain(Strategy):
    """An entropy gain per candidate view, with CNNDepth's probabilities as tie-breaker."""

    name = "CombGain"

    def __init__(self, cnn_depth: Learned, ray_stride: int, cnn_weight: float):
        self.cnn = cnn_depth
        self.ray_stride = ray_stride
        self.cnn_weight = cnn_weight

    def reset(self, room, start, seed):
        super().reset(room, start, seed)
        self.cnn.reset(room, start, seed)
        s = self.ray_stride
        self._rays = map_rays_cam(room.geometry)[::s, ::s].reshape(-1, 3)

    def gains(self, view: int, state: np.ndarray) -> np.ndarray:
        """(4,) mean entropy (bits per ray) at each candidate view, -1 without a move."""
        room = self.room
        return self.per_move(view, lambda T: entropy_gain(state, room.grid, T, self._rays,
                                                          room.depth_max_m))

    def probabilities(self, view: int, state: np.ndarray) -> np.ndarray:
        """(4,) CNNDepth's softmax probabilities of up, down, left, right."""
        z = self.cnn.logits(view, state)
        p = np.exp(z - z.max())
        return p / p.sum()

    def scores(self, view, state):
        p = self.probabilities(view, state)
        g = self.gains(view, state)
        best = g.max()
        s = p if best <= 0 else g / best + self.cnn_weight * p
        return np.where(g < 0, -1.0, s)


# --------------------------------------------------------------------------- #
# Building the strategy list
# --------------------------------------------------------------------------- #
def load_network(models_dir: str | Path, name: str, weights_path=None,
                 settings: tuple[dict, str] | None = None):
    """The trained network of model ``name`` from ``models_dir/<name>/model.pt``, ready
    for single-sample CPU inference (eval mode; a CNN with batch norm folded and frozen
    for one sample, ``nbv.learn.nets.for_single_sample``).

    Raises StrategySkipped when the model was skipped by training (``skipped.json``),
    its checkpoint is missing, or an MLP model lacks its ResNet-101 weights;
    ``nbv.learn.checkpoint.CheckpointError`` when a checkpoint exists but is unusable, or was
    trained with design settings other than ``settings`` = (data settings, partition)
    (``nbv.learn.checkpoint.check_settings``).
    """
    from nbv.learn.checkpoint import (
        CHECKPOINT_FILE,
        SKIPPED_FILE,
        ModelSkipped,
        build_model,
        check_settings,
        load_trained,
    )
    from nbv.learn.nets import ExHistCNN, for_single_sample
    from nbv.learn.resnet import MissingWeights

    folder = Path(models_dir) / name
    if not (folder / CHECKPOINT_FILE).is_file() and not (folder / SKIPPED_FILE).is_file():
        raise StrategySkipped(f"{folder / CHECKPOINT_FILE}: checkpoint not found (train the model)")
    try:
        ckpt = load_trained(folder, name)
    except ModelSkipped as exc:
        raise StrategySkipped(str(exc)) from None
    if settings is not None:
        check_settings(ckpt, *settings)
    try:
        net = build_model(ckpt, weights_path)
    except MissingWeights as exc:
        raise StrategySkipped(f"{name}: {exc}") from None
    return for_single_sample(net) if isinstance(net, ExHistCNN) else net.eval()


def build_strategies(names, cfg, models_dir: str | Path | None, weights_path=None,
                     networks: dict | None = None, partition: str = "triangles",
                     data_settings: dict | None = None,
                     onpolicy_dir: str | Path | None = None
                     ) -> tuple[list[Strategy], dict[str, str]]:
    """The strategies ``names`` (``explore.strategies``) and {skipped name: reason}.

    Learned strategies load ``models_dir/<name>/model.pt``, and ``<model>@<round>``
    loads ``onpolicy_dir/<round>/<model>/model.pt`` (``load_network``, which
    refuses a model trained with design settings other than ``data_settings`` and
    ``partition`` when ``data_settings`` is given) unless ``networks`` already holds a
    network for the name (tests, benchmarks); CombGain needs CNNDepth's. ``cfg`` is the
    ``explore`` section; ``partition`` (``train.partition``) is BaseGain's and the
    learned models' partition.
    """
    from nbv.common.names import is_learned, split_round

    networks = dict(networks or {})
    skipped: dict[str, str] = {}

    def network(name: str):
        if name not in networks:
            model, round_name = split_round(name)
            folder = models_dir if round_name is None else (
                None if onpolicy_dir is None else Path(onpolicy_dir) / round_name)
            if folder is None:
                raise StrategySkipped(f"{name}: no models folder given")
            networks[name] = load_network(folder, model, weights_path,
                                          None if data_settings is None
                                          else (data_settings, partition))
        return networks[name]

    out: list[Strategy] = []
    for name in names:
        try:
            if name == "Random":
                out.append(RandomStrategy())
            elif name in ("BaseGain", "BaseGainRec"):
                out.append(BaseGain(halves=name == "BaseGainRec" or partition == "halves",
                                    name=name))
            elif name == "Count":
                out.append(Count(cfg.count_pixel_stride))
            elif name in ("OracleDepth", "OracleDepth2", "OracleDepth3"):
                out.append(OracleDepth(int(name[-1]) if name[-1].isdigit() else 1))
            elif name == "CombGain":
                try:
                    net = network("CNNDepth")
                except StrategySkipped as exc:
                    raise StrategySkipped(f"CombGain needs CNNDepth: {exc}") from None
                out.append(CombGain(Learned("CNNDepth", net), cfg.combgain_ray_stride,
                                    cfg.combgain_cnn_weight))
            elif is_learned(name):
                out.append(Learned(name, network(name), partition))
            else:
                raise ValueError(f"explore.strategies: unknown strategy {name!r}")
        except StrategySkipped as exc:
            skipped[name] = str(exc)
    return out, skipped
