"""Reward models: features in, state rewards out (SPEC §9; the paper's FCNN and its §4.3 network).

Every model is an Equinox module written for one instance: a feature map ``[H, W, D]`` gives a reward
map ``[H, W]`` and per-state features ``[S, D]`` give rewards ``[S]`` (docs/conventions.md); batches
of maps are the caller's ``jax.vmap``. Parameters come from an explicit ``key`` and have the default
floating dtype (float32, or float64 under ``jax_enable_x64``) unless ``dtype`` is given; features are
cast to the model's dtype.

* :class:`LinearReward` — ``r = θᵀf`` without a bias: linear MaxEnt IRL is the deep trainer with it.
* :class:`MLPReward` — the benchmark network: two ReLU hidden layers with filters of width one, i.e. an
  MLP applied to each state's features, computed as plain matmuls over the last axis.
* :class:`ConvReward` — the spatial network for raw inputs: 3×3 convolutions in the first two of five
  layers, 1×1 after, same padding.
* :class:`FeatureScaler`, :class:`StandardisedReward` — feature standardisation (after an optional
  ``log1p`` transform) inside the model.
* :func:`trainable_filter` — the leaves an optimiser may update (not the scaler's statistics). The
  the penalties on these models' weights (the training prior) live in :mod:`deepirl.penalties`.

Modules: :mod:`~deepirl.rewards.layers` (checks, initialisation, the layer stack),
:mod:`~deepirl.rewards.networks` (the three networks), :mod:`~deepirl.rewards.scaling`
(standardisation and :func:`trainable_filter`); every name is importable from here.

Initialisation: layers followed by a ReLU use He-normal weights (normal, variance ``2 / fan_in``), the
output layer and :class:`LinearReward` LeCun-normal (variance ``1 / fan_in``), so activations keep their
scale through the stack; ``fan_in`` of a ``k×k`` convolution is ``k·k·D_in``.
Biases start at zero. Widths and initialisation are not given by the paper (SPEC §9, non-paper defaults).
"""

from .layers import CPU_STATE_BLOCK, matmul_last_axis, prepare_features, symmetric_kernel
from .networks import CONV_BORDERS, ConvReward, LinearReward, MLPReward
from .scaling import (
    DEFAULT_MIN_STD,
    FEATURE_TRANSFORMS,
    FeatureScaler,
    RewardModel,
    StandardisedReward,
    trainable_filter,
)

__all__ = [
    "prepare_features",
    "matmul_last_axis",
    "LinearReward",
    "MLPReward",
    "ConvReward",
    "CONV_BORDERS",
    "symmetric_kernel",
    "FeatureScaler",
    "FEATURE_TRANSFORMS",
    "StandardisedReward",
    "RewardModel",
    "trainable_filter",
]
