"""OracleDepthK look-ahead gains and labels (docs/method.md section 7).

For each direction m of a sample (view v, history H): integrate the true depth of
the views 1..K moves away in direction m (each move repeated from the view reached,
in its own frame; K = ``samples.lookahead``, 2 by default: OracleDepth2) into a copy
of the history; gain_m = |occupied(H + j1 + .. + jK)| - |occupied(H)|, the voxels that
become occupied. With the union rule of ``nbv.history.volume`` that is |occ(j1) ∪ .. ∪ occ(jK)
minus occ(H)|, which the fast path counts from per-frame observations. A direction
exists when its one-step move exists (-1 gain otherwise); the frames stop at the
first move that does not exist.

Label = argmax over existing directions. Ties: ``tie_break = "first"`` takes the
first of up, down, left, right (default), ``"random"`` draws among the tied with the
sample's generator; either way ``n_tied`` records how many shared the best gain.
A sample whose existing gains are all 0 is flagged ``all_zero``.
"""

from __future__ import annotations

import numpy as np

from nbv.scenes.views import NO_MOVE

NO_GAIN = -1


def label_from_gains(gains: np.ndarray, tie_break: str = "first",
                     rng: np.random.Generator | None = None) -> tuple[int, int, bool]:
    """(label, n_tied, all_zero) of a sample's (4,) gains (-1 = no move)."""
    g = np.asarray(gains)
    exists = g != NO_GAIN
    if not exists.any():
        raise ValueError("no direction has a move; the view graph is broken")
    best = g[exists].max()
    tied = np.flatnonzero(exists & (g == best))
    if tie_break == "first" or len(tied) == 1:
        label = int(tied[0])
    elif tie_break == "random":
        if rng is None:
            raise ValueError("tie_break='random' needs the sample's generator")
        label = int(rng.choice(tied))
    else:
        raise ValueError(f"samples.tie_break: unknown {tie_break!r}")
    return label, int(len(tied)), bool(best == 0)


LOOKAHEADS = (1, 2, 3)
"""The look-ahead depths ``samples.lookahead`` takes (OracleDepth, OracleDepth2, OracleDepth3)."""


def lookahead_frames(move: np.ndarray, v: int, m: int, k: int = 2) -> list[int]:
    """The frames integrated for direction m from view v: the views 1..k moves ahead,
    [j1, .., jk], each move taken from the view reached (``move``; for k = 2 the second
    is ``ViewGraph.move2``), stopping at the first move that does not exist."""
    out, cur = [], int(v)
    for _ in range(k):
        cur = int(move[cur, m])
        if cur == NO_MOVE:
            break
        out.append(cur)
    return out


def gains_from_bits(candidate_bits: list[np.ndarray | None], masks: np.ndarray) -> np.ndarray:
    """(S, 4) int32 gains of histories ``masks`` (S,) from, per direction, the
    occupied-frame bits of the voxels the look-ahead frames see occupied (None =
    no move): a voxel counts when no frame of the history saw it occupied."""
    masks = np.asarray(masks, dtype=np.uint16)
    out = np.full((len(masks), 4), NO_GAIN, dtype=np.int32)
    for m, bits in enumerate(candidate_bits):
        if bits is None:
            continue
        for s, h in enumerate(masks):
            out[s, m] = np.count_nonzero((bits & h) == 0)
    return out
