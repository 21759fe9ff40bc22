"""The reward networks: :class:`LinearReward`, :class:`MLPReward` and :class:`ConvReward`.

Each maps features ``[H, W, D]`` to rewards ``[H, W]`` or ``[S, D]`` to ``[S]`` (the package's
docstring has the conventions and the initialisation).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from ..errors import InputError
from ..mdp import float_dtype
from . import layers
from .layers import (
    apply_layers,
    apply_per_state,
    check_positive_ints,
    init_layers,
    matmul_last_axis,
    prepare_features,
    symmetric_kernel,
)

#: What :class:`ConvReward` reads beyond the map's border (its docstring).
CONV_BORDERS = ("zeros", "outside")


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
        (self.in_features,) = check_positive_ints("in_features", (in_features,))
        dtype = float_dtype() if dtype is None else dtype
        # The output layer of an MLP without hidden layers: LeCun-normal.
        (weight,), _ = init_layers(key, (in_features, 1), (1,), dtype)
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
        (self.in_features,) = check_positive_ints("in_features", (in_features,))
        widths = (in_features, *check_positive_ints("hidden", hidden), 1)
        dtype = float_dtype() if dtype is None else dtype
        self.weights, self.biases = init_layers(key, widths, (1,) * (len(widths) - 1), dtype)

    def __call__(self, features: jax.Array) -> jax.Array:
        """``[S, D] → [S]`` or ``[H, W, D] → [H, W]``."""
        features = prepare_features(features, self.in_features, (2, 3), "MLPReward", self.weights[0].dtype)
        # The block size is read from its module at each call, so it can be set there (tests do).
        return apply_per_state(lambda f: apply_layers(f, self.weights, self.biases), features, layers.CPU_STATE_BLOCK)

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
        (self.in_features,) = check_positive_ints("in_features", (in_features,))
        if border not in CONV_BORDERS:
            raise InputError(f"border must be one of {', '.join(CONV_BORDERS)}, got {border!r}")
        self.border = border
        self.symmetric = bool(symmetric)
        widths = (in_features, *check_positive_ints("hidden", hidden), 1)
        num_layers = len(widths) - 1
        if not (isinstance(spatial_layers, int) and 0 <= spatial_layers <= num_layers):
            raise InputError(f"spatial_layers must be an integer in [0, {num_layers}], got {spatial_layers}")
        if not (isinstance(kernel_size, int) and kernel_size > 0 and kernel_size % 2 == 1):
            # Same padding centred on the cell needs an odd kernel.
            raise InputError(f"kernel_size must be a positive odd integer, got {kernel_size}")
        kernel_sizes = (kernel_size,) * spatial_layers + (1,) * (num_layers - spatial_layers)
        dtype = float_dtype() if dtype is None else dtype
        self.weights, self.biases = init_layers(key, widths, kernel_sizes, dtype)

    @property
    def receptive_field(self) -> int:
        """Side of the square of input cells that one output cell depends on."""
        return 1 + sum(w.shape[0] - 1 for w in self.weights if w.ndim == 4)

    def __call__(self, features: jax.Array) -> jax.Array:
        """``[H, W, D] → [H, W]``; per-state features ``[S, D]`` have no spatial layout and are refused."""
        features = prepare_features(features, self.in_features, (3,), "ConvReward", self.weights[0].dtype)
        if self.border == "zeros":
            return self._oriented(lambda h, weights: apply_layers(h, weights, self.biases), features)
        return self.on_padded(self.pad_outside(features))

    def pad_outside(self, features: jax.Array, value: Any = 0.0) -> jax.Array:
        """``features [H, W, D]`` padded by ``receptive_field // 2`` cells of ``value`` (border ``"outside"``)."""
        pad = self.receptive_field // 2
        return jnp.pad(features, ((pad, pad), (pad, pad), (0, 0)), constant_values=value)

    def on_padded(self, padded: jax.Array) -> jax.Array:
        """The reward map ``[H, W]`` of a map :meth:`pad_outside` padded (unpadded layers)."""
        return self._oriented(lambda h, weights: apply_layers(h, weights, self.biases, "VALID"), padded)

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
