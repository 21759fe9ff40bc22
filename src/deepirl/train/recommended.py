"""The settings measured best for each benchmark feature kind: :func:`recommended_configs`.

Each constant is a measured choice with where it was measured (docs/results/deepirl-measurements.md has the tables).
Tables by N list ``(smallest N it applies from, value)``, largest first; the features' depth D,
where known, adjusts the warp, the warmups and the discrete prior's floor.
"""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from .configs import ModelConfig, OptimiserConfig, TrainConfig

__all__ = [
    "recommended_configs",
    "continuous_input_warp",
    "continuous_input_penalty_warmup",
    "discrete_input_penalty",
]


#: Settings chosen by held-out log-likelihood of the demonstrations (issue 17; docs/results/
#: deepirl-measurements.md, "Measured: selection, input relevance, border and symmetry"): the
#: input-relevance strength ρ of continuous Objectworld features, by the smallest N it applies from.
CONTINUOUS_INPUT_PENALTY = ((128, 0.03), (64, 0.03), (1, 0.1))
#: AdaGrad's learning rate on continuous Objectworld features, chosen the same way, by the smallest N
#: it applies from: 0.3 over 0.1 at N = 8–128 and with 12 colours at N = 32 (1 and 3 lost at N = 64);
#: with the input warp, 0.6 over 0.3 at N = 64 (and level at N = 128), 0.3 over 0.6 at N = 16 and 32.
CONTINUOUS_LEARNING_RATE = ((64, 0.6), (1, 0.3))
#: Learned soft steps per continuous Objectworld feature (ModelConfig.input_warp), chosen the same
#: way: 8 over none at N = 16–128 (and over 4 and 16 at N = 32); none at N = 8 and 4, where the
#: demonstrations prefer the plain network.
CONTINUOUS_INPUT_WARP = ((16, 8), (1, 0))
#: :data:`CONTINUOUS_INPUT_WARP` was chosen on Objectworld's 4 distance features (2 colours). With
#: more features 8 steps each overfit, and one step per feature beat 8 and none (held-out
#: likelihood at N = 32 with 4 to 12 colours, 8 to 24 features): from this many features on a
#: warp is one step per feature.
CONTINUOUS_ONE_STEP_FROM_FEATURES = 8
#: With many continuous features, both warmups of the input penalty side by side
#: (OptimiserConfig.input_penalty_warmup), the higher objective kept: from this many features on.
#: Chosen per colour count at N = 32 by the objective reached and the held-out likelihood (a pair
#: of fits from one initialisation; docs/results/deepirl-measurements.md, fifth pass): taken at every measured depth
#: from here on; at 12 features the held-out likelihood lost.
CONTINUOUS_WARMUPS_FROM_FEATURES = 16
CONTINUOUS_WARMUPS = (0, 300)
#: The input-relevance strength ρ on discrete Objectworld features (raw indicators), chosen the same
#: way, by the smallest N it applies from: 0.03 over none and 0.1 at N = 32 and 64 (at N = 128 as
#: before), 0.1 over 0.03 and none at N = 16 (and taken below from there).
DISCRETE_INPUT_PENALTY = ((32, 0.03), (1, 0.1))
#: With many indicators a stronger ρ: from this many discrete features on, ρ is at least
#: :data:`DISCRETE_MANY_FEATURES_PENALTY` (held-out likelihood at N = 32: 0.1 over 0.03 with 8, 10
#: and 12 colours, 496–744 features; 0.03 kept with 4 and 6 colours, 248 and 372).
DISCRETE_MANY_FEATURES = 496
DISCRETE_MANY_FEATURES_PENALTY = 0.1
#: AdaGrad's learning rate on discrete Objectworld features (raw indicators), chosen the same way:
#: 0.03 over 0.02 and 0.01 at N = 128, 0.02 over 0.01 and 0.03 at N = 64; 0.01 kept at N = 32
#: (it beat 0.02 and 0.03) and below (not measured again).
DISCRETE_LEARNING_RATE = ((128, 0.03), (64, 0.02), (1, 0.01))
#: The network for raw per-cell inputs: the paper's five layers (widths ours), 3×3 in the first two,
#: the outside read as empty cells, kernels tied to the grid's symmetries.
RAW_MODEL = dict(kind="conv", hidden=(32, 32, 32, 32), border="outside", symmetric=True)


def _by_demonstrations(table: tuple[tuple[int, Any], ...], num_demonstrations: int) -> Any:
    return next(value for smallest, value in table if num_demonstrations >= smallest)


def continuous_input_warp(num_demonstrations: int, num_features: int | None = None) -> int:
    """Learned steps per continuous Objectworld feature: :data:`CONTINUOUS_INPUT_WARP` by N, at most one
    from :data:`CONTINUOUS_ONE_STEP_FROM_FEATURES` features on (``None``: the benchmark's 4)."""
    steps = _by_demonstrations(CONTINUOUS_INPUT_WARP, num_demonstrations)
    if num_features is not None and num_features >= CONTINUOUS_ONE_STEP_FROM_FEATURES:
        return min(steps, 1)
    return steps


