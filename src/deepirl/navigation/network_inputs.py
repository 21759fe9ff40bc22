"""What a cost network is given: the per-channel statistics that standardise its inputs
(:func:`channel_statistics`, over the training maps' valid cells) and maps padded to a batch's size
by edge replication (:func:`pad_map`, with the mask of the map's own cells). Why edge replication and
why the mask: :mod:`deepirl.navigation.network`, "Padded batches".
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..mdp import float_dtype
from ..rewards import DEFAULT_MIN_STD

__all__ = ["channel_statistics", "pad_map"]


def channel_statistics(maps: Any, valid: Any = None, *, min_std: float = DEFAULT_MIN_STD) -> tuple[jax.Array, jax.Array]:
    """Per-channel ``(mean, std)`` over the valid cells of all ``maps`` (a list of ``[H, W, C]``, sizes may differ).

    ``valid`` is None (every cell counts) or one bool mask ``[H, W]`` (or None) per map. Computed in
    float64 and returned in :func:`~deepirl.mdp.float_dtype`. A std at or below ``min_std`` (a
    channel constant over the training cells) becomes 1, so that channel is centred, not divided by 0.
    """
    if isinstance(maps, (np.ndarray, jax.Array)) and np.ndim(maps) == 4:
        maps = list(maps)
    maps = list(maps)
    if not maps:
        raise InputError("channel_statistics needs at least one map")
    masks = [None] * len(maps) if valid is None else list(valid)
    if len(masks) != len(maps):
        raise InputError(f"channel_statistics got {len(maps)} maps but {len(masks)} valid masks")
    # Accumulated map by map (Chan et al.'s pairwise update of count, mean and squared deviations), so
    # that memory stays that of one map: concatenating every valid cell in float64 took 1.4 GB on
    # 2,500 maps of 64×64×6.
    count, mean, squares = 0, None, None
    channels = None
    for index, (features, mask) in enumerate(zip(maps, masks)):
        features = np.asarray(features, dtype=np.float64)
        if features.ndim != 3:
            raise InputError(f"map {index}: expected features [H, W, C], got shape {features.shape}")
        if channels is None:
            channels = features.shape[-1]
            mean, squares = np.zeros(channels), np.zeros(channels)
        elif features.shape[-1] != channels:
            raise InputError(f"map {index} has {features.shape[-1]} channels, map 0 has {channels}")
        if mask is None:
            chosen = features.reshape(-1, channels)
        else:
            mask = np.asarray(mask)
            if mask.shape != features.shape[:2] or mask.dtype != np.bool_:
                raise InputError(
                    f"map {index}: valid must be a bool mask of shape {features.shape[:2]}, "
                    f"got {mask.dtype} of shape {mask.shape}"
                )
            chosen = features[mask]
        if not np.all(np.isfinite(chosen)):
            raise InputError(f"map {index}: features are not finite on its valid cells")
        n = chosen.shape[0]
        if n == 0:
            continue
        map_mean = chosen.mean(axis=0)
        map_squares = np.sum(np.square(chosen - map_mean), axis=0)
        total = count + n
        delta = map_mean - mean
        mean = mean + delta * (n / total)
        squares = squares + map_squares + np.square(delta) * (count * n / total)
        count = total
    if count == 0:
        raise InputError("channel_statistics: the maps have no valid cell")
    std = np.sqrt(squares / count)
    std = np.where(std > min_std, std, 1.0)
    return jnp.asarray(mean, float_dtype()), jnp.asarray(std, float_dtype())


def pad_map(features: Any, height: int, width: int) -> tuple[jax.Array, jax.Array]:
    """``features [H, W, C]`` padded to ``[height, width, C]`` at the bottom and right by edge replication.

    Returns ``(padded, valid)`` with ``valid [height, width]`` True on the original ``[:H, :W]``. Pass
    both to a cost network (stacked with other maps into a batch): its costs on the valid region are
    those of the unpadded map.
    """
    features = jnp.asarray(features)
    if features.ndim != 3:
        raise InputError(f"pad_map expects features [H, W, C], got shape {tuple(features.shape)}")
    rows, cols = int(features.shape[0]), int(features.shape[1])
    if rows == 0 or cols == 0:
        raise InputError(f"pad_map: the map has no cells (shape {tuple(features.shape)})")
    if height < rows or width < cols:
        raise InputError(f"pad_map: cannot pad a {rows}×{cols} map to a smaller {height}×{width}")
    padded = jnp.pad(features, ((0, height - rows), (0, width - cols), (0, 0)), mode="edge")
    valid = (jnp.arange(height)[:, None] < rows) & (jnp.arange(width)[None, :] < cols)
    return padded, valid
