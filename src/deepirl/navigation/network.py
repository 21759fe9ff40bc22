"""Cost networks of the navigation model: a map's features in, a non-negative cost per cell out.

A map is ``[H, W, C]`` (``C`` feature channels; cell ``(row, col)``, row 0 the top row,
docs/own-data.md). A network predicts the cost ``c(s) ≥ 0`` of entering each cell; the reward of the
navigation MDP is ``r = −c``. Every network takes one map ``[H, W, C] → [H, W]`` or a batch
``[B, H, W, C] → [B, H, W]``, of any size: no map size is baked into the parameters.

* :class:`ConvCost` — fully convolutional: 3×3 convolutions with ReLU (hidden widths ``hidden``,
  default (32, 32)), a 1×1 convolution to one channel, softplus.
* :class:`MLPCost` — the same stack with 1×1 filters only: an MLP applied to each cell on its own.
* :class:`LinearCost` — ``softplus(w·f + b)``.

Standardisation. Every network first maps features to ``(f − mean) / std`` per channel, with
``mean`` and ``std`` from :func:`~deepirl.navigation.network_inputs.channel_statistics` over the training maps' valid cells. They are
array leaves (so they are saved with the weights and move through ``jit``), wrapped in
``stop_gradient`` when used, and excluded by :func:`trainable` so an optimiser never changes them
(decoupled weight decay included); :func:`~deepirl.penalties.weight_decay_penalty` ignores them too.

Borders. Each 3×3 layer pads its input by replicating the edge cells (``jnp.pad(..., mode="edge")``)
and then runs a ``'VALID'`` convolution. Zero padding would invent a feature value at the border:
after standardisation a 0 means "a cell with the average value of every channel", so each border
cell would see a ring of fictitious average cells around the map — an obstacle map's edge would
look cheaper (or dearer) than its interior. Edge replication only repeats values the map has.

Padded batches. Maps of different sizes are stacked into one batch with
:func:`~deepirl.navigation.network_inputs.pad_map`, which pads
each map at the bottom and right to the batch size by edge replication and returns its ``valid``
mask. Replicating the *input* is not enough once two 3×3 layers are stacked (receptive field 5):
the first layer's outputs on the padded rows differ from a replication of its outputs at the edge
(they see only copies of the last row, while the edge cell also sees the row above it). So, given
``valid``, :class:`ConvCost` re-does the edge replication from the valid region before *every*
3×3 layer (a gather with clipped row and column indices), which is exactly what the unpadded map
sees: the costs on the valid region are those of the unpadded map (up to float rounding of the
convolution), whatever the padding holds. The valid region must be the top-left rectangle
``[:h, :w]`` (what :func:`~deepirl.navigation.network_inputs.pad_map` produces); costs outside it are meaningless and must be ignored
(moves into them do not exist, :mod:`deepirl.planning.goal.grid_moves`). The per-cell networks ignore
``valid`` apart from checking it.

Layers. The networks are the reward networks' layers (:mod:`deepirl.rewards.layers`: the ReLU stack
and its output layer, the edge-replicated convolution, the checks) with a softplus head.

Initialisation (the rule of :func:`deepirl.rewards.layers.initial_weight_scale`): weights are normal
with variance ``2 / fan_in`` (He) in layers followed by a ReLU and ``1 / fan_in`` (LeCun) in the
output layer and in :class:`LinearCost`; ``fan_in`` of a ``k×k`` convolution is ``k·k·C_in``. Each
layer draws from its own key (split from ``key``), where the reward networks make one draw: a saved
network's weights and its training history depend on the draw, so each family keeps its own. Biases start at zero, so a
fresh network's costs are ``softplus`` of a roughly unit-variance pre-activation (about 0.7 on
average). Parameters have the dtype :func:`deepirl.mdp.float_dtype` unless ``dtype`` is given.

Saving. :meth:`spec` describes a network's structure as JSON (class, kind, hidden, channels, mean,
std); ``from_spec(spec, dtype)`` rebuilds an untrained network of that structure, into which
``eqx.tree_deserialise_leaves`` loads the parameters. The networks are saved models like the reward
networks (:func:`deepirl.save_model`, :func:`deepirl.load_model`; :data:`COST_NETWORK_CLASSES` are
registered with :mod:`deepirl.saved` by the top-level package).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..mdp import float_dtype, is_concrete
from ..rewards.layers import (
    apply_layers,
    check_positive_ints,
    conv_valid_batch,
    edge_pad,
    edge_pad_from,
    initial_weight_scale,
    output_layer,
)

__all__ = [
    "KINDS",
    "ConvCost",
    "MLPCost",
    "LinearCost",
    "CostNetwork",
    "COST_NETWORK_CLASSES",
    "build_cost_network",
    "cost_network_from_spec",
    "trainable",
]

#: The network kinds :func:`build_cost_network` builds.
KINDS = ("conv", "mlp", "linear")
#: The spatial kernel size of :class:`ConvCost`'s hidden layers.
KERNEL_SIZE = 3



# --- checks and shared pieces --------------------------------------------------------------------


def _channels(num_channels: Any) -> int:
    (channels,) = check_positive_ints("num_channels", (num_channels,))
    return channels


def _statistic(name: str, value: Any, channels: int, dtype: Any) -> jax.Array:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (channels,):
        raise InputError(f"{name} must have one value per channel, shape ({channels},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be finite, got {array.tolist()}")
    if name == "std" and not np.all(array > 0):
        raise InputError(f"std must be positive, got {array.tolist()}")
    return jnp.asarray(array, dtype)


def _init_weights(key: jax.Array, shapes: Sequence[tuple[int, ...]], dtype: Any) -> tuple[jax.Array, ...]:
    """Normal weights of the given shapes (last axis = fan-out): He for all but the last, LeCun for it."""
    keys = jax.random.split(key, len(shapes))
    return tuple(initial_weight_scale(shape, i == len(shapes) - 1) * jax.random.normal(k, shape, dtype)
                 for i, (k, shape) in enumerate(zip(keys, shapes)))


def _check_valid(valid: Any, shape: tuple[int, ...], rectangle: bool) -> jax.Array:
    """``valid`` as a bool array of ``shape`` (``[H, W]`` or ``[B, H, W]``); top-left rectangles if asked."""
    valid = jnp.asarray(valid)
    if valid.shape != shape:
        raise InputError(f"valid must have the map's shape {shape} (its [H, W], per map), got shape {valid.shape}")
    if valid.dtype != jnp.bool_:
        raise InputError(f"valid must be a boolean mask, got dtype {valid.dtype}")
    if is_concrete(valid):
        masks = np.asarray(valid).reshape((-1,) + shape[-2:])
        for index, mask in enumerate(masks):
            which = f" (map {index} of the batch)" if valid.ndim == 3 else ""
            if not mask.any():
                raise InputError(f"valid mask{which} has no valid cell")
            if rectangle:
                height, width = int(mask[:, 0].sum()), int(mask[0, :].sum())
                expected = np.zeros_like(mask)
                expected[:height, :width] = True
                if not np.array_equal(mask, expected):
                    raise InputError(
                        f"valid mask{which} is not a top-left rectangle: the valid region must be [:h, :w] "
                        "of the padded map, as pad_map makes it"
                    )
    return valid


# --- the networks --------------------------------------------------------------------------------


class _CostNetwork(eqx.Module):
    """What the three networks share: the statistics, the input checks, the description."""

    weights: tuple[jax.Array, ...]
    biases: tuple[jax.Array, ...]
    mean: jax.Array  # [C], not trained
    std: jax.Array  # [C], positive, not trained

    kind: str = eqx.field(static=True)

    @property
    def channels(self) -> int:
        """The number of feature channels ``C`` the network expects."""
        return int(self.mean.shape[0])

    @property
    def hidden(self) -> tuple[int, ...]:
        """The hidden widths (empty for :class:`LinearCost`)."""
        return tuple(int(w.shape[-1]) for w in self.weights[:-1])

    @property
    def dtype(self) -> Any:
        return self.weights[0].dtype

    def _prepare(self, features: Any, valid: Any) -> tuple[jax.Array, jax.Array | None, bool]:
        """Features as ``[B, H, W, C]`` of the network's dtype, standardised; ``valid`` as ``[B, H, W]``."""
        name = type(self).__name__
        features = jnp.asarray(features)
        if features.ndim not in (3, 4):
            raise InputError(
                f"{name} expects features [H, W, {self.channels}] or [B, H, W, {self.channels}], "
                f"got shape {tuple(features.shape)}"
            )
        if features.shape[-1] != self.channels:
            raise InputError(
                f"{name} expects {self.channels} feature channels, got features with {features.shape[-1]} "
                f"channels (shape {tuple(features.shape)})"
            )
        if not (jnp.issubdtype(features.dtype, jnp.floating) or jnp.issubdtype(features.dtype, jnp.integer)
                or features.dtype == jnp.bool_):
            raise InputError(f"{name}: features must be real numbers, got dtype {features.dtype}")
        if 0 in features.shape:
            raise InputError(f"{name}: features have no cells (shape {tuple(features.shape)})")
        if is_concrete(features):
            values = np.asarray(features)
            bad = ~np.isfinite(values)
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                raise InputError(f"{name}: features are not finite at index {first} ({values[first]!r})")
        if valid is not None:
            valid = _check_valid(valid, tuple(features.shape[:-1]), rectangle=self.kind == "conv")
        single = features.ndim == 3
        if single:
            features = features[None]
            valid = None if valid is None else valid[None]
        mean = jax.lax.stop_gradient(self.mean)
        std = jax.lax.stop_gradient(self.std)
        return (features.astype(self.dtype) - mean) / std, valid, single

    def __call__(self, features: Any, valid: Any = None) -> jax.Array:
        """Costs ``[H, W]`` (or ``[B, H, W]``) ``≥ 0`` of features ``[H, W, C]`` (or ``[B, H, W, C]``).

        ``valid`` (bool ``[H, W]`` / ``[B, H, W]``, optional) marks each map's valid region in a padded
        batch (:func:`~deepirl.navigation.network_inputs.pad_map`); costs outside it are meaningless.
        """
        h, valid, single = self._prepare(features, valid)
        cost = jax.nn.softplus(self._pre_activation(h, valid))
        return cost[0] if single else cost

    def _pre_activation(self, h: jax.Array, valid: jax.Array | None) -> jax.Array:  # pragma: no cover
        raise NotImplementedError

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The arrays :func:`~deepirl.penalties.weight_decay_penalty` penalises: weights and kernels, not biases or statistics."""
        return self.weights

    def spec(self) -> dict[str, Any]:
        """The JSON description ``from_spec`` rebuilds this network's structure from."""
        return {
            "class": type(self).__name__,
            "kind": self.kind,
            "hidden": list(self.hidden),
            "channels": self.channels,
            "mean": [float(v) for v in np.asarray(self.mean)],
            "std": [float(v) for v in np.asarray(self.std)],
        }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any = None) -> CostNetwork:
        """An untrained network of the described structure (load its parameters with ``eqx.tree_deserialise_leaves``)."""
        network = cost_network_from_spec(spec, dtype)
        if not isinstance(network, cls):
            raise InputError(f"the description is of a {type(network).__name__}, not a {cls.__name__}")
        return network


