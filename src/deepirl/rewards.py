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
  training priors on these models' weights live in :mod:`deepirl.priors`.

Initialisation: layers followed by a ReLU use He-normal weights (normal, variance ``2 / fan_in``), the
output layer and :class:`LinearReward` LeCun-normal (variance ``1 / fan_in``), so activations keep their
scale through the stack; ``fan_in`` of a ``k×k`` convolution is ``k·k·D_in``.
Biases start at zero. Widths and initialisation are not given by the paper (SPEC §9, non-paper defaults).
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from .errors import InputError
from .mdp import is_concrete, float_dtype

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

# Standard deviations at or below this are replaced by 1 in FeatureScaler.fit. It sits above the
# float32 rounding noise in the std of a constant feature of order one (~1e-7), so such a feature is
# centred, not blown up into noise.
DEFAULT_MIN_STD = 1e-6

_SHAPE_NAMES = {2: "[S, D]", 3: "[H, W, D]"}

#: What :class:`ConvReward` reads beyond the map's border (its docstring).
CONV_BORDERS = ("zeros", "outside")


# --- shared pieces: validation, initialisation, the ReLU layer stack ------------------------------


def _check_positive_ints(name: str, values: Sequence[int]) -> tuple[int, ...]:
    values = tuple(values)
    # bool is an Integral too, but True as a width is surely a mistake.
    if not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) and v > 0 for v in values):
        raise InputError(f"{name} must be positive integers, got {values}")
    return tuple(int(v) for v in values)


def prepare_features(features: Any, in_features: int, ranks: tuple[int, ...], model: str, dtype: Any) -> jax.Array:
    """``features`` as an array of the model's dtype, after checking its rank and depth."""
    features = jnp.asarray(features)
    if features.ndim not in ranks:
        expected = " or ".join(_SHAPE_NAMES[r] for r in ranks)
        raise InputError(
            f"{model} expects features {expected} with D = {in_features}, got shape {tuple(features.shape)}"
        )
    if features.shape[-1] != in_features:
        raise InputError(
            f"{model} expects feature depth D = {in_features}, got depth {features.shape[-1]} "
            f"(features of shape {tuple(features.shape)})"
        )
    return features.astype(dtype)


def _weight_shape(kernel_size: int, fan_in: int, fan_out: int) -> tuple[int, ...]:
    # 1×1 layers are stored as matrices so they run as plain matmuls over the last axis.
    if kernel_size == 1:
        return (fan_in, fan_out)
    return (kernel_size, kernel_size, fan_in, fan_out)  # HWIO


def _init_layers(
    key: jax.Array, widths: Sequence[int], kernel_sizes: Sequence[int], dtype: Any
) -> tuple[tuple[jax.Array, ...], tuple[jax.Array, ...]]:
    """Weights and zero biases of a ReLU stack ``widths[0] → … → widths[-1]``, one kernel size a layer.

    Weights are normal with variance ``gain / fan_in``: gain 2 (He) where a ReLU follows, 1 (LeCun)
    for the output layer. All of them come from one draw, because each distinct shape costs JAX a
    compilation of the random-bit generator.
    """
    shapes = [_weight_shape(size, widths[i], widths[i + 1]) for i, size in enumerate(kernel_sizes)]
    sizes = [math.prod(shape) for shape in shapes]
    normals = jax.random.normal(key, (sum(sizes),), dtype)
    offsets = itertools.accumulate(sizes, initial=0)
    last = len(shapes) - 1
    weights = []
    for i, (shape, offset, size) in enumerate(zip(shapes, offsets, sizes)):
        gain = 2.0 if i < last else 1.0
        fan_in = math.prod(shape[:-1])  # k·k·D_in for a k×k kernel
        weights.append(math.sqrt(gain / fan_in) * normals[offset : offset + size].reshape(shape))
    biases = tuple(jnp.zeros((width,), dtype) for width in widths[1:])
    return tuple(weights), biases


