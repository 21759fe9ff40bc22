"""What a user's map looks like as a picture: a colour image when its features are one (named
``red``/``green``/``blue`` channels, or an image file's 3 or 4 channels), the terrain colours of
one-hot terrain channels, or else its channel 0 in grey (:func:`base_image`, the map panel of
:func:`deepirl.navigation.cost_figures.path_figure`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["rgb_image", "terrain_image", "base_image", "RGB_NAMES", "ALPHA_NAME"]

#: Channel names (compared without regard to case) that make a map's channels an image's colours.
RGB_NAMES = ("red", "green", "blue")
ALPHA_NAME = "alpha"


def _default_names(names: Sequence[str] | None, count: int) -> bool:
    """Whether ``names`` are no names or deepirl's defaults ``"channel 0"``, ... (what a map without
    ``channels.txt`` gets)."""
    return names is None or list(names) == [f"channel {k}" for k in range(count)]


def _unit(values: np.ndarray) -> np.ndarray:
    """``values`` in ``[0, 1]``: as they are when there, divided by 255 when in ``[0, 255]``, else
    stretched from their minimum to their maximum (0 when all equal)."""
    low, high = float(values.min()), float(values.max())
    if low >= 0.0 and high <= 1.0:
        return values
    if low >= 0.0 and high <= 255.0:
        return values / 255.0
    return (values - low) / (high - low) if high > low else np.zeros_like(values)


def rgb_image(features: Any, channel_names: Sequence[str] | None = None) -> np.ndarray | None:
    """The colour image ``float [H, W, 3]`` in ``[0, 1]`` that a map's features are, or None.

    The rule, in order:

    1. **Named colours**: channels named ``red``, ``green`` and ``blue`` (any case, anywhere among
       the channels, beside any others such as ``obstacle``) are the image; their values are taken as
       they are when in ``[0, 1]``, divided by 255 when in ``[0, 255]``, else stretched together from
       their minimum to their maximum. A channel named ``alpha`` is its opacity.
    2. **An image file's channels**: otherwise, 3 or 4 channels without names (or with deepirl's
       defaults ``"channel 0"``, ..., which a map without ``channels.txt`` gets) whose values all lie
       in ``[0, 1]`` are RGB or RGBA — what a PNG or JPEG map reads as (its bands scaled to ``[0, 1]``).

    An opacity is drawn over white, as an image viewer shows it. Any other map is not an image (None):
    a figure shows its channel 0 in grey.
    """
    array = np.asarray(features, dtype=np.float64)
    if array.ndim == 2:
        array = array[..., None]
    count = array.shape[2]
    names = None if channel_names is None else [str(name).lower() for name in channel_names]
    alpha = None
    if names is not None and all(colour in names for colour in RGB_NAMES):
        rgb = _unit(array[..., [names.index(colour) for colour in RGB_NAMES]])
        if ALPHA_NAME in names:
            alpha = _unit(array[..., names.index(ALPHA_NAME)])
    elif count in (3, 4) and _default_names(channel_names, count) and array.min() >= 0.0 and array.max() <= 1.0:
        rgb = array[..., :3]
        alpha = array[..., 3] if count == 4 else None
    else:
        return None
    if alpha is not None:
        rgb = rgb * alpha[..., None] + (1.0 - alpha[..., None])
    return rgb


def base_image(base: Any, shape: tuple[int, int], channel_names: Sequence[str] | None) -> tuple[np.ndarray, str, bool]:
    """``(image, title, is_rgb)`` for the map panel: a colour image (:func:`rgb_image`), or channel 0 of
    features in grey."""
    try:
        array = np.asarray(base, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"base must be an RGB image [H, W, 3] or features [H, W, C]: {error}") from None
    if array.ndim == 2:
        array = array[..., None]
    if array.ndim != 3 or array.shape[2] < 1:
        raise InputError(f"base must be an RGB image [H, W, 3] or features [H, W, C], got shape {array.shape}")
    if array.shape[:2] != tuple(shape):
        raise InputError(f"base must cover the cost map's {tuple(shape)} cells, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError("base holds non-finite values")
    if channel_names is not None and len(list(channel_names)) != array.shape[2]:
        raise InputError(f"channel_names must name all {array.shape[2]} channels of base, got {len(list(channel_names))}")
    rgb = rgb_image(array, channel_names)
    if rgb is not None:
        return rgb, "map", True
    title = "channel 0" if channel_names is None else str(list(channel_names)[0])
    return array[..., 0], title, False


def terrain_image(features: Any, colours: Sequence[Sequence[float]]) -> np.ndarray:
    """An RGB image ``float [H, W, 3]`` in ``[0, 1]`` of one-hot terrain channels.

    The first ``len(colours)`` channels of ``features`` (``[H, W, C]``) are the terrains; a cell is
    coloured as the first of them that is set (> 0.5), black when none is. ``colours`` is ``[K, 3]``:
    integers in ``0..255`` (as :data:`~deepirl.navigation.terrain.TERRAIN_COLOURS`) or floats in ``[0, 1]``.
    """
    palette = np.asarray(colours)
    if palette.ndim != 2 or palette.shape[1] != 3 or palette.shape[0] < 1:
        raise InputError(f"colours must be a non-empty [K, 3] list of RGB colours, got shape {palette.shape}")
    if np.issubdtype(palette.dtype, np.integer):
        if palette.min() < 0 or palette.max() > 255:
            raise InputError("colours given as integers must lie in 0..255")
        palette = palette.astype(np.float64) / 255.0
    elif np.issubdtype(palette.dtype, np.floating):
        if not np.all(np.isfinite(palette)) or palette.min() < 0.0 or palette.max() > 1.0:
            raise InputError("colours given as floats must lie in [0, 1] (or give integers 0..255)")
        palette = palette.astype(np.float64)
    else:
        raise InputError(f"colours must be numbers, got {palette.dtype}")
    try:
        features = np.asarray(features, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"features must be a numeric [H, W, C] map: {error}") from None
    count = palette.shape[0]
    if features.ndim != 3 or features.shape[2] < count:
        raise InputError(
            f"features must be an [H, W, C] map with at least the {count} terrain channels of colours, "
            f"got shape {features.shape}"
        )
    terrain = features[..., :count]
    if not np.all(np.isfinite(terrain)):
        raise InputError("features' terrain channels hold non-finite values")
    is_set = terrain > 0.5
    index = np.argmax(is_set, axis=-1)
    return np.where(is_set.any(axis=-1)[..., None], palette[index], 0.0)
