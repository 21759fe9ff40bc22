"""The layers of every network of the library, the reward networks (:mod:`deepirl.rewards.networks`)
and the own-data cost networks (:mod:`deepirl.navigation.network`): input checks, the initialisation
rule, the ReLU layer stack and its output layer, and the edge-replicated convolution of the cost
networks.

On the CPU a same-padded ``k×k`` convolution of the reward networks is a sum of ``k²`` shifted
matmuls (faster there than XLA's convolution inside the trainer's loop, and without an im2col copy);
elsewhere it is ``lax.conv_general_dilated``. The cost networks' edge-replicated convolution is XLA's
everywhere (measured for batches of maps outside a loop, :mod:`deepirl.navigation.network`). 1×1 layers
are plain matmuls over the last axis.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

from ..errors import InputError

_SHAPE_NAMES = {2: "[S, D]", 3: "[H, W, D]"}


def check_positive_ints(name: str, values: Sequence[int]) -> tuple[int, ...]:
    """``values`` as a tuple of ints, or an :class:`InputError` naming ``name`` if any is not a positive integer."""
    try:
        values = tuple(values)
    except TypeError:
        raise InputError(f"{name} must be a sequence of positive integers, got {values!r}") from None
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


def initial_weight_scale(shape: Sequence[int], is_output: bool) -> float:
    """The standard deviation of a layer's initial weights of ``shape`` (last axis the fan-out):
    ``sqrt(gain / fan_in)``, gain 2 (He) where a ReLU follows and 1 (LeCun) for the output layer;
    ``fan_in`` of a ``k×k`` kernel is ``k·k·D_in``."""
    gain = 1.0 if is_output else 2.0
    return math.sqrt(gain / math.prod(shape[:-1]))


def init_layers(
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
        weights.append(initial_weight_scale(shape, i == last) * normals[offset : offset + size].reshape(shape))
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


def output_layer(h: jax.Array, weight: jax.Array, bias: jax.Array, padding: str = "SAME") -> jax.Array:
    """The last layer of a stack: one output channel, no activation, the channel axis dropped."""
    return _apply_layer(h, weight, bias, padding)[..., 0]


def apply_layers(
    h: jax.Array, weights: Sequence[jax.Array], biases: Sequence[jax.Array], padding: str = "SAME"
) -> jax.Array:
    """ReLU between layers, none after the last, whose single output channel is dropped."""
    for weight, bias in zip(weights[:-1], biases[:-1]):
        h = jax.nn.relu(_apply_layer(h, weight, bias, padding))
    return output_layer(h, weights[-1], biases[-1], padding)


def edge_pad(h: jax.Array, pad: int) -> jax.Array:
    """``h [B, H, W, C]`` padded by ``pad`` cells on each side, replicating the edge."""
    return jnp.pad(h, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")


def edge_pad_from(h: jax.Array, heights: jax.Array, widths: jax.Array, pad: int) -> jax.Array:
    """``h [B, H, W, C]`` padded by ``pad`` on each side as if map ``b`` ended at ``heights[b] × widths[b]``.

    Row ``i`` of the result is row ``clip(i − pad, 0, heights[b] − 1)`` of the map (and likewise for
    columns): the valid region's edge is replicated over the padding, whatever the padding held.
    """
    _, height, width, _ = h.shape
    rows = jnp.clip(jnp.arange(-pad, height + pad)[None, :], 0, heights[:, None] - 1)  # [B, H + 2p]
    cols = jnp.clip(jnp.arange(-pad, width + pad)[None, :], 0, widths[:, None] - 1)  # [B, W + 2p]
    return jax.vmap(lambda x, r, c: x[r][:, c])(h, rows, cols)


def conv_valid_batch(h: jax.Array, kernel: jax.Array) -> jax.Array:
    """XLA's ``'VALID'`` convolution of a batch ``h [B, H + k − 1, W + k − 1, C_in]`` with ``kernel [k, k, C_in, C_out]``."""
    return jax.lax.conv_general_dilated(
        h, kernel, window_strides=(1, 1), padding="VALID", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )


#: States per block when a per-state network runs on the CPU (:func:`apply_per_state`).
CPU_STATE_BLOCK = 1024


def apply_per_state(network: Any, features: jax.Array, block: int) -> jax.Array:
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