#: On the CPU, :class:`ConvCost` runs a batch of maps of at least this many cells one map at a time.
ONE_MAP_AT_A_TIME_CELLS = 32 * 32


class ConvCost(_CostNetwork):
    """Fully convolutional cost: 3×3 convolutions + ReLU (widths ``hidden``), a 1×1 convolution, softplus.

    ``weights`` are the kernels ``[3, 3, C_in, C_out]`` (HWIO) of the hidden layers and the output
    matrix ``[hidden[-1], 1]``. A cell's cost depends on the cells within Chebyshev distance
    ``len(hidden)`` (:attr:`receptive_field`); borders replicate the edge (module docstring).
    """

    def __init__(self, num_channels: int, hidden: Sequence[int] = (32, 32), *, mean: Any, std: Any,
                 key: jax.Array, dtype: Any = None):
        channels = _channels(num_channels)
        hidden = check_positive_ints("hidden", hidden)
        if not hidden:
            raise InputError("a ConvCost needs at least one hidden (3×3) layer; use kind 'linear' for none")
        dtype = float_dtype() if dtype is None else dtype
        widths = (channels, *hidden)
        shapes = [(KERNEL_SIZE, KERNEL_SIZE, widths[i], widths[i + 1]) for i in range(len(hidden))]
        shapes.append((hidden[-1], 1))
        self.weights = _init_weights(key, shapes, dtype)
        self.biases = tuple(jnp.zeros((shape[-1],), dtype) for shape in shapes)
        self.mean = _statistic("mean", mean, channels, dtype)
        self.std = _statistic("std", std, channels, dtype)
        self.kind = "conv"

    @property
    def receptive_field(self) -> int:
        """Side of the square of input cells one cost depends on."""
        return 1 + (KERNEL_SIZE - 1) * (len(self.weights) - 1)

    def _pre_activation(self, h: jax.Array, valid: jax.Array | None) -> jax.Array:
        if h.shape[0] > 1 and h.shape[1] * h.shape[2] >= ONE_MAP_AT_A_TIME_CELLS and jax.default_backend() == "cpu":
            # One map at a time on the CPU, each through all its layers: a map's activations (512 KB
            # at 64x64 and width 32) then stay in cache between layers, and XLA's CPU convolution
            # does not slow down with the batch. Measured forward + backward, (32, 32), one core:
            # 3.6 -> 1.2 ms a map on 16 maps of 32x32, 13.5 -> 5.0 ms on 6 of 64x64, 64 -> 31 ms on
            # 4 of 128x128 (docs/performance.md). Smaller maps fit in cache as a batch, and each
            # unrolled map adds to compiling. A GPU wants the whole batch in one call.
            return jnp.concatenate([self._maps_pre_activation(h[i : i + 1], None if valid is None else valid[i : i + 1])
                                    for i in range(h.shape[0])])
        return self._maps_pre_activation(h, valid)

    def _maps_pre_activation(self, h: jax.Array, valid: jax.Array | None) -> jax.Array:
        pad = KERNEL_SIZE // 2
        if valid is not None:
            heights = jnp.sum(valid[:, :, 0], axis=1)
            widths = jnp.sum(valid[:, 0, :], axis=1)
        for kernel, bias in zip(self.weights[:-1], self.biases[:-1]):
            padded = edge_pad(h, pad) if valid is None else edge_pad_from(h, heights, widths, pad)
            h = jax.nn.relu(conv_valid_batch(padded, kernel) + bias)
        return output_layer(h, self.weights[-1], self.biases[-1])


