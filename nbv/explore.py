"""The exploration simulator and benchmark runs (docs/method.md section 10). Library; no DVC.

A run starts at view ``start`` and makes ``steps`` moves:

* step 0: integrate the start view's depth; ``coverage[0]`` is the coverage after it;
* step t = 1..steps: ask the strategy for its scores at view v_{t-1} (timed: utility
  map and scores, ``decision_ms[t-1]``), take the best-ranked direction whose move
  exists (``nbv.views``; ranking ties go to the first of up, down, left, right), move
  to v_t, integrate v_t's depth; ``coverage[t]`` is the coverage after v_0..v_t.

So a run has ``steps + 1`` coverage values and ``steps`` decisions. ``fallback[t]`` is
True when move t was not the strategy's first choice (that direction had no move);
``moves[t]`` is the direction index of move t (-1 at step 0).

State: the dense flat uint8 state of ``nbv.volume`` (unknown / free / occupied),
updated with each visited view's precomputed observation (``FrameObservations``) by
the union rule: the view's free voxels become free unless occupied, then its occupied
voxels become occupied. That is exactly the state integrating the frames gives, in any
order, and exactly the state the dataset's samples are computed on (the samples
stage observes the frames with the same grid, ``samples.pixel_stride`` and free
sphere); revisiting a view adds nothing.

Coverage (docs/method.md section 5) = |occupied ∩ dome surface| / |dome surface|, kept
incrementally: a voxel newly occupied counts when it is a dome voxel (with the union
rule every occupied voxel is one; the mask is applied anyway). The dome surface is
the samples stage's ``dome.npz``, checked against the room's observations.

AUC = the mean of a run's ``steps + 1`` coverage values (the area under the coverage
curve over steps 0..steps normalised to [0, 1]; NextBestPath's AUC).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .config import ConfigError
from .explore_room import ExploreError, ExploreRoom
from .names import DIRECTIONS
from .strategies import Strategy
from .views import NO_MOVE
from .volume import empty_state


# --------------------------------------------------------------------------- #
# The simulator
# --------------------------------------------------------------------------- #
class Simulator:
    """The voxel state of one run and its coverage, updated view by view."""

    def __init__(self, room: ExploreRoom):
        self.room = room
        self.state = empty_state(room.grid, room.obs.sphere_free)
        self.visited = np.zeros(room.n_views, dtype=bool)
        self.covered = 0

    def visit(self, view: int) -> None:
        """Integrate ``view``'s observation (union rule); a revisit adds nothing."""
        if self.visited[view]:
            return
        self.visited[view] = True
        new = self.room.obs.add(self.state, view)
        self.covered += int(np.count_nonzero(self.room.in_dome[new]))

    @property
    def coverage(self) -> float:
        n = len(self.room.dome)
        return self.covered / n if n else 0.0


def choose_move(scores: np.ndarray, moves: np.ndarray) -> tuple[int, int]:
    """(direction, rank) of the best-scored direction whose move exists: directions
    ranked by score, ties to the first of up, down, left, right; rank 0 = first choice."""
    s = np.asarray(scores, dtype=np.float64)
    assert s.shape == (4,) and np.isfinite(s).all(), s
    for rank, m in enumerate(np.argsort(-s, kind="stable")):
        if moves[m] != NO_MOVE:
            return int(m), rank
    raise ExploreError("a view without any move: the view graph is broken")


@dataclass(frozen=True)
class Episode:
    """One run: (steps + 1) views, moves (-1 at step 0), fallbacks and coverages, and
    the ``steps`` decision times in milliseconds (module docstring)."""

    strategy: str
    room: str
    start: int
    views: np.ndarray
    moves: np.ndarray
    fallback: np.ndarray
    coverage: np.ndarray
    decision_ms: np.ndarray

    @property
    def final(self) -> float:
        return float(self.coverage[-1])

    @property
    def auc(self) -> float:
        return float(self.coverage.mean())


def check_start(room: ExploreRoom, start: int) -> None:
    if not 0 <= start < room.n_views:
        raise ConfigError(f"explore.starts: view {start} does not exist in room {room.name!r} "
                          f"(views 0..{room.n_views - 1})")


def check_utility_map(room: ExploreRoom, view: int, state: np.ndarray) -> None:
    """ExploreError unless the fast utility map equals the reference one."""
    from .utility import utility_map, utility_map_reference

    T = room.graph.T_world_cam[view]
    if not np.array_equal(utility_map(state, room.grid, T, room.depth_max_m, room.geometry),
                          utility_map_reference(state, room.grid, T, room.depth_max_m,
                                                room.geometry)):
        raise ExploreError(f"{room.name}, view {view}: the fast utility map differs from "
                           "nbv.utility.utility_map_reference")


def run_episode(room: ExploreRoom, strategy: Strategy, start: int, steps: int, seed: int,
                check: bool = True) -> Episode:
    """One run of ``strategy`` from view ``start`` (module docstring). ``check``
    compares the fast utility map with the dataset's at the first and last decision."""
    check_start(room, start)
    strategy.reset(room, start, seed)
    sim = Simulator(room)
    move = room.graph.move
    views = np.empty(steps + 1, dtype=np.int64)
    moves = np.full(steps + 1, -1, dtype=np.int8)
    fallback = np.zeros(steps + 1, dtype=bool)
    coverage = np.empty(steps + 1, dtype=np.float64)
    decision_ms = np.empty(steps, dtype=np.float64)
    v = int(start)
    sim.visit(v)
    views[0], coverage[0] = v, sim.coverage
    for t in range(1, steps + 1):
        if check and strategy.uses_utility_map and t in (1, steps):
            check_utility_map(room, v, sim.state)
        t0 = time.perf_counter()
        scores = strategy.scores(v, sim.state)
        decision_ms[t - 1] = (time.perf_counter() - t0) * 1e3
        m, rank = choose_move(scores, move[v])
        v = int(move[v, m])
        sim.visit(v)
        views[t], moves[t], fallback[t], coverage[t] = v, m, rank > 0, sim.coverage
    return Episode(strategy=strategy.name, room=room.name, start=int(start), views=views,
                   moves=moves, fallback=fallback, coverage=coverage, decision_ms=decision_ms)


