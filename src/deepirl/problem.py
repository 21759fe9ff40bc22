"""What every IRL method learns from: an MDP, per-state features and demonstrations (:class:`Problem`)."""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .demos import Demonstrations
from .errors import InputError
from .mdp import MDP, is_concrete, float_dtype
from .grid import GridMDP

__all__ = ["Problem"]


class Problem(eqx.Module):
    """What every IRL method learns from: an MDP, per-state features and demonstrations.

    ``features`` is ``[S, D]`` (one row per state, in state order) or a map ``[H, W, D]``. On a
    :class:`~deepirl.grid.GridMDP` a map must have the grid's shape exactly, ``(height, width, D)``: a
    transposed ``[W, H, D]`` array is refused even though it has as many cells. On other MDPs a map
    is read row-major (``H * W = S``). Integer and boolean features are converted to the float dtype
    (:func:`deepirl.mdp.float_dtype`); non-finite features are refused, naming the first bad entry.

    Args:
        mdp: the MDP (a :class:`~deepirl.grid.GridMDP` or :class:`~deepirl.TabularMDP`).
        features: real features ``[S, D]`` or a map ``[H, W, D]``, ``D >= 1``, stored as given (not reshaped).
        demos: the :class:`~deepirl.Demonstrations`, checked by ``demos.validate(mdp)``.

    Raises:
        InputError: features of the wrong shape, dtype or values, or demonstrations impossible under ``mdp``
            (an index out of range, an action in a terminal state, a move of probability 0, no pairs).
    """

    mdp: MDP
    features: jax.Array
    demos: Demonstrations

    def __init__(self, mdp: MDP, features: Any, demos: Demonstrations):
        features = _checked_features(mdp, features)
        demos.validate(mdp)
        self.mdp, self.features, self.demos = mdp, features, demos

    @property
    def feature_depth(self) -> int:
        return self.features.shape[-1]


def _checked_features(mdp: MDP, features: Any) -> jax.Array:
    """``features`` as a float array of a shape that fits ``mdp`` (see :class:`Problem`)."""
    if not isinstance(features, jax.Array):
        try:
            features = np.asarray(features)
        except (TypeError, ValueError) as error:  # ragged nested lists and the like
            raise InputError(f"features must be a rectangular array of real numbers: {error}") from None
    if not (np.issubdtype(features.dtype, np.floating) or np.issubdtype(features.dtype, np.integer)
            or features.dtype == np.bool_):
        raise InputError(f"features must be real numbers, got dtype {features.dtype}")
    features = jnp.asarray(features)
    if not jnp.issubdtype(features.dtype, jnp.floating):
        features = features.astype(float_dtype())
    if features.ndim not in (2, 3) or features.shape[-1] < 1:
        raise InputError(f"features must be [S, D] or [H, W, D] with D >= 1, got shape {tuple(features.shape)}")
    if features.ndim == 3 and isinstance(mdp, GridMDP) and features.shape[:2] != (mdp.height, mdp.width):
        hint = " (transposed? maps are [H, W, D])" if features.shape[:2] == (mdp.width, mdp.height) else ""
        raise InputError(
            f"features are a map of {features.shape[0]} x {features.shape[1]} cells but the grid is "
            f"{mdp.height} x {mdp.width} (height x width){hint}"
        )
    states = math.prod(features.shape[:-1])
    if states != mdp.num_states:
        raise InputError(f"features describe {states} states but the MDP has {mdp.num_states}")
    if is_concrete(features):
        bad = ~np.isfinite(np.asarray(features))
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            where = f"cell (row {index[0]}, col {index[1]}), channel {index[2]}" if len(index) == 3 else (
                f"state {index[0]}, channel {index[1]}")
            raise InputError(f"features are {np.asarray(features)[index]} at {where}: features must be finite")
    return features