class MLPCost(_CostNetwork):
    """A per-cell MLP (a network of 1×1 convolutions): hidden widths ``hidden`` with ReLU, softplus.

    ``weights`` are matrices ``[C_in, C_out]``, the last ``[hidden[-1], 1]``. A cell's cost depends on
    its own features only.
    """

    def __init__(self, num_channels: int, hidden: Sequence[int] = (32, 32), *, mean: Any, std: Any,
                 key: jax.Array, dtype: Any = None):
        channels = _channels(num_channels)
        hidden = check_positive_ints("hidden", hidden)
        dtype = float_dtype() if dtype is None else dtype
        widths = (channels, *hidden, 1)
        shapes = [(widths[i], widths[i + 1]) for i in range(len(widths) - 1)]
        self.weights = _init_weights(key, shapes, dtype)
        self.biases = tuple(jnp.zeros((shape[-1],), dtype) for shape in shapes)
        self.mean = _statistic("mean", mean, channels, dtype)
        self.std = _statistic("std", std, channels, dtype)
        self.kind = "mlp"

    def _pre_activation(self, h: jax.Array, valid: jax.Array | None) -> jax.Array:
        return apply_layers(h, self.weights, self.biases)


class LinearCost(_CostNetwork):
    """``c = softplus(w·f + b)`` of the standardised features ``f``: ``weights = (w [C, 1],)``, ``biases = (b [1],)``."""

    def __init__(self, num_channels: int, hidden: Sequence[int] = (), *, mean: Any, std: Any,
                 key: jax.Array, dtype: Any = None):
        channels = _channels(num_channels)
        if tuple(hidden):
            raise InputError(f"a LinearCost has no hidden layers, got hidden={tuple(hidden)}")
        dtype = float_dtype() if dtype is None else dtype
        self.weights = _init_weights(key, [(channels, 1)], dtype)
        self.biases = (jnp.zeros((1,), dtype),)
        self.mean = _statistic("mean", mean, channels, dtype)
        self.std = _statistic("std", std, channels, dtype)
        self.kind = "linear"

    def _pre_activation(self, h: jax.Array, valid: jax.Array | None) -> jax.Array:
        return apply_layers(h, self.weights, self.biases)


