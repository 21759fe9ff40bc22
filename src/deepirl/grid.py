"""The grid MDP (SPEC §1): a ``height x width`` grid of row-major states ``s = row * width + col``,
the 5 actions of :data:`GRID_ACTIONS`, slip to the other moves, moves off the grid staying in place.

Its transition operators (:class:`deepirl.mdp.MDP`'s ``backup`` and ``push``) are evaluated as
stencils over shifted ``[height, width]`` arrays, never as a matrix: on the CPU much faster than the
tabular MDP's gathers. docs/conventions.md fixes the axes and the action order.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError
from .mdp import MDP, TabularMDP, check_mdp_fields, float_dtype, is_concrete, mdp_fields

__all__ = ["GridMDP", "grid_mdp", "GRID_ACTIONS"]

#: Grid action names in index order (the IRL toolkit's order: stay, y+1, x+1, y-1, x-1, y = row).
GRID_ACTIONS = ("stay", "down", "right", "up", "left")


# --- grid stencils -------------------------------------------------------------------------------
# Moves off the grid are clamped, so the successor of a move is a shifted copy of the grid whose
# edge row/column is repeated. ``_from_*`` read values at successors (backup); ``_add_*`` add mass
# moved to successors into a sum (push), the exact transposes.


def _take(x: jax.Array, start: int, stop: int | None, axis: int) -> jax.Array:
    return jax.lax.slice_in_dim(x, start, stop, axis=axis)


def _from_next(x: jax.Array, axis: int) -> jax.Array:  # value at index min(i + 1, n - 1)
    return jnp.concatenate([_take(x, 1, None, axis), _take(x, -1, None, axis)], axis=axis)


def _from_prev(x: jax.Array, axis: int) -> jax.Array:  # value at index max(i - 1, 0)
    return jnp.concatenate([_take(x, 0, 1, axis), _take(x, 0, -1, axis)], axis=axis)


def _add_into(total: jax.Array, part: jax.Array, start: int, axis: int) -> jax.Array:
    """``total`` with ``part`` added to its slice from ``start`` along ``axis``, updated in place.

    A push written as ``total[1:] += x[:-1]`` (XLA updates the slice in its buffer) rather than as
    the sum of shifted copies (concatenates, which XLA fuses into the sum as per-element selects):
    the visitation's push 1.8-2.6x faster from 32x32 to 1024x1024 (one core).
    """
    current = jax.lax.dynamic_slice_in_dim(total, start, part.shape[axis], axis=axis)
    return jax.lax.dynamic_update_slice_in_dim(total, current + part, start, axis=axis)


def _add_next(total: jax.Array, x: jax.Array, axis: int) -> jax.Array:  # mass at i moves to min(i + 1, n - 1)
    n = x.shape[axis]
    if n == 1:
        return total + x
    total = _add_into(total, _take(x, 0, n - 1, axis), 1, axis)
    return _add_into(total, _take(x, n - 1, n, axis), n - 1, axis)  # the edge keeps its own


def _add_prev(total: jax.Array, x: jax.Array, axis: int) -> jax.Array:  # mass at i moves to max(i - 1, 0)
    if x.shape[axis] == 1:
        return total + x
    total = _add_into(total, _take(x, 1, None, axis), 0, axis)
    return _add_into(total, _take(x, 0, 1, axis), 0, axis)  # the edge keeps its own


def _grid_backup_moves(v: jax.Array) -> tuple[jax.Array, ...]:
    """Values at the intended successor of each grid action, in GRID_ACTIONS order."""
    return (v, _from_next(v, 0), _from_next(v, 1), _from_prev(v, 0), _from_prev(v, 1))


def _grid_push_moves(w: Sequence[jax.Array]) -> jax.Array:
    """Sum of the mass ``w[a]`` moved by the intended move of each action ``a``."""
    stay, down, right, up, left = w
    total = _add_next(stay, down, 0)
    total = _add_next(total, right, 1)
    total = _add_prev(total, up, 0)
    return _add_prev(total, left, 1)


class GridMDP(MDP):
    """A ``height x width`` grid with the 5 actions of :data:`GRID_ACTIONS` (SPEC §1).

    The intended move happens with probability ``determinism``; each of the 4 other moves (stay
    included) with probability ``(1 - determinism) / 4``; moves off the grid stay in place. The
    transition operators are evaluated as stencils on ``[height, width]`` arrays, never as a matrix.
    """

    height: int = eqx.field(static=True)
    width: int = eqx.field(static=True)
    determinism: jax.Array

    def __init__(
        self,
        height: int,
        width: int,
        *,
        determinism: float = 0.7,
        discount: float = 0.9,
        start: Any | None = None,
        terminal: Any | None = None,
    ):
        if int(height) < 1 or int(width) < 1:
            raise InputError(f"grid must be at least 1 x 1, got height={height}, width={width}")
        self.height = int(height)
        self.width = int(width)
        num_states = self.height * self.width
        self.determinism = jnp.asarray(determinism, float_dtype())
        self.discount, self.start, self.terminal = mdp_fields(num_states, discount, start, terminal)
        if is_concrete(self.determinism, self.discount, self.start, self.terminal):
            d = float(self.determinism)
            if not np.isfinite(d) or not 0.0 <= d <= 1.0:
                raise InputError(f"determinism must lie in [0, 1], got {d}")
            check_mdp_fields(self)

    @property
    def num_states(self) -> int:
        return self.height * self.width

    @property
    def num_actions(self) -> int:
        return len(GRID_ACTIONS)

    def _mix(self, dtype: Any) -> tuple[jax.Array, jax.Array]:
        """(weight of the intended move beyond the uniform share, uniform share of every move)."""
        slip = (1.0 - self.determinism.astype(dtype)) / 4.0
        return self.determinism.astype(dtype) - slip, slip

    def backup(self, v: jax.Array) -> tuple[jax.Array, ...]:
        # P(.|s,a) = (d - e) [intended] + e [each of the 5 moves], e = (1 - d) / 4.
        grid = v.reshape(self.height, self.width)
        moves = _grid_backup_moves(grid)
        own, slip = self._mix(v.dtype)
        shared = slip * (moves[0] + moves[1] + moves[2] + moves[3] + moves[4])
        return tuple((own * m + shared).reshape(-1) for m in moves)

    def push(self, weights: Sequence[jax.Array]) -> jax.Array:
        grids = [w.reshape(self.height, self.width) for w in weights]
        own, slip = self._mix(grids[0].dtype)
        shared = slip * (grids[0] + grids[1] + grids[2] + grids[3] + grids[4])
        return _grid_push_moves([own * g + shared for g in grids]).reshape(-1)

    def move_probabilities(self, policy: jax.Array) -> tuple[jax.Array, ...]:
        """Probability that each move of :data:`GRID_ACTIONS` happens under ``policy [S, A]``: ``A`` planes ``[H, W]``.

        Move ``k`` happens from ``s`` with ``(d - e) π(k|s) + e Σ_a π(a|s)``, ``e = (1 - d) / 4``
        (:meth:`_mix`). The sum is kept rather than taken as 1, so a push through these planes is the
        same linear map as :meth:`push` of ``π(a|·) d`` for any weights, to rounding.
        """
        planes = policy.T.reshape(self.num_actions, self.height, self.width)  # contiguous, to shift
        own, slip = self._mix(policy.dtype)
        shared = slip * functools.reduce(jnp.add, list(planes))
        return tuple(own * p + shared for p in planes)

    def policy_push(self, policy: jax.Array) -> Callable[[jax.Array], jax.Array]:
        # The slip is mixed into the policy once, not into the masses every sweep: push() of
        # π(a|·) d adds the slip share e Σ_a π(a|·) d to each action's mass before shifting it, and
        # XLA fuses that 5-term sum into every piece of every shift, so a sweep re-read all 5 policy
        # columns per piece. Here a sweep reads d and the 5 move planes, elementwise over the
        # [H, W] planes (1024x1024, one core: 25 ms a sweep before, 4.4 ms with the move planes,
        # 2.9 ms with the in-place push of _add_into as well).
        moves = self.move_probabilities(policy)
        shape = (self.height, self.width)

        def push(d: jax.Array) -> jax.Array:
            grid = d.reshape(shape)
            return _grid_push_moves([m * grid for m in moves]).reshape(-1)

        return push

    def successor_table(self) -> np.ndarray:
        """Intended successor of each (state, action) as an int array ``[S, A]``."""
        rows, cols = np.divmod(np.arange(self.num_states), self.width)
        targets = [
            (rows, cols),
            (np.minimum(rows + 1, self.height - 1), cols),
            (rows, np.minimum(cols + 1, self.width - 1)),
            (np.maximum(rows - 1, 0), cols),
            (rows, np.maximum(cols - 1, 0)),
        ]
        return np.stack([r * self.width + c for r, c in targets], axis=1)

    def transitions(self, states: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        # Successor k is the intended cell of action k (as in to_tabular), from the coordinates.
        states, actions = jnp.asarray(states), jnp.asarray(actions)
        rows, cols = jnp.divmod(states, self.width)
        last_row, last_col = self.height - 1, self.width - 1
        successors = jnp.stack(
            [
                states,
                jnp.minimum(rows + 1, last_row) * self.width + cols,
                rows * self.width + jnp.minimum(cols + 1, last_col),
                jnp.maximum(rows - 1, 0) * self.width + cols,
                rows * self.width + jnp.maximum(cols - 1, 0),
            ],
            axis=-1,
        )
        slip = (1.0 - self.determinism) / 4.0
        intended = actions[..., None] == jnp.arange(self.num_actions)
        return successors, jnp.where(intended, self.determinism, slip).astype(float_dtype())

    def to_tabular(self) -> TabularMDP:
        """The same grid as successor lists; traceable (usable under ``jit`` and ``vmap``)."""
        intended = self.successor_table()  # [S, A], static: depends only on the shape
        num_actions = self.num_actions
        slip = (1.0 - self.determinism) / 4.0
        # Successor k of (s, a) is the intended cell of action k; its probability is d if k == a.
        successors = np.broadcast_to(intended[:, None, :], (self.num_states, num_actions, num_actions))
        probs = jnp.where(jnp.eye(num_actions, dtype=bool)[None], self.determinism, slip)
        probs = jnp.broadcast_to(probs, successors.shape)
        return TabularMDP(
            np.ascontiguousarray(successors),
            probs,
            discount=self.discount,
            start=self.start,
            terminal=self.terminal,
        )


def grid_mdp(
    height: int,
    width: int,
    *,
    determinism: float = 0.7,
    discount: float = 0.9,
    start: Any | None = None,
    terminal: Any | None = None,
) -> GridMDP:
    """A ``height x width`` grid world (SPEC §1); defaults are the benchmarks' d = 0.7, γ = 0.9.

    States are row-major, ``s = row * width + col``; actions follow :data:`GRID_ACTIONS`.

    Args:
        height: the number of rows, at least 1.
        width: the number of columns, at least 1.
        determinism: the probability in ``[0, 1]`` of the intended move; each other move has ``(1 - d) / 4``.
        discount: γ in ``[0, 1)``; 1 is allowed only with terminal states.
        start: the start distribution ``[S]`` (non-negative, summing to 1 within 1e-6); None: uniform.
        terminal: which states are terminal, booleans ``[S]``; None: none.

    Returns:
        The :class:`~deepirl.grid.GridMDP`.

    Raises:
        InputError: a size below 1, or (when the values are concrete) a determinism, discount or start
            distribution out of range, or a ``start`` or ``terminal`` that is not ``[S]``.
    """
    return GridMDP(height, width, determinism=determinism, discount=discount, start=start, terminal=terminal)
