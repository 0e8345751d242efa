"""Input channels of the paper's models (DESIGN.md section 9), without torch.

Input channels (each 64 x 64 float32) per model; depth enters as metres / depth_max_m:

===============  ==========================================================
model            channels
===============  ==========================================================
CNNDepth         depth
CNNUtility       utility
CNN2D            depth, utility
CNN2DScaled      scaled depth, utility
CNN4D            utility in the up, down, left, right triangles
CNN5D            depth, utility in the four triangles
MLP2D, MLP4D,    as CNN2D, CNN4D, CNN5D, CNN2DScaled, through per-channel
MLP5D,           ResNet101 features and a 4-layer MLP
MLP2DScaled
===============  ==========================================================
"""

from __future__ import annotations

import numpy as np

from .names import CNN_MODELS, MLP_MODELS, MODEL_INPUTS  # noqa: F401  (re-exported)
from .utility import INPUT_SIZE, triangle_masks


def n_channels(model: str) -> int:
    """Number of input channels of ``model``."""
    return sum(4 if c == "utility4" else 1 for c in _recipe(model))


def _recipe(model: str) -> tuple[str, ...]:
    try:
        return MODEL_INPUTS[model]
    except KeyError:
        raise ValueError(f"unknown model {model!r}; known: {', '.join(MODEL_INPUTS)}") from None


def build_inputs(model: str, depth_m: np.ndarray, scaled_depth_m: np.ndarray,
                 utility: np.ndarray, depth_max_m: float) -> np.ndarray:
    """Stack the input channels of ``model``.

    Args:
        depth_m, scaled_depth_m: (N, 64, 64) float32 metres (0 = no return).
        utility: (N, 64, 64) float32 resized utility map in [0, 1].
        depth_max_m: the sensor range; depth channels are divided by it.
    Returns:
        (N, C, 64, 64) float32.
    """
    shape = (INPUT_SIZE, INPUT_SIZE)
    for name, a in (("depth_m", depth_m), ("scaled_depth_m", scaled_depth_m),
                    ("utility", utility)):
        assert a.ndim == 3 and a.shape[1:] == shape, (name, a.shape)
    parts = []
    for c in _recipe(model):
        if c == "depth":
            parts.append(depth_m[:, None] / np.float32(depth_max_m))
        elif c == "scaled_depth":
            parts.append(scaled_depth_m[:, None] / np.float32(depth_max_m))
        elif c == "utility":
            parts.append(utility[:, None])
        else:  # utility4
            parts.append(np.where(triangle_masks(*shape)[None], utility[:, None], 0))
    return np.concatenate(parts, axis=1).astype(np.float32, copy=False)
