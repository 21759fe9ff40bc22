"""What a DeepIRL fit is told: the model, the optimiser and the training run, and the measured defaults.

:class:`ModelConfig` (which reward network), :class:`OptimiserConfig` (the optimiser and the
weight-decay prior) and :class:`TrainConfig` (how long and how carefully); the settings measured
best for each benchmark feature kind are :mod:`deepirl.paper.recommended`'s. Their class names, fields, defaults and reprs are part of the sweep's settings
fingerprint (:func:`deepirl.paper.reproduce.cells.cell_fingerprint`) and of a checkpoint's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..errors import InputError
from ..mce import MCE_STARTS
from ..planning import DEFAULT_MAX_ITER, VALUE_TOL, VISITATION_TOL
from ..penalties import weight_layer_count
from ..rewards import (
    CONV_BORDERS,
    FEATURE_TRANSFORMS,
    ConvReward,
    FeatureScaler,
    LinearReward,
    MLPReward,
    RewardModel,
    StandardisedReward,
)
from ..validation import check_bool, check_int, check_real
from ..warp import InputWarp


__all__ = ["ModelConfig", "OptimiserConfig", "TrainConfig", "build_optimiser"]


#: The network kinds an input warp can go in front of (per-state networks on standardised features).
WARP_KINDS = ("mlp", "linear")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Which reward network to train.

    * ``kind``: ``"mlp"`` (the paper's width-one FCNN, SPEC §9), ``"linear"`` (θᵀf, no bias: linear
      MaxEnt as a network) or ``"conv"`` (the paper's §4.3 spatial network; needs ``[H, W, D]``).
    * ``hidden``: hidden widths — two layers (the paper); 64 each, the width the calibration
      prototype of issue 4 used (non-paper default, see docs/deepirl.md).
    * ``standardise``: standardise features with the training world's mean and std, stored in the
      model (issue 4's calibration: raw continuous distances gave 1.2–1.6× higher EVD).
    * ``feature_transform``: ``"identity"`` or ``"log1p"`` — ``log(1 + f)`` before standardising
      (needs ``standardise``), for distances: measured on continuous Objectworld it lowers the EVD
      (docs/results/deepirl-measurements.md, "Continuous Objectworld").
    * ``spatial_layers`` (conv only): how many of the layers are 3×3 convolutions, from the first
      (2, the paper's; the rest are 1×1).
    * ``border`` (conv only): what the network reads beyond the map — ``"zeros"`` (every layer
      zero-padded, after standardising) or ``"outside"`` (the raw map padded with empty cells before
      standardising; :class:`deepirl.rewards.ConvReward`).
    * ``symmetric`` (conv only): average the network over the map's 8 rotations and reflections, so
      the reward is invariant to them (:class:`deepirl.rewards.ConvReward`).
    * ``input_warp`` (mlp and linear, standardised): ``K`` learned soft steps per input feature
      before the network (:class:`deepirl.warp.InputWarp`, GPIRL's warp for a network); 0 (off).
      For rewards that jump with a feature, such as Objectworld's distances.
    """

    kind: str = "mlp"
    hidden: tuple[int, ...] = (64, 64)
    standardise: bool = True
    feature_transform: str = "identity"
    spatial_layers: int = 2
    border: str = "zeros"
    symmetric: bool = False
    input_warp: int = 0

    def __post_init__(self):
        if self.kind not in ("mlp", "linear", "conv"):
            raise InputError(f"unknown model kind {self.kind!r}; kinds: mlp, linear, conv")
        if self.feature_transform not in FEATURE_TRANSFORMS:
            raise InputError(
                f"unknown feature_transform {self.feature_transform!r}; transforms: {', '.join(FEATURE_TRANSFORMS)}"
            )
        if self.feature_transform != "identity" and not self.standardise:
            raise InputError(f"feature_transform {self.feature_transform!r} is part of standardisation: needs standardise=True")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "spatial_layers", check_int("spatial_layers", self.spatial_layers, 0))
        if self.border not in CONV_BORDERS:
            raise InputError(f"unknown border {self.border!r}; borders: {', '.join(CONV_BORDERS)}")
        object.__setattr__(self, "symmetric", check_bool("symmetric", self.symmetric))
        if self.kind != "conv" and (self.spatial_layers != 2 or self.border != "zeros" or self.symmetric):
            raise InputError(f"spatial_layers, border and symmetric apply to kind 'conv' only, not {self.kind!r}")
        object.__setattr__(self, "input_warp", check_int("input_warp", self.input_warp, 0))
        if self.input_warp and (self.kind not in WARP_KINDS or not self.standardise):
            raise InputError(
                f"input_warp applies to standardised features of kind 'mlp' or 'linear', not kind {self.kind!r}"
                + ("" if self.standardise else " with standardise=False")
            )
        if self.kind == "conv" and self.spatial_layers > len(self.hidden) + 1:
            raise InputError(f"spatial_layers {self.spatial_layers} exceeds the {len(self.hidden) + 1} layers of hidden {self.hidden}")

    def build(self, features: jax.Array, *, key: jax.Array) -> RewardModel:
        """A freshly initialised model for ``features`` (its depth, and its statistics if standardised)."""
        depth = features.shape[-1]
        inputs = depth * (self.input_warp + 1)  # a warp feeds each feature and its steps
        if self.kind == "mlp":
            model = MLPReward(inputs, self.hidden, key=key)
        elif self.kind == "linear":
            model = LinearReward(inputs, key=key)
        else:
            model = ConvReward(depth, self.hidden, spatial_layers=self.spatial_layers, border=self.border,
                               symmetric=self.symmetric, key=key)
        if self.input_warp:
            model = InputWarp(depth, self.input_warp, model)
        if self.standardise:
            model = StandardisedReward(FeatureScaler.fit(features, transform=self.feature_transform), model)
        return model