def _run_start(shared: dict, start: int) -> list[Episode]:
    return [run_episode(shared["room"], s, start, shared["steps"], shared["seed"])
            for s in shared["strategies"]]


def run_room(room: ExploreRoom, strategies: list[Strategy], starts, steps: int, seed: int,
             jobs: int = 1, progress: bool = False) -> list[Episode]:
    """Every strategy from every start of one room, in (start, strategy) order. With
    ``jobs`` > 1 the starts are spread over forked workers; the episodes are identical
    (decision times aside)."""
    from tqdm import tqdm

    from .runner import map_chunks

    for s in starts:
        check_start(room, s)
    starts = [int(s) for s in starts]
    shared = {"room": room, "strategies": strategies, "steps": steps, "seed": seed}
    if jobs <= 1:
        out = []
        with tqdm(total=len(starts) * len(strategies), desc=f"explore {room.name}", unit="run",
                  disable=not progress, mininterval=1.0) as bar:
            for start in starts:
                for s in strategies:
                    bar.set_postfix_str(f"start {start} {s.name}")
                    out.append(run_episode(room, s, start, steps, seed))
                    bar.update(1)
        return out
    with tqdm(total=len(starts), desc=f"explore {room.name}", unit="start",
              disable=not progress, mininterval=1.0) as bar:
        parts = map_chunks(_run_start, shared, starts, jobs, progress=lambda i: bar.update(1))
    return [e for p in parts for e in p]


# --------------------------------------------------------------------------- #
# Summaries
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class StrategySummary:
    """One strategy over all its (room, start) runs."""

    name: str
    runs: int
    mean_curve: np.ndarray      # (steps + 1,) mean coverage per step
    std_curve: np.ndarray       # (steps + 1,) standard deviation over runs per step
    final_mean: float
    final_std: float
    auc_mean: float
    auc_std: float
    fallbacks: int              # moves that were not the first choice, all runs
    median_ms: float            # median decision time, all decisions
    p90_ms: float
    decisions: int


def summarise(episodes: list[Episode], order) -> dict[str, StrategySummary]:
    """Per strategy (in ``order``, those with episodes): curves, final coverage and AUC
    (mean and standard deviation over runs), fallbacks and decision times."""
    out = {}
    for name in order:
        eps = [e for e in episodes if e.strategy == name]
        if not eps:
            continue
        cov = np.stack([e.coverage for e in eps])
        finals = cov[:, -1]
        aucs = cov.mean(axis=1)
        ms = np.concatenate([e.decision_ms for e in eps])
        out[name] = StrategySummary(
            name=name, runs=len(eps), mean_curve=cov.mean(axis=0), std_curve=cov.std(axis=0),
            final_mean=float(finals.mean()), final_std=float(finals.std()),
            auc_mean=float(aucs.mean()), auc_std=float(aucs.std()),
            fallbacks=int(sum(int(e.fallback.sum()) for e in eps)),
            median_ms=float(np.median(ms)) if len(ms) else 0.0,
            p90_ms=float(np.percentile(ms, 90)) if len(ms) else 0.0, decisions=int(len(ms)))
    return out


@dataclass(frozen=True)
class Trajectories:
    """What the trajectory picture shows for one (room, start): the dome surface's
    directions from the capture centre and, per strategy, the camera path and which
    dome voxels its run covered."""

    room: str
    start: int
    dome_az_el_deg: np.ndarray              # (N, 2) azimuth, elevation of dome voxels
    covered: dict[str, np.ndarray]          # strategy -> (N,) bool
    path_az_el_deg: dict[str, np.ndarray]   # strategy -> (steps + 1, 2) optical axes
    final: dict[str, float]


def az_el_deg(vectors: np.ndarray) -> np.ndarray:
    """(N, 2) azimuth (atan2(y, x)) and elevation of world vectors, degrees."""
    v = np.asarray(vectors, dtype=np.float64)
    n = np.linalg.norm(v, axis=1)
    return np.degrees(np.stack([np.arctan2(v[:, 1], v[:, 0]),
                                np.arcsin(np.clip(v[:, 2] / np.where(n > 0, n, 1), -1, 1))],
                               axis=1))


def trajectories(room: ExploreRoom, episodes: list[Episode], start: int,
                 max_points: int = 12000) -> Trajectories:
    """The ``start`` runs of ``room`` for the picture; the dome is thinned to at most
    ``max_points`` voxels (every k-th)."""
    step = max(1, int(np.ceil(len(room.dome) / max_points)))
    dome = room.dome[::step]
    dirs = room.grid.centres_m(dome) - room.centre_m
    covered, paths, final = {}, {}, {}
    axes = room.graph.R_world_cam[:, :, 2]
    for e in episodes:
        if e.room != room.name or e.start != start:
            continue
        occ = room.obs.occupied(np.unique(e.views))
        covered[e.strategy] = np.isin(dome, occ)
        paths[e.strategy] = az_el_deg(axes[e.views])
        final[e.strategy] = e.final
    return Trajectories(room=room.name, start=int(start), dome_az_el_deg=az_el_deg(dirs),
                        covered=covered, path_az_el_deg=paths, final=final)


def direction_name(m: int) -> str:
    return DIRECTIONS[m] if m >= 0 else ""