def continuous_input_penalty_warmup(num_features: int | None = None) -> int | tuple[int, ...]:
    """The input penalty's warmup(s) on continuous Objectworld features: :data:`CONTINUOUS_WARMUPS`
    side by side from :data:`CONTINUOUS_WARMUPS_FROM_FEATURES` features on, else none (``None``: the
    benchmark's 4)."""
    if num_features is not None and num_features >= CONTINUOUS_WARMUPS_FROM_FEATURES:
        return CONTINUOUS_WARMUPS
    return 0


def discrete_input_penalty(num_demonstrations: int, num_features: int | None = None) -> float:
    """ρ on discrete Objectworld features: :data:`DISCRETE_INPUT_PENALTY` by N, at least
    :data:`DISCRETE_MANY_FEATURES_PENALTY` from :data:`DISCRETE_MANY_FEATURES` features on (``None``:
    the benchmark's 124)."""
    penalty = _by_demonstrations(DISCRETE_INPUT_PENALTY, num_demonstrations)
    if num_features is not None and num_features >= DISCRETE_MANY_FEATURES:
        return max(penalty, DISCRETE_MANY_FEATURES_PENALTY)
    return penalty


def recommended_configs(
    feature_kind: str, num_demonstrations: int, num_features: int | None = None,
) -> tuple[ModelConfig, OptimiserConfig, TrainConfig]:
    """The measured best settings for a benchmark feature kind (docs/results/deepirl-measurements.md has the tables);
    ``num_features``, the features' depth D where known, sets the warp and the input penalty's
    warmups of continuous features and the input penalty's floor of discrete ones (``None``: the benchmark's default depth).

    Weight decay, iterations and learning rates were measured by EVD on the protocol's worlds
    (issues 4 and 10); the settings added in issue 17 — the input-relevance strength and the raw
    network's border, symmetry and depth — were chosen by the mean k-fold held-out log-likelihood
    of the protocol's demonstrations (:mod:`deepirl.selection`), EVD only reported.

    * Binary threshold indicators (Objectworld ``discrete``): raw (not standardised) features,
      AdaGrad lr 0.01, 0.02 at N = 64 to 127, from N = 128 on 0.03 (:data:`DISCRETE_LEARNING_RATE`, chosen by held-out
      likelihood; at >= 0.1 the reward spikes, then collapses to a constant) for 2000 iterations; weight decay 1e-3 from N = 128 on (measured 0.55 / 1.09 EVD at N = 128), 1e-2 below;
      the input-relevance prior ρ = 0.1 below N = 32 and 0.03 from there, at least 0.1 from 496
      features on (:func:`discrete_input_penalty`).
    * Distances (Objectworld ``continuous``): ``log1p`` then standardised, from N = 16 on with 8
      learned soft steps per feature, one from 8 features on (:func:`continuous_input_warp`), AdaGrad lr 0.3, from N = 64 on
      0.6 (:data:`CONTINUOUS_LEARNING_RATE`, both chosen by held-out likelihood), 3000 iterations; weight decay 3e-3 below N = 128 and 1e-3 from there; input-relevance prior
      ρ = 0.1 below N = 64, 0.03 from there (:data:`CONTINUOUS_INPUT_PENALTY`; measured at N = 32,
      64 and 128, and taken for N < 32 from N = 32); from 16 features on, the prior without and
      with a warmup of 300 iterations side by side, the higher objective kept
      (:func:`continuous_input_penalty_warmup`).
    * Raw per-cell inputs (``raw``): :data:`RAW_MODEL`, a symmetric convolutional network with the
      outside read as empty cells, standardised, AdaGrad lr 0.1, weight decay 1e-2, 1000 iterations.
    * Everything else (Binaryworld ``neighbourhood``): the class defaults — standardised features,
      AdaGrad lr 0.1, weight decay 1e-2, 1000 iterations (Binaryworld N = 128: 0.92 / 1.22 EVD).
    """
    if int(num_demonstrations) < 1:
        raise InputError(f"num_demonstrations must be positive, got {num_demonstrations}")
    if num_features is not None and int(num_features) < 1:
        raise InputError(f"num_features must be positive, got {num_features}")
    if feature_kind == "discrete":
        decay = 1e-3 if num_demonstrations >= 128 else 1e-2
        penalty = discrete_input_penalty(num_demonstrations, num_features)
        return (
            ModelConfig(standardise=False),
            OptimiserConfig(
                learning_rate=_by_demonstrations(DISCRETE_LEARNING_RATE, num_demonstrations),
                weight_decay=decay,
                input_penalty=penalty,
            ),
            TrainConfig(iterations=2000),
        )
    if feature_kind == "continuous":
        decay = 1e-3 if num_demonstrations >= 128 else 3e-3
        penalty = _by_demonstrations(CONTINUOUS_INPUT_PENALTY, num_demonstrations)
        return (
            ModelConfig(feature_transform="log1p", input_warp=continuous_input_warp(num_demonstrations, num_features)),
            OptimiserConfig(
                learning_rate=_by_demonstrations(CONTINUOUS_LEARNING_RATE, num_demonstrations),
                weight_decay=decay,
                input_penalty=penalty,
                input_penalty_warmup=continuous_input_penalty_warmup(num_features),
            ),
            TrainConfig(iterations=3000),
        )
    if feature_kind == "raw":
        return ModelConfig(**RAW_MODEL), OptimiserConfig(), TrainConfig()
    return ModelConfig(), OptimiserConfig(), TrainConfig()