@dataclasses.dataclass(frozen=True)
class OptimiserConfig:
    """The optimiser and the weight-decay prior.

    * ``name``: an Optax optimiser factory taking ``learning_rate`` (``adagrad`` — the paper; also
      ``adam``, ``sgd``, ``rmsprop`` …).
    * ``learning_rate``: 0.1 (issue 4's calibration on continuous Objectworld and Binaryworld; raw
      discrete features wanted 0.01).
    * ``weight_decay``: λ of the prior ``L_θ = −λ ½ Σ w²`` over weights (not biases); 1e-2
      (calibration, N ≤ 64).
    * ``input_penalty``: ρ of the input-relevance prior ``−ρ Σ_j ‖W₁[j]‖``, a group lasso over the
      first layer's weights per input feature (:func:`deepirl.penalties.input_relevance_penalty`);
      0 (off). Added to ``L_θ``; for many features of which few matter (distractors).
    * ``input_penalty_warmup``: iterations over which ``input_penalty`` ramps linearly from 0 to ρ
      (iteration ``t`` of a run uses ``ρ·min(1, t / K)``); 0 (off: ρ from the first step). Early in
      a fit the full group lasso shrinks every first-layer weight at once, and most hidden units die
      before the data have shaped them; ramped, the units form first and the prior then prunes the
      inputs. The objective a run keeps its best parameters and stops early by is always the full
      ρ's. It ramps only the input penalty (0 leaves nothing to ramp). Several values, such as
      ``(0, 300)``, train each restart once per warmup, side by side from the same initialisation,
      and the highest objective wins as among restarts: the warmup changes the route of the
      optimiser, not the objective, so the objective reached is a fair judge of it.
    * ``layer_decay``: per-layer multipliers of ``weight_decay``, one per weight array from the
      first layer to the output (an MLP with two hidden layers has 3); ``()`` (the default) is 1
      for every layer. ``(1, 1, 0.1)`` decays the output layer ten times less, which lets the
      reward's amplitude grow without sharpening its shape. The count is checked against the model
      when a fit starts.
    """

    name: str = "adagrad"
    learning_rate: float = 0.1
    weight_decay: float = 1e-2
    input_penalty: float = 0.0
    layer_decay: tuple[float, ...] = ()
    input_penalty_warmup: int | tuple[int, ...] = 0

    def __post_init__(self):
        factory = getattr(optax, self.name, None)
        if not callable(factory):
            raise InputError(f"unknown optimiser {self.name!r}: not an optax optimiser")
        if not self.learning_rate > 0:
            raise InputError(f"learning_rate must be positive, got {self.learning_rate}")
        if not self.weight_decay >= 0:
            raise InputError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if not self.input_penalty >= 0:
            raise InputError(f"input_penalty must be >= 0, got {self.input_penalty}")
        if isinstance(self.layer_decay, (str, bytes)) or not hasattr(self.layer_decay, "__iter__"):
            raise InputError(f"layer_decay must be a sequence of numbers (one per layer), got {self.layer_decay!r}")
        scales = tuple(check_real(f"layer_decay[{i}]", value, 0.0, np.inf) for i, value in enumerate(self.layer_decay))
        object.__setattr__(self, "layer_decay", scales)
        object.__setattr__(self, "input_penalty_warmup", _checked_warmups(self.input_penalty_warmup))

    @property
    def warmups(self) -> tuple[int, ...]:
        """``input_penalty_warmup`` as a tuple: the warmups each restart is trained with, side by side."""
        warmup = self.input_penalty_warmup
        return warmup if isinstance(warmup, tuple) else (warmup,)

    def layer_scales(self, model: RewardModel) -> jax.Array | None:
        """``layer_decay`` as the ``[L]`` array :func:`deepirl.penalties.weight_decay_penalty` takes, checked
        against ``model``'s weight arrays; ``None`` when every layer is decayed alike."""
        if not self.layer_decay:
            return None
        count = weight_layer_count(model)
        if len(self.layer_decay) != count:
            raise InputError(
                f"layer_decay has {len(self.layer_decay)} values {self.layer_decay}, but the model "
                f"{type(model).__name__} has {count} weight arrays (one value each, first layer to output)"
            )
        return jnp.asarray(self.layer_decay)

    def build(self) -> optax.GradientTransformation:
        return build_optimiser(self.name, self.learning_rate)


