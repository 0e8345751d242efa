"""Tables of names the whole package shares (a leaf module: imports nothing of ours).

The four move directions, the models and their input channel recipes (docs/method.md
section 9; how a recipe becomes arrays is ``nbv.learn.inputs.build_inputs``), and the
exploration strategies that need no trained model.
"""

from __future__ import annotations

DIRECTIONS: tuple[str, ...] = ("up", "down", "left", "right")
"""Move directions on the sphere, in label order (label i = DIRECTIONS[i])."""

MODEL_INPUTS: dict[str, tuple[str, ...]] = {
    "CNNDepth": ("depth",),
    "CNNUtility": ("utility",),
    "CNN2D": ("depth", "utility"),
    "CNN2DScaled": ("scaled_depth", "utility"),
    "CNN4D": ("utility4",),
    "CNN5D": ("depth", "utility4"),
    "MLP2D": ("depth", "utility"),
    "MLP4D": ("utility4",),
    "MLP5D": ("depth", "utility4"),
    "MLP2DScaled": ("scaled_depth", "utility"),
    "CNN5DVisits": ("depth", "utility4", "visits"),
}
"""Channel recipes: the per-sample arrays each model reads, in order; ``utility4``
is the utility input cut into its four partitions (up, down, left, right); ``visits``
is one channel holding, in each direction's partition, whether the view that move
leads to was visited (``nbv.learn.inputs.visit_bits``; docs/method.md section 9)."""

VARIANT_MODELS: tuple[str, ...] = ("CNN5DVisits",)
"""Models of ours, not of the paper's ablation: CNN5D with the visited views as a sixth
channel. Opt-in: name one in ``train.models`` / ``onpolicy.model`` / ``explore.strategies``."""

MODELS: tuple[str, ...] = tuple(MODEL_INPUTS)
PAPER_MODELS: tuple[str, ...] = tuple(m for m in MODELS if m not in VARIANT_MODELS)
CNN_MODELS: tuple[str, ...] = tuple(m for m in MODELS if m.startswith("CNN"))
MLP_MODELS: tuple[str, ...] = tuple(m for m in MODELS if m.startswith("MLP"))

HANDCRAFTED_STRATEGIES: tuple[str, ...] = (
    "Random", "BaseGain", "BaseGainRec", "Count", "OracleDepth", "OracleDepth2",
    "OracleDepth3", "CombGain")
"""Strategies that need no trained model of their own (CombGain reads CNNDepth's)."""

ROUND_SEP = "@"
"""``<model>@<round>``: the model an on-policy round trained (``models_onpolicy/<round>/
<model>``), as an exploration strategy; a bare model name is the paper recipe's."""


def split_round(name: str) -> tuple[str, str | None]:
    """(model or strategy, on-policy round or None) of a strategy name."""
    model, sep, round_name = name.partition(ROUND_SEP)
    return (model, round_name) if sep else (name, None)


def is_learned(name: str) -> bool:
    """Whether strategy ``name`` is a trained model (``CNN5D``, ``CNN5D@r1``, ...)."""
    return split_round(name)[0] in MODEL_INPUTS
