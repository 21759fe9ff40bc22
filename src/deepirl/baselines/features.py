"""The baselines' feature inputs: a world's features as ``[S, D]``, and the constant column.

:func:`as_state_features` is the check every baseline's fit runs on its ``features`` argument;
:func:`design_matrix` appends the constant-1 column that linear MaxEnt's ``r = F w`` and NPB-FIRL's
atomic features use.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..mdp import MDP, is_concrete
from ..grid import GridMDP
from ..planning.common import working_dtype

__all__ = ["as_state_features", "design_matrix"]


def as_state_features(mdp: MDP, features: Any) -> jax.Array:
    """``features`` as ``[S, D]`` for ``mdp``; a grid also takes its ``[H, W, D]`` map."""
    features = jnp.asarray(features)
    if not jnp.issubdtype(features.dtype, jnp.floating):
        features = features.astype(working_dtype(mdp))
    if features.ndim == 3:
        grid = (mdp.height, mdp.width) if isinstance(mdp, GridMDP) else None
        if features.shape[:2] != grid:
            where = f"the grid's ({grid[0]}, {grid[1]}, D)" if grid else "[S, D] for a non-grid MDP"
            raise InputError(f"features must be {where}, got shape {tuple(features.shape)}")
        features = features.reshape(-1, features.shape[-1])
    if features.ndim != 2 or features.shape[0] != mdp.num_states:
        raise InputError(
            f"features must have shape ({mdp.num_states}, D) = [S, D] (or [H, W, D] on a grid), "
            f"got {tuple(features.shape)}"
        )
    if features.shape[1] == 0:
        raise InputError("features have depth D = 0: at least one feature is needed")
    if is_concrete(features):
        bad = ~np.isfinite(np.asarray(features))
        if bad.any():
            s, k = np.argwhere(bad)[0]
            raise InputError(f"feature {k} of state {s} is {np.asarray(features)[s, k]}: features must be finite")
    return features


def design_matrix(features: jax.Array, constant_feature: bool) -> jax.Array:
    """``[S, D] → [S, D + 1]`` with a constant-1 last column, or ``[S, D]`` unchanged."""
    if not constant_feature:
        return features
    return jnp.concatenate([features, jnp.ones((features.shape[0], 1), features.dtype)], axis=1)