def _checked_warmups(value: Any) -> int | tuple[int, ...]:
    """An input penalty warmup ``K``, or several distinct ones as a tuple (one alone is that ``K``)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        return check_int("input_penalty_warmup", value, 0)
    values = list(value)
    if not values:
        raise InputError("input_penalty_warmup is empty: give K, or several values to train side by side")
    if len(values) == 1:  # e.g. ``--input-penalty-warmup K``, which arrives as a list
        return check_int("input_penalty_warmup", values[0], 0)
    warmups = tuple(check_int(f"input_penalty_warmup[{i}]", v, 0) for i, v in enumerate(values))
    if len(set(warmups)) != len(warmups):
        raise InputError(f"input_penalty_warmup {warmups} names a warmup twice")
    return warmups[0] if len(warmups) == 1 else warmups


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """How long and how carefully to train.

    * ``iterations``: at most this many steps (1000; calibration: 1,000–2,000 beat a few hundred).
    * ``objective``: ``"mean"`` — the log-likelihood per demonstrated pair, so learning rates do not
      depend on N (the calibration prototype); ``"sum"`` — the paper's ``L_D``.
    * ``patience`` / ``min_improvement``: early stop when the objective has not risen by more than
      ``min_improvement`` (absolute, in objective units) for ``patience`` iterations; 0 disables.
    * ``restarts``: random initialisations trained side by side (vmap); the best final objective wins
      (each is trained once per :attr:`OptimiserConfig.warmups`).
    * ``tol``: soft value iteration's tolerance, absolute in nats (SPEC §4.1: 1e-4);
      ``visitation_tol``: the visitation's, relative to its total mass (1e-5; docs/conventions.md,
      "Stopping rules"); ``max_iter``: the sweep cap of both.
    * ``chunk``: iterations per jitted call; progress, early stopping and checkpoints happen between.
    * ``checkpoint_every``: iterations between checkpoints when a checkpoint directory is given.
    * ``seed``: initialisation seed.
    * ``horizon``: ``None`` — the discounted infinite-horizon objective (:mod:`deepirl.maxent`, the
      benchmarks'); a number ``H`` — the finite-horizon MCE objective over ``H`` decisions
      (:mod:`deepirl.mce`, imitation's): ``horizon_start`` ``"demonstrations"`` (the exact
      log-likelihood of the demonstrated actions, bounded) or ``"initial"`` (imitation's
      occupancy-matching dual from the MDP's start distribution, unbounded when the demonstrations'
      occupancy is one no policy produces); ``horizon_discount`` its discount (default the
      MDP's; 1 is allowed on any MDP). ``tol``, ``visitation_tol`` and ``max_iter`` do not apply:
      the ``H`` steps are exact.
    """

    iterations: int = 1000
    objective: str = "mean"
    patience: int = 200
    min_improvement: float = 1e-5
    restarts: int = 1
    tol: float = VALUE_TOL
    visitation_tol: float = VISITATION_TOL
    max_iter: int = DEFAULT_MAX_ITER
    chunk: int = 50
    checkpoint_every: int = 200
    seed: int = 0
    horizon: int | None = None
    horizon_start: str = "demonstrations"
    horizon_discount: float | None = None

    def __post_init__(self):
        if self.horizon is not None:
            object.__setattr__(self, "horizon", check_int("horizon", self.horizon, 1))
        if self.horizon_start not in MCE_STARTS:
            raise InputError(f"horizon_start must be one of {', '.join(MCE_STARTS)}, got {self.horizon_start!r}")
        if self.horizon_discount is not None:
            object.__setattr__(self, "horizon_discount", check_real("horizon_discount", self.horizon_discount, 0.0, 1.0))
        if self.objective not in ("mean", "sum"):
            raise InputError(f"objective must be 'mean' or 'sum', got {self.objective!r}")
        for name in ("iterations", "restarts", "chunk", "checkpoint_every", "max_iter"):
            object.__setattr__(self, name, check_int(name, getattr(self, name), 1))
        object.__setattr__(self, "patience", check_int("patience", self.patience, 0))
        object.__setattr__(self, "seed", check_int("seed", self.seed, 0))
        for name in ("tol", "visitation_tol"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), 0.0, np.inf, open_low=True))
        object.__setattr__(self, "min_improvement", check_real("min_improvement", self.min_improvement, 0.0, np.inf))


def build_optimiser(name: str, learning_rate: Any) -> optax.GradientTransformation:
    """The Optax optimiser ``name`` at ``learning_rate`` (a number, or a traced array inside the step).

    The one place a run's optimiser is built: :meth:`OptimiserConfig.build` initialises its state and
    :func:`deepirl.train.step.train_step` rebuilds it with the learning rate as an array argument, so
    fits that differ only in the learning rate share one compiled step.
    """
    return getattr(optax, name)(learning_rate)
