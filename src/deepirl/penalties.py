"""The penalties on a reward model's weights, from which the trainer builds the prior ``L_θ`` of Algorithm 1.

The trainer ascends ``L_D + L_θ`` with ``L_θ = −λ ½ Σ w² − ρ Σ_j ‖W₁[j]‖`` (train/step.py); the terms
are taken over weight matrices and kernels only — biases and :class:`~deepirl.rewards.FeatureScaler`
statistics are left out.

* :func:`weight_decay_penalty` — the weight-decay prior ``½ Σ w²``, optionally with per-layer decay
  multipliers (one per weight array, :func:`weight_layer_count` of them, first layer to output).
* :func:`input_relevance_penalty` — a group lasso on the first layer's input rows (an ARD analogue),
  smoothed by :data:`INPUT_PENALTY_SMOOTHING` so that it is differentiable at a pruned row.

Which leaves count as parameters is :func:`deepirl.rewards.trainable_filter`'s answer.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from .errors import InputError
from .rewards import RewardModel, trainable_filter

__all__ = ["weight_decay_penalty", "weight_layer_count", "input_relevance_penalty", "INPUT_PENALTY_SMOOTHING"]


def weight_decay_penalty(model: RewardModel, layer_scales: Any = None) -> jax.Array:
    """``½ Σ_l s_l Σ w²`` over weight matrices and kernels — the paper's ``L_θ`` prior up to its coefficient.

    Biases and scaler statistics are left out: a bias only shifts the reward, and the statistics are
    not parameters. A trainer maximising ``L_D − λ·penalty`` applies weight decay ``λ``. A custom
    model names its weights with a ``weight_arrays()`` method; without one, every trainable array of
    two or more dimensions counts as a weight (matrices and kernels; vectors are taken for biases).
    ``layer_scales`` — one number per weight array, first layer to output (:func:`weight_layer_count`
    of them; an array, so it may be traced) — scales each layer's share: per-layer decay. ``None``
    scales every layer by 1.
    """
    weights = _weights_of(model)
    if layer_scales is None:
        return 0.5 * sum(jnp.sum(jnp.square(w)) for w in weights)
    scales = jnp.asarray(layer_scales)
    if scales.shape != (len(weights),):
        raise InputError(
            f"layer_scales has shape {scales.shape}, but {type(model).__name__} has {len(weights)} weight arrays "
            "(one scale each, first layer to output)"
        )
    return 0.5 * sum(scales[i] * jnp.sum(jnp.square(w)) for i, w in enumerate(weights))


def weight_layer_count(model: RewardModel) -> int:
    """How many weight arrays :func:`weight_decay_penalty` decays: one per layer (2 hidden layers → 3)."""
    return len(_weights_of(model))


INPUT_PENALTY_SMOOTHING = 1e-6
"""ε of :func:`input_relevance_penalty`'s ``√(‖w_j‖² + ε²) − ε``: differentiable at a pruned row."""


def input_relevance_penalty(model: RewardModel, smoothing: float = INPUT_PENALTY_SMOOTHING) -> jax.Array:
    """``Σ_j ‖W₁[j]‖`` — a group lasso over the input features of the model's first layer.

    ``W₁[j]`` is every weight that reads input feature (channel) ``j``: row ``j`` of the first
    matrix ``[D, H₁]``, the slice ``[:, :, j, :]`` of a first ``k×k`` kernel, or the single weight
    ``θ_j`` of :class:`LinearReward`; behind a :class:`deepirl.warp.InputWarp` each warped input (a
    feature, or one of its steps) is a group of its own, so steps the data do not need are pruned one
    by one. Unlike ``½ Σ w²``, whose pull on a weight vanishes as it
    shrinks, the norm pulls a whole row with constant force, so features the demonstrations do not
    support are switched off together — what automatic relevance determination does for GPIRL's
    kernel. Each norm is smoothed as ``√(‖w‖² + ε²) − ε`` so that the gradient exists at zero
    (it is ``w / √(‖w‖² + ε²)``, of length below one). With standardised inputs every row reads a
    feature of unit scale, so one strength fits all features.
    """
    weights = _weights_of(model)
    if not weights:
        return jnp.zeros(())
    first = weights[0]
    axis = 0 if first.ndim == 1 else first.ndim - 2  # the input axis: [D], [D, out] or [k, k, D, out]
    others = tuple(i for i in range(first.ndim) if i != axis)
    squares = jnp.sum(jnp.square(first), axis=others) if others else jnp.square(first)
    eps = jnp.asarray(smoothing, first.dtype)
    return jnp.sum(jnp.sqrt(squares + eps * eps) - eps)


def _weights_of(model: RewardModel) -> tuple[jax.Array, ...]:
    if hasattr(model, "weight_arrays"):
        return tuple(model.weight_arrays())
    params, _ = eqx.partition(model, trainable_filter(model))
    return tuple(leaf for leaf in jax.tree.leaves(params) if jnp.ndim(leaf) >= 2)