def matmul_last_axis(h: jax.Array, weight: jax.Array) -> jax.Array:
    """``h [..., D] @ weight [D] or [D, D_out]``, computed as one matmul over ``h`` flattened to ``[S, D]``.

    XLA runs it faster on the flat operand than on a map ``[H, W, D]`` (about 1.5× for an MLP on a
    1024×1024 map, forward and backward, on CPU); the reshapes are free.
    """
    out = h.reshape(-1, h.shape[-1]) @ weight
    return out.reshape(h.shape[:-1] + weight.shape[1:])


def _conv_same_by_shifts(h: jax.Array, kernel: jax.Array) -> jax.Array:
    """A same-padded ``k×k`` convolution of ``h [H, W, D_in]`` as ``k²`` shifted matmuls: ``[H, W, D_out]``.

    Equal to ``lax.conv_general_dilated`` with ``"SAME"`` padding (zeros beyond the border), but on
    the CPU about 8× faster inside a training loop: XLA's CPU convolution (and its gradient) is
    slow when it runs in a ``while`` loop (``lax.scan`` of the trainer), measured as a whole DeepIRL
    step with ``ConvReward`` (32, 32, 32, 32) on a 32×32 map: 45 ms against 5.6 ms. Accumulating
    the shifted products keeps one padded copy of the input, not the ``k²``-times larger im2col matrix
    (5.1 ms, but 9× the memory on a large map).
    """
    pad = kernel.shape[0] // 2
    return _conv_valid_by_shifts(jnp.pad(h, ((pad, pad), (pad, pad), (0, 0))), kernel)


def _conv_valid_by_shifts(h: jax.Array, kernel: jax.Array) -> jax.Array:
    """The unpadded (``"VALID"``) ``k×k`` convolution of ``h [H, W, D_in]``: ``[H − k + 1, W − k + 1, D_out]``,
    as :func:`_conv_same_by_shifts` computes it, for an input already padded by the caller."""
    size = kernel.shape[0]
    height, width, depth = h.shape[0] - size + 1, h.shape[1] - size + 1, h.shape[2]
    out = None
    for dy in range(size):
        for dx in range(size):
            window = h[dy : dy + height, dx : dx + width].reshape(height * width, depth)
            term = window @ kernel[dy, dx]
            out = term if out is None else out + term
    return out.reshape(height, width, kernel.shape[-1])


def symmetric_kernel(kernel: jax.Array) -> jax.Array:
    """The mean of a ``[k, k, D_in, D_out]`` kernel over the 8 rotations and reflections of its ``k×k``
    window: a kernel that weighs a cell's neighbours by their offset's length class only (for 3×3: the
    centre, the 4 sides, the 4 corners), so its convolution commutes with turning and mirroring the map."""
    total = None
    for turns in range(4):
        turned = jnp.rot90(kernel, turns, axes=(0, 1))
        for variant in (turned, turned[:, ::-1]):
            total = variant if total is None else total + variant
    return total / 8.0


def _apply_layer(h: jax.Array, weight: jax.Array, bias: jax.Array, padding: str = "SAME") -> jax.Array:
    if weight.ndim == 2:
        return matmul_last_axis(h, weight) + bias
    if jax.default_backend() == "cpu":
        conv = _conv_same_by_shifts if padding == "SAME" else _conv_valid_by_shifts
        return conv(h, weight) + bias
    # A single map as a batch of one; NHWC/HWIO match the [H, W, D] layout, so nothing is transposed.
    out = jax.lax.conv_general_dilated(
        h[None], weight, window_strides=(1, 1), padding=padding, dimension_numbers=("NHWC", "HWIO", "NHWC")
    )
    return out[0] + bias


def _apply_layers(
    h: jax.Array, weights: Sequence[jax.Array], biases: Sequence[jax.Array], padding: str = "SAME"
) -> jax.Array:
    """ReLU between layers, none after the last, whose single output channel is dropped."""
    for weight, bias in zip(weights[:-1], biases[:-1]):
        h = jax.nn.relu(_apply_layer(h, weight, bias, padding))
    return _apply_layer(h, weights[-1], biases[-1], padding)[..., 0]


#: States per block when a per-state network runs on the CPU (:func:`_apply_per_state`).
CPU_STATE_BLOCK = 1024