CostNetwork = ConvCost | MLPCost | LinearCost
#: The cost networks' classes, saveable models of :mod:`deepirl.saved`.
COST_NETWORK_CLASSES = (ConvCost, MLPCost, LinearCost)
_CLASSES = {"conv": ConvCost, "mlp": MLPCost, "linear": LinearCost}


def build_cost_network(kind: str, num_channels: int, *, hidden: Sequence[int] = (32, 32), mean: Any, std: Any,
                       key: jax.Array, dtype: Any = None) -> CostNetwork:
    """A fresh cost network of ``kind`` (``"conv"``, ``"mlp"`` or ``"linear"``) for ``num_channels`` channels.

    ``mean`` and ``std`` (``[C]``, usually from :func:`~deepirl.navigation.network_inputs.channel_statistics`) standardise the features;
    ``hidden`` is ignored for ``"linear"``. ``key`` seeds the initialisation (module docstring).
    """
    if kind not in _CLASSES:
        raise InputError(f"unknown cost network kind {kind!r}; kinds: {', '.join(KINDS)}")
    hidden = () if kind == "linear" else hidden
    return _CLASSES[kind](num_channels, hidden, mean=mean, std=std, key=key, dtype=dtype)


def cost_network_from_spec(spec: dict[str, Any], dtype: Any = None) -> CostNetwork:
    """An untrained network of the structure :meth:`spec` described (any kind)."""
    if not isinstance(spec, dict):
        raise InputError(f"a cost network description must be a JSON object, got {type(spec).__name__}")
    missing = [name for name in ("kind", "hidden", "channels", "mean", "std") if name not in spec]
    if missing:
        raise InputError(f"the cost network description lacks {', '.join(missing)}")
    return build_cost_network(
        spec["kind"], spec["channels"], hidden=spec["hidden"], mean=spec["mean"], std=spec["std"],
        key=jax.random.key(0), dtype=dtype,
    )


# --- training helpers ----------------------------------------------------------------------------


def trainable(module: CostNetwork) -> Any:
    """A filter spec for ``eqx.partition`` / ``optax.masked``: True on weights and biases, False on ``mean``/``std``."""
    spec = jax.tree.map(eqx.is_inexact_array, module)
    return eqx.tree_at(lambda m: (m.mean, m.std), spec, (False, False))
