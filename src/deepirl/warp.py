"""Learned soft steps on each input feature, in front of a reward network: :class:`InputWarp`.

A reward that changes abruptly with a feature — Objectworld's is −10 at distance 2.83 from an
outer-colour-1 object and 0 at distance 3 — is hard for a ReLU network on the raw (standardised)
feature: the slope it needs costs weight norm, which the weight-decay prior charges for, so the
fitted step is soft and spread over its neighbours. GPIRL meets the same problem with a sigmoid
warp of each feature whose centre and width it learns (SPEC §7.2). :class:`InputWarp` is that warp
for a network: each feature ``z_j`` is joined by ``K`` soft steps
``σ((z_j − c_jk) / (w_min + exp(ℓ_jk)))`` whose centres ``c`` and log-widths ``ℓ`` are trained with
the network and are not decayed, so a step can sharpen where the demonstrations call for it at no
cost to the prior. The inner model reads ``D·(K + 1)`` inputs, feature-major: ``z_j`` then its ``K``
steps, for ``j = 1 … D``. The input-relevance prior (:func:`deepirl.penalties.input_relevance_penalty`)
takes each of them as a group of its own, so the steps the demonstrations do not need are pruned one
by one (grouping a feature with its steps was measured worse, docs/results/deepirl-measurements.md,
"Measured: the input warp, ...").

The warp works on standardised features (its centres start at standard-normal quantiles), so it
sits inside a :class:`~deepirl.rewards.StandardisedReward`; ``ModelConfig(input_warp=K)`` builds it.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.special import ndtri

from .errors import InputError
from .mdp import float_dtype
from .rewards import prepare_features

__all__ = ["InputWarp", "INITIAL_STEP_WIDTH", "MIN_STEP_WIDTH"]

#: Each step's width at initialisation, in standard deviations of its feature: soft enough that
#: every step passes gradient to its centre from the start.
INITIAL_STEP_WIDTH = 0.3
#: The smallest width a step can reach: ``exp(ℓ)`` may underflow as a step sharpens, and a zero width
#: would make ``(z − c) / w`` undefined at ``z = c``. 1e-3 standard deviations is a hard step on any
#: feature that varies at all.
MIN_STEP_WIDTH = 1e-3


def initial_centres(depth: int, steps: int, dtype: Any) -> jax.Array:
    """``[D, K]``: the ``K`` standard-normal quantiles ``Φ⁻¹((k + ½) / K)``, the same for every feature."""
    quantiles = ndtri((jnp.arange(steps, dtype=dtype) + 0.5) / steps)
    return jnp.tile(quantiles[None, :], (depth, 1))


class InputWarp(eqx.Module):
    """``model([z_j, σ((z_j − c_jk) / w_jk) for k ≤ K] for j ≤ D)``: learned soft steps per feature.

    ``centres`` and ``log_widths`` are ``[D, K]`` trainable arrays; :meth:`weight_arrays` names only
    the inner model's, so weight decay leaves the steps free. ``model`` must read
    ``D·(K + 1)`` inputs (``in_features · (steps + 1)``).
    """

    centres: jax.Array  # [D, K], in the units of the (standardised) features
    log_widths: jax.Array  # [D, K]; width = MIN_STEP_WIDTH + exp(log_width)
    model: Any  # the network on the warped features (MLPReward or LinearReward)

    def __init__(self, in_features: int, steps: int, model: Any, *, dtype: Any = None):
        if int(in_features) < 1 or int(steps) < 1:
            raise InputError(f"InputWarp needs in_features >= 1 and steps >= 1, got {in_features} and {steps}")
        wanted = int(in_features) * (int(steps) + 1)
        if model.in_features != wanted:
            raise InputError(
                f"InputWarp with {in_features} features and {steps} steps each feeds {wanted} inputs, "
                f"but the inner {type(model).__name__} expects {model.in_features}"
            )
        dtype = float_dtype() if dtype is None else dtype
        self.centres = initial_centres(int(in_features), int(steps), dtype)
        self.log_widths = jnp.full((int(in_features), int(steps)), jnp.log(INITIAL_STEP_WIDTH), dtype)
        self.model = model

    @property
    def in_features(self) -> int:
        return self.centres.shape[0]

    @property
    def steps(self) -> int:
        return self.centres.shape[1]

    def warped(self, features: jax.Array) -> jax.Array:
        """``[S, D] → [S, D·(K + 1)]`` or ``[H, W, D] → [H, W, D·(K + 1)]``, feature-major: ``z_j`` then its ``K`` steps."""
        features = prepare_features(features, self.in_features, (2, 3), "InputWarp", self.centres.dtype)
        z = features[..., :, None]  # [..., D, 1]
        width = MIN_STEP_WIDTH + jnp.exp(self.log_widths)
        steps = jax.nn.sigmoid((z - self.centres) / width)  # [..., D, K]
        return jnp.concatenate([z, steps], axis=-1).reshape(features.shape[:-1] + (-1,))

    def __call__(self, features: jax.Array) -> jax.Array:
        return self.model(self.warped(features))

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The inner model's weights: the steps' centres and widths are not decayed."""
        return tuple(self.model.weight_arrays())

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this model's structure from (:mod:`deepirl.saved`)."""
        return {"class": "InputWarp", "in_features": self.in_features, "steps": self.steps, "model": self.model.spec()}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any, inner: Any) -> InputWarp:
        """A model of the described structure around ``inner``, the model rebuilt from ``spec["model"]``
        (:func:`deepirl.saved.model_from_spec`)."""
        return cls(int(spec["in_features"]), int(spec["steps"]), inner, dtype=dtype)
