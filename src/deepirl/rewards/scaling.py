"""Feature standardisation inside a reward model, and the leaves an optimiser may train.

:class:`FeatureScaler` (``(t(f) − mean) / std`` with fixed statistics, after an optional ``log1p``),
:class:`StandardisedReward` (a network on scaled features; the scaler travels with the model, so
transfer uses the training world's statistics), the :data:`RewardModel` union and
:func:`trainable_filter`.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from ..errors import InputError
from ..mdp import float_dtype, is_concrete
from .layers import prepare_features
from .networks import ConvReward, LinearReward, MLPReward

# Standard deviations at or below this are replaced by 1 in FeatureScaler.fit. It sits above the
# float32 rounding noise in the std of a constant feature of order one (~1e-7), so such a feature is
# centred, not blown up into noise.
DEFAULT_MIN_STD = 1e-6


#: Element-wise transforms a :class:`FeatureScaler` may apply before standardising.
#: ``log1p`` — ``log(1 + f)``, for non-negative distances: it spreads the short distances a reward
#: usually depends on (measured on continuous Objectworld, docs/results/deepirl-measurements.md).
FEATURE_TRANSFORMS = ("identity", "log1p")


def _transform(features: jax.Array, transform: str) -> jax.Array:
    return jnp.log1p(features) if transform == "log1p" else features


class FeatureScaler(eqx.Module):
    """``(t(f) - mean) / std`` per feature, ``t`` an element-wise transform; the statistics are fixed, never trained.

    ``mean`` and ``std`` are array leaves (so the scaler moves with the model through ``jit``, ``vmap``
    and serialisation), but ``__call__`` wraps them in ``jax.lax.stop_gradient``: an optimiser given
    ``eqx.partition(model, eqx.is_inexact_array)`` sees zero gradients for them, so gradient-only
    updates (SGD, AdaGrad, Adam) leave them unchanged. Decoupled weight decay (``optax.adamw``,
    ``optax.add_decayed_weights``) would still shrink them — use :func:`trainable_filter` there.
    ``transform`` (one of :data:`FEATURE_TRANSFORMS`, default ``identity``) is applied first; the
    statistics are those of the transformed features.
    """

    mean: jax.Array  # [D]
    std: jax.Array  # [D], positive
    transform: str = eqx.field(static=True)

    def __init__(self, mean: Any, std: Any, transform: str = "identity"):
        mean = jnp.asarray(mean, float_dtype())
        std = jnp.asarray(std, float_dtype())
        if mean.ndim != 1 or mean.shape != std.shape:
            raise InputError(f"mean and std must both be [D], got shapes {mean.shape} and {std.shape}")
        if is_concrete(std) and not bool(jnp.all(std > 0)):
            raise InputError(f"std must be positive, got {std}")
        if transform not in FEATURE_TRANSFORMS:
            raise InputError(f"unknown feature transform {transform!r}; transforms: {', '.join(FEATURE_TRANSFORMS)}")
        self.mean, self.std, self.transform = mean, std, transform

    @classmethod
    def fit(cls, features: Any, *, min_std: float = DEFAULT_MIN_STD, transform: str = "identity") -> FeatureScaler:
        """Mean and std of each (transformed) feature over all states (and over maps, when several are stacked).

        ``features`` is ``[..., D]``: ``[S, D]``, ``[H, W, D]`` or a batch ``[B, H, W, D]``. A std at or
        below ``min_std`` — a feature (nearly) constant over the fitting states — is replaced by 1, so
        that feature is only centred instead of divided by zero (as scikit-learn's StandardScaler does).
        ``transform="log1p"`` needs features > -1 (distances are >= 0); others raise ``ValueError``.
        """
        features = jnp.asarray(features, float_dtype())
        if features.ndim < 2:
            raise InputError(f"FeatureScaler.fit expects features [..., D] over states, got shape {features.shape}")
        if transform == "log1p" and is_concrete(features) and not bool(jnp.all(features > -1)):
            index = tuple(int(i) for i in jnp.argwhere(features <= -1)[0])
            raise InputError(f"transform 'log1p' needs features > -1, got {float(features[index])} at index {index}")
        per_state = _transform(features, transform).reshape(-1, features.shape[-1])
        std = per_state.std(axis=0)
        return cls(per_state.mean(axis=0), jnp.where(std > min_std, std, 1.0), transform)

    @property
    def in_features(self) -> int:
        return self.mean.shape[0]

    def __call__(self, features: jax.Array) -> jax.Array:
        """Transform and standardise ``[..., D]`` features; the leading axes are kept."""
        features = jnp.asarray(features)
        if features.ndim < 1 or features.shape[-1] != self.in_features:
            raise InputError(
                f"FeatureScaler expects feature depth D = {self.in_features}, got features of shape {features.shape}"
            )
        mean = jax.lax.stop_gradient(self.mean)
        std = jax.lax.stop_gradient(self.std)
        return (_transform(features, self.transform) - mean) / std

    def spec(self) -> dict[str, Any]:
        """What :meth:`from_spec` needs besides the depth: the transform (the statistics are weights)."""
        return {"transform": self.transform}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any, in_features: int) -> FeatureScaler:
        """A scaler of depth ``in_features``; models saved before feature transforms existed had none."""
        return cls(jnp.zeros(in_features, dtype), jnp.ones(in_features, dtype), spec.get("transform", "identity"))


class StandardisedReward(eqx.Module):
    """A reward model applied to standardised features: ``model(scaler(features))``.

    Build it as ``StandardisedReward(FeatureScaler.fit(training_features), model)``; the scaler is
    part of the model, so transfer to new worlds uses the training statistics.
    """

    scaler: FeatureScaler
    model: LinearReward | MLPReward | ConvReward

    def __init__(self, scaler: FeatureScaler, model: LinearReward | MLPReward | ConvReward):
        if scaler.in_features != model.in_features:
            raise InputError(
                f"scaler has depth D = {scaler.in_features} but the model expects D = {model.in_features}"
            )
        self.scaler, self.model = scaler, model

    @property
    def in_features(self) -> int:
        return self.model.in_features

    def __call__(self, features: jax.Array) -> jax.Array:
        if isinstance(self.model, ConvReward) and self.model.border == "outside":
            # Pad the raw map, then standardise: the outside is an empty cell, not the mean cell.
            raw = prepare_features(features, self.in_features, (3,), "ConvReward", self.model.weights[0].dtype)
            return self.model.on_padded(self.scaler(self.model.pad_outside(raw)))
        return self.model(self.scaler(features))

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this model's structure from (:mod:`deepirl.saved`)."""
        return {"class": "StandardisedReward", "in_features": self.in_features, **self.scaler.spec(), "model": self.model.spec()}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any, inner: RewardModel) -> StandardisedReward:
        """A model of the described structure around ``inner``, the model rebuilt from ``spec["model"]``
        (:func:`deepirl.saved.model_from_spec`)."""
        scaler = FeatureScaler.from_spec(spec, dtype, int(spec["in_features"]))
        return cls(scaler, inner)

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The inner model's weights; the scaler's statistics are not parameters."""
        return self.model.weight_arrays()


RewardModel = LinearReward | MLPReward | ConvReward | StandardisedReward


# --- training helpers ----------------------------------------------------------------------------


def trainable_filter(model: RewardModel) -> Any:
    """A filter spec that is True on the inexact arrays an optimiser may update, False elsewhere.

    Like ``eqx.is_inexact_array`` but False on :class:`FeatureScaler` statistics, for
    ``eqx.partition(model, trainable_filter(model))`` or ``optax.masked`` — needed where an update
    changes parameters with zero gradient (decoupled weight decay).
    """
    is_scaler = lambda node: isinstance(node, FeatureScaler)  # noqa: E731

    def spec(node: Any) -> Any:
        if is_scaler(node):
            return jax.tree.map(lambda _: False, node)
        return eqx.is_inexact_array(node)

    return jax.tree.map(spec, model, is_leaf=is_scaler)
