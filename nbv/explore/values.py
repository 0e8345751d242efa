"""Value targets: what each move is worth to an expert looking further than two moves
(``train.target: value``, ``train.value_horizon``; docs/pipeline.md "Value targets").
Library; no DVC.

OracleDepth2's label ranks the four moves by the voxels the next two views would
reveal. At a state where every such gain is 0 it says nothing, and it never rewards a
move whose payoff lies further ahead. The value of move m at a state (the current view
v and the visited views, ``nbv.explore.simulate.Simulator``) is the coverage an expert
rollout gains over the next H moves after taking m:

* take m (to v' = move[v, m]) and integrate v';
* then H - 1 moves of the expert (OracleDepthK with the labels' K, ``samples.lookahead``;
  its gains at each view of the rollout, ties to the first of up, down, left, right, the
  runs' revisit rule);
* value_m = coverage after those H moves - coverage at the state (a share of the room's
  dome surface, ``nbv.explore.simulate``); -1 where move m does not exist.

Everything is a function of the state and the room's precomputed frame observations:
no random draw, no learned model. A rollout copies the state once per move and costs
H simulator steps and H - 1 expert decisions.
"""

from __future__ import annotations

import numpy as np

from nbv.explore.room import ExploreRoom
from nbv.explore.simulate import Simulator, choose_move
from nbv.explore.strategies import OracleDepth
from nbv.scenes.views import NO_MOVE

NO_VALUE = -1.0
"""The value of a move that does not exist."""


def move_values(room: ExploreRoom, sim: Simulator, view: int, horizon: int,
                expert: OracleDepth, revisits: str = "allow") -> np.ndarray:
    """(4,) float32 values of the four moves at ``sim``'s state at ``view`` (module
    docstring); ``sim`` is left as it is. ``expert`` must have been reset for ``room``."""
    if horizon < 1:
        raise ValueError(f"train.value_horizon: must be >= 1, got {horizon}")
    move = room.graph.move
    n_dome = len(room.dome)
    out = np.full(4, NO_VALUE, dtype=np.float32)
    for m in range(4):
        j = int(move[view, m])
        if j == NO_MOVE:
            continue
        s = sim.copy()
        v = j
        s.visit(v)
        for _ in range(horizon - 1):
            gains = expert.gains(v, s.state)
            c = choose_move(gains, move[v], s.visited if revisits == "avoid" else None)[0]
            v = int(move[v, c])
            s.visit(v)
        out[m] = (s.covered - sim.covered) / n_dome if n_dome else 0.0
    return out
