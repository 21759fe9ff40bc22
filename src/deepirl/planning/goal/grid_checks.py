"""The checks of a goal-conditioned solve's inputs: a map's reward and mask, a cell on it, the solve's
settings and its start. Each returns the value normalised or raises :class:`~deepirl.errors.InputError`
naming what is wrong; the checks of values run only where the values are concrete, so every function
that calls them can be traced, jitted and vmapped.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ...errors import InputError

__all__ = ["check_map", "check_cell", "check_solve_settings", "check_start"]


def _concrete(x):
    """``x`` as a NumPy array when it is concrete, ``None`` when it is traced."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - other abstract values
        return None


def _float_reward(reward):
    reward = jnp.asarray(reward)
    if not jnp.issubdtype(reward.dtype, jnp.floating):
        reward = reward.astype(jnp.result_type(float))
    if reward.ndim != 2:
        raise InputError(f"reward must be a [H, W] array of the map's cells, got shape {tuple(reward.shape)}")
    return reward


def check_map(reward, valid):
    """``(reward, valid)`` checked: a float ``[H, W]`` reward and a bool mask of its shape."""
    reward = _float_reward(reward)
    valid = jnp.asarray(valid)
    if tuple(valid.shape) != tuple(reward.shape):
        raise InputError(f"valid must have the reward's shape {tuple(reward.shape)}, got {tuple(valid.shape)}")
    if valid.dtype != jnp.bool_:
        v = _concrete(valid)
        if v is not None and not np.all((v == 0) | (v == 1)):
            raise InputError(f"valid must be a bool mask (or 0/1), got dtype {valid.dtype} with other values")
        valid = valid.astype(bool)
    return reward, valid


def check_cell(cell, valid, what: str):
    """``cell`` as an int ``[2]`` (row, col) inside the map and valid; :class:`InputError` naming ``what``."""
    cell = jnp.asarray(cell)
    if tuple(cell.shape) != (2,):
        raise InputError(f"{what} must be a (row, col) pair of shape [2], got shape {tuple(cell.shape)}")
    if not jnp.issubdtype(cell.dtype, jnp.integer):
        c = _concrete(cell)
        if c is not None and not np.all(c == np.round(c)):
            raise InputError(f"{what} must be integer (row, col), got {c.tolist()}")
        cell = cell.astype(jnp.int32)
    c = _concrete(cell)
    v = _concrete(valid)
    if c is not None:
        h, w = valid.shape
        r, col = int(c[0]), int(c[1])
        if not (0 <= r < h and 0 <= col < w):
            raise InputError(f"{what} {(r, col)} is outside the {h}x{w} map")
        if v is not None and not bool(v[r, col]):
            raise InputError(f"{what} {(r, col)} is not a valid cell of the map (valid is False there)")
    return cell


def check_solve_settings(discount, tol, max_iter, tol_name="tol"):
    """``(discount, tol, max_iter)`` as numbers, checked: ``0 < discount <= 1``, ``tol > 0``, ``max_iter >= 1``."""
    d = float(discount)
    if not (0.0 < d <= 1.0):
        raise InputError(f"discount must be in (0, 1], got {discount!r}")
    t = float(tol)
    if not (t > 0.0):
        raise InputError(f"{tol_name} must be positive, got {tol!r}")
    if isinstance(max_iter, bool) or int(max_iter) != max_iter or int(max_iter) < 1:
        raise InputError(f"max_iter must be a positive integer, got {max_iter!r}")
    return d, t, int(max_iter)


def check_start(start, reward, discount):
    """``start`` in the reward's dtype, checked: a ``[H, W]`` array, and only for ``discount < 1`` (the
    raise to it is sound for a contraction only: module doc)."""
    if start is None:
        return None
    if float(discount) == 1.0:
        raise InputError("start (the wandering values) needs a discount below 1; at discount 1 solves start cold")
    start = jnp.asarray(start, reward.dtype)
    if start.shape != reward.shape:
        raise InputError(f"start must have the reward's shape {tuple(reward.shape)}, got {tuple(start.shape)}")
    return start