def _apply_per_state(network: Any, features: jax.Array, block: int) -> jax.Array:
    """``network`` (a per-state map ``[S, D] → [S]``) on ``features [..., D]``, in blocks of ``block`` states.

    Evaluated whole, a width-64 MLP on a million states keeps ~1 GB of activations for the backward
    pass and streams each through memory several times. In blocks under ``jax.checkpoint`` only the
    inputs are kept and every block's activations stay in cache: measured side by side on the 2-core
    CPU (forward + backward, hidden (64, 64), 1024²), peak memory 1.47 → 0.48 GB at equal speed on
    an idle machine, 2–3× faster on a loaded one (docs/performance.md). A GPU wants one big matmul —
    so blocks are used on the CPU backend only. Rows are padded to a multiple of ``block`` with zeros,
    whose rewards are dropped.
    """
    flat = features.reshape(-1, features.shape[-1])
    num_states = flat.shape[0]
    if block <= 0 or num_states <= block or jax.default_backend() != "cpu":
        return network(flat).reshape(features.shape[:-1])
    blocks = -(-num_states // block)
    padded = jnp.pad(flat, ((0, blocks * block - num_states), (0, 0)))
    rewards = jax.lax.map(jax.checkpoint(network), padded.reshape(blocks, block, flat.shape[1]))
    return rewards.reshape(-1)[:num_states].reshape(features.shape[:-1])


# --- the models ----------------------------------------------------------------------------------


def _layer_widths(weights: tuple[jax.Array, ...]) -> list[int]:
    """Hidden widths of a layer stack: every layer's output width but the last (which is 1)."""
    return [int(w.shape[-1]) for w in weights[:-1]]


class LinearReward(eqx.Module):
    """``r(s) = θᵀ f(s)`` with no bias — exactly the reward of linear MaxEnt IRL (the paper's remark).

    Without terminal states a bias would add the same constant to every reward, which leaves the
    discounted soft-optimal policy, and so the MaxEnt likelihood, unchanged: it could not be learnt.
    """

    weights: jax.Array  # θ [D]
    in_features: int = eqx.field(static=True)

    def __init__(self, in_features: int, *, key: jax.Array, dtype: Any = None):
        (self.in_features,) = _check_positive_ints("in_features", (in_features,))
        dtype = float_dtype() if dtype is None else dtype
        # The output layer of an MLP without hidden layers: LeCun-normal.
        (weight,), _ = _init_layers(key, (in_features, 1), (1,), dtype)
        self.weights = weight[:, 0]

    def __call__(self, features: jax.Array) -> jax.Array:
        """``[S, D] → [S]`` or ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.in_features, (2, 3), "LinearReward", self.weights.dtype)
        return matmul_last_axis(features, self.weights)

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this model's structure from (:mod:`deepirl.saved`)."""
        return {"class": "LinearReward", "in_features": self.in_features}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> LinearReward:
        """A model of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        return cls(int(spec["in_features"]), key=jax.random.key(0), dtype=dtype)

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The arrays the weight-decay prior penalises."""
        return (self.weights,)


class MLPReward(eqx.Module):
    """The paper's FCNN: ReLU hidden layers with filters of width one, a scalar reward per state.

    Each state's reward depends on its own feature vector only. The layers are matmuls over the last
    axis of ``[S, D]`` (or ``[H, W, D]``), so a million states cost a few GEMMs, forward and backward.
    ``hidden`` gives the hidden widths; the paper uses two hidden layers (widths unstated).
    """

    weights: tuple[jax.Array, ...]  # [D_in, D_out] per layer, the last [hidden[-1], 1]
    biases: tuple[jax.Array, ...]  # [D_out] per layer
    in_features: int = eqx.field(static=True)

    def __init__(self, in_features: int, hidden: Sequence[int] = (64, 64), *, key: jax.Array, dtype: Any = None):
        (self.in_features,) = _check_positive_ints("in_features", (in_features,))
        widths = (in_features, *_check_positive_ints("hidden", hidden), 1)
        dtype = float_dtype() if dtype is None else dtype
        self.weights, self.biases = _init_layers(key, widths, (1,) * (len(widths) - 1), dtype)

    def __call__(self, features: jax.Array) -> jax.Array:
        """``[S, D] → [S]`` or ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.in_features, (2, 3), "MLPReward", self.weights[0].dtype)
        return _apply_per_state(lambda f: _apply_layers(f, self.weights, self.biases), features, CPU_STATE_BLOCK)

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this model's structure from (:mod:`deepirl.saved`)."""
        return {"class": "MLPReward", "in_features": self.in_features, "hidden": _layer_widths(self.weights)}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> MLPReward:
        """A model of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        return cls(int(spec["in_features"]), spec["hidden"], key=jax.random.key(0), dtype=dtype)

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The arrays the weight-decay prior penalises (weight matrices, not biases)."""
        return self.weights


class ConvReward(eqx.Module):
    """The paper's spatial network (§4.3) for raw per-cell inputs: ``[H, W, D] → [H, W]``.

    ``len(hidden) + 1`` layers with ReLU between; the first ``spatial_layers`` are
    ``kernel_size × kernel_size`` convolutions, the rest 1×1. The defaults give the paper's five layers
    with 3×3 convolutions in the first two (widths unstated there; 32 is a non-paper default). A
    cell's reward sees the cells within Chebyshev distance ``receptive_field // 2``; the reward map
    has the size of the feature map. What lies beyond the border (``border``):

    * ``"zeros"`` — every spatial layer pads its own input with zeros ("same" padding): beyond the
      border the first layer reads features of value 0 — after standardising, the *mean* cell — and
      deeper layers read activations of 0;
    * ``"outside"`` — the input map is padded once, by ``receptive_field // 2`` cells of raw value 0
      (an empty cell: no object, not blue), and the layers run unpadded, so every layer computes
      the same function at the border as inside. Under :class:`StandardisedReward` the padding is
      added before standardising, so the outside is an empty cell in the world's own terms.

    ``symmetric``: every spatial kernel is used through :func:`symmetric_kernel` (tied weights), so
    each layer commutes with the 8 rotations and reflections of the map and a rotated or mirrored map
    gets the rotated or mirrored reward. On a grid with the four compass moves this is an exact symmetry
    of the dynamics, and a reward of isotropic neighbourhood features (Binaryworld's counts,
    Objectworld's distances) has it too; the network then need not learn each orientation from the
    demonstrations. It costs what the plain network costs; averaging the plain network's output over
    the 8 orientations instead (more expressive: oriented filters) measured 36× slower per fit.
    """

    weights: tuple[jax.Array, ...]  # [k, k, D_in, D_out] (HWIO) for spatial layers, [D_in, D_out] for 1×1
    biases: tuple[jax.Array, ...]  # [D_out] per layer
    in_features: int = eqx.field(static=True)
    border: str = eqx.field(static=True, default="zeros")
    symmetric: bool = eqx.field(static=True, default=False)

    def __init__(
        self,
        in_features: int,
        hidden: Sequence[int] = (32, 32, 32, 32),
        *,
        spatial_layers: int = 2,
        kernel_size: int = 3,
        border: str = "zeros",
        symmetric: bool = False,
        key: jax.Array,
        dtype: Any = None,
    ):
        (self.in_features,) = _check_positive_ints("in_features", (in_features,))
        if border not in CONV_BORDERS:
            raise InputError(f"border must be one of {', '.join(CONV_BORDERS)}, got {border!r}")
        self.border = border
        self.symmetric = bool(symmetric)
        widths = (in_features, *_check_positive_ints("hidden", hidden), 1)
        num_layers = len(widths) - 1
        if not (isinstance(spatial_layers, int) and 0 <= spatial_layers <= num_layers):
            raise InputError(f"spatial_layers must be an integer in [0, {num_layers}], got {spatial_layers}")
        if not (isinstance(kernel_size, int) and kernel_size > 0 and kernel_size % 2 == 1):
            # Same padding centred on the cell needs an odd kernel.
            raise InputError(f"kernel_size must be a positive odd integer, got {kernel_size}")
        kernel_sizes = (kernel_size,) * spatial_layers + (1,) * (num_layers - spatial_layers)
        dtype = float_dtype() if dtype is None else dtype
        self.weights, self.biases = _init_layers(key, widths, kernel_sizes, dtype)

    @property
    def receptive_field(self) -> int:
        """Side of the square of input cells that one output cell depends on."""
        return 1 + sum(w.shape[0] - 1 for w in self.weights if w.ndim == 4)

    def __call__(self, features: jax.Array) -> jax.Array:
        """``[H, W, D] → [H, W]``; per-state features ``[S, D]`` have no spatial layout and are refused."""
        features = prepare_features(features, self.in_features, (3,), "ConvReward", self.weights[0].dtype)
        if self.border == "zeros":
            return self._oriented(lambda h, weights: _apply_layers(h, weights, self.biases), features)
        return self.on_padded(self.pad_outside(features))

    def pad_outside(self, features: jax.Array, value: Any = 0.0) -> jax.Array:
        """``features [H, W, D]`` padded by ``receptive_field // 2`` cells of ``value`` (border ``"outside"``)."""
        pad = self.receptive_field // 2
        return jnp.pad(features, ((pad, pad), (pad, pad), (0, 0)), constant_values=value)

    def on_padded(self, padded: jax.Array) -> jax.Array:
        """The reward map ``[H, W]`` of a map :meth:`pad_outside` padded (unpadded layers)."""
        return self._oriented(lambda h, weights: _apply_layers(h, weights, self.biases, "VALID"), padded)

    def _oriented(self, network: Any, h: jax.Array) -> jax.Array:
        return network(h, self.layer_weights())

    def layer_weights(self) -> tuple[jax.Array, ...]:
        """The weights the layers compute with: the spatial kernels symmetrised when ``symmetric``."""
        if not self.symmetric:
            return self.weights
        return tuple(symmetric_kernel(w) if w.ndim == 4 else w for w in self.weights)

    def weight_arrays(self) -> tuple[jax.Array, ...]:
        """The arrays the weight-decay prior penalises (kernels and matrices, not biases)."""
        return self.weights

    def spec(self) -> dict[str, Any]:
        """The JSON description :meth:`from_spec` rebuilds this model's structure from (:mod:`deepirl.saved`)."""
        # The spatial (4-d) kernels come first; their count and size rebuild the stack.
        spatial = [w for w in self.weights if w.ndim == 4]
        return {
            "class": "ConvReward",
            "in_features": self.in_features,
            "hidden": _layer_widths(self.weights),
            "spatial_layers": len(spatial),
            "kernel_size": int(spatial[0].shape[0]) if spatial else 1,
            **({} if self.border == "zeros" else {"border": self.border}),
            **({"symmetric": True} if self.symmetric else {}),
        }

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> ConvReward:
        """A model of the described structure (its values are irrelevant: :mod:`deepirl.saved` loads them)."""
        kernel = int(spec["kernel_size"])
        # kernel_size must be odd even without spatial layers, where it is unused.
        kernel = kernel if kernel % 2 else 1
        return cls(
            int(spec["in_features"]), spec["hidden"], spatial_layers=int(spec["spatial_layers"]), kernel_size=kernel,
            border=spec.get("border", "zeros"), symmetric=bool(spec.get("symmetric", False)),
            key=jax.random.key(0), dtype=dtype,
        )


# --- feature standardisation ---------------------------------------------------------------------


#: Element-wise transforms a :class:`FeatureScaler` may apply before standardising.
#: ``log1p`` — ``log(1 + f)``, for non-negative distances: it spreads the short distances a reward
#: usually depends on (measured on continuous Objectworld, docs/deepirl.md).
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
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> StandardisedReward:
        """A model of the described structure; the inner model is rebuilt from its own description."""
        from .saved import model_from_spec

        scaler = FeatureScaler.from_spec(spec, dtype, int(spec["in_features"]))
        return cls(scaler, model_from_spec(spec["model"], dtype))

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
