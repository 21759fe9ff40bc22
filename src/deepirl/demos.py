"""Demonstrations: trajectories of (state, action) pairs, padded to a common length with a mask.

Builders, from the strictest to the most convenient:

* ``Demonstrations(states, actions, mask)`` — integer arrays ``[N, T]`` (a float dtype is refused);
* :meth:`Demonstrations.from_lengths` — padded ``[N, T]`` arrays and a length per trajectory;
* :meth:`Demonstrations.from_trajectories` — a list of ``(states, actions)`` pairs; with ``grid=``
  the states may be ``(row, col)`` cells;
* :meth:`Demonstrations.from_paths` — on a grid, a list of paths of cells, the actions inferred;
* :meth:`Demonstrations.from_pairs` — independent ``(state, action)`` pairs with no order.

The builders accept integers and integer-valued numbers (``2.0``) and refuse anything else —
``1.5``, NaN, a negative value, a bool, a string — naming the trajectory and the step, never
truncating. :meth:`Demonstrations.validate` checks the pairs against an MDP: indices in range, no
action in a terminal state, and every recorded move possible under the MDP's dynamics.

The parsing of sequences behind :meth:`~Demonstrations.from_trajectories` and
:meth:`~Demonstrations.from_paths` (ragged lists, cells, paths) lives in :mod:`deepirl.demo_sequences`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import demo_sequences
from .errors import InputError
from .mdp import MDP, TabularMDP, is_concrete
from .grid import GRID_ACTIONS, GridMDP
from .validation import INDEX_MAX, integer_indices, short_repr

__all__ = ["Demonstrations"]


# --- parsing helpers -----------------------------------------------------------------------------


def _as_array(x: Any, name: str) -> Any:
    """``x`` as a NumPy array (JAX arrays and tracers pass through), refusing ragged input clearly."""
    if isinstance(x, jax.Array):
        return x
    try:
        return np.asarray(x)
    except (ValueError, TypeError):
        raise InputError(
            f"{name} must be a rectangular [N, T] array, got ragged or mixed input {short_repr(x)}; for "
            "trajectories of different lengths use Demonstrations.from_trajectories or from_lengths"
        ) from None




# --- dynamics --------------------------------------------------------------------------------------


def _grid_transitions_numpy(mdp: GridMDP, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`GridMDP.transitions` in NumPy (successor ``k`` is the intended cell of action ``k``).

    The same successors and probabilities without compiling anything for a new shape; the tests
    check it against ``GridMDP.transitions``.
    """
    successors = mdp.successor_table()[states]  # [..., A]: row k is the intended cell of action k
    determinism = np.asarray(mdp.determinism)
    slip = (1.0 - determinism) / 4.0
    intended = actions[..., None] == np.arange(mdp.num_actions)
    return successors, np.where(intended, determinism, slip)


@eqx.filter_jit
def _transitions_jax(mdp: MDP, states: jax.Array, actions: jax.Array, successors: jax.Array) -> jax.Array:
    found, probs = mdp.transitions(states, actions)
    return jnp.sum(jnp.where(found == successors[..., None], probs, 0), axis=-1)


def _move_probabilities(mdp: MDP, states: np.ndarray, actions: np.ndarray, successors: np.ndarray) -> np.ndarray:
    """``P(successors | states, actions)`` elementwise, summing a successor listed more than once.

    Uses ``mdp.transitions``; for the two built-in kinds (when a subclass does not redefine their
    dynamics) the same rows are read in NumPy, which needs no compilation for a new shape.
    """
    kind = type(mdp)
    if isinstance(mdp, TabularMDP) and kind.transitions is TabularMDP.transitions and kind.to_tabular is TabularMDP.to_tabular:
        # P(s'|s, a) = sum_k probs[s, a, k] [successors[s, a, k] == s'] (TabularMDP's definition).
        found = np.asarray(mdp.successors)[states, actions]
        probs = np.asarray(mdp.probs)[states, actions]
    elif isinstance(mdp, GridMDP) and kind.transitions is GridMDP.transitions:
        found, probs = _grid_transitions_numpy(mdp, states, actions)
    else:
        as_int = lambda x: jnp.asarray(x, jnp.int32)
        return np.asarray(_transitions_jax(mdp, as_int(states), as_int(actions), as_int(successors)))
    return np.where(found == successors[..., None], probs, 0).sum(axis=-1)


def _cell(s: int, width: int) -> tuple[int, int]:
    row, col = divmod(int(s), width)
    return row, col


class Demonstrations(eqx.Module):
    """``N`` trajectories of length up to ``T``: ``states [N, T]``, ``actions [N, T]``, ``mask [N, T]``.

    ``actions[i, t]`` is the action taken in ``states[i, t]``; ``mask[i, t]`` says whether the pair
    is part of trajectory ``i`` (padding is ``False``). Unequal lengths are given by ``mask`` or, in
    :meth:`from_lengths` / :meth:`from_trajectories`, by lengths. The statistics use the pairs only,
    so a mask may also leave gaps (an unobserved step): only moves between two consecutive in-mask
    steps are checked against the dynamics. Construction checks shapes, dtypes (integers) and signs;
    :meth:`validate` checks indices and moves against an MDP.

    Args:
        states: state indices ``[N, T]``, an integer dtype (stored as int32); in-mask entries in ``0..2**31-1``.
        actions: the action taken in each state, integers of the same shape and range.
        mask: booleans ``[N, T]``, True where the pair belongs to its trajectory; None: all True.
            Entries outside the mask are padding and are not checked.

    Raises:
        InputError: a shape other than ``[N, T]`` (or unequal shapes), ragged input, a non-integer
            ``states`` / ``actions`` dtype, a non-boolean ``mask``, or (when concrete) an in-mask index
            that is negative or too large for int32.
    """

    states: jax.Array
    actions: jax.Array
    mask: jax.Array

    def __init__(self, states: Any, actions: Any, mask: Any | None = None):
        states = _as_array(states, "states")
        actions = _as_array(actions, "actions")
        if states.ndim != 2:
            raise InputError(f"states must have shape [N, T], got {tuple(states.shape)}")
        if actions.shape != states.shape:
            raise InputError(f"actions must have the shape of states {tuple(states.shape)}, got {tuple(actions.shape)}")
        for name, x in (("states", states), ("actions", actions)):
            if not jnp.issubdtype(x.dtype, jnp.integer):
                raise InputError(f"{name} must be integers, got dtype {x.dtype}")
        mask = np.ones(states.shape, bool) if mask is None else _as_array(mask, "mask")
        if mask.shape != states.shape:
            raise InputError(f"mask must have the shape of states {tuple(states.shape)}, got {tuple(mask.shape)}")
        if mask.dtype != bool:
            raise InputError(f"mask must be boolean, got dtype {mask.dtype}")
        if is_concrete(states, actions, mask):
            # Before the cast to int32, which would wrap 2**32 + 1 to 1.
            self._check_range(np.asarray(states), np.asarray(actions), np.asarray(mask))
        self.states = jnp.asarray(states).astype(jnp.int32)
        self.actions = jnp.asarray(actions).astype(jnp.int32)
        self.mask = jnp.asarray(mask)

    @staticmethod
    def _check_range(states: np.ndarray, actions: np.ndarray, m: np.ndarray) -> None:
        for name, x in (("state", states), ("action", actions)):
            for bad, why in (((x < 0) & m, "is negative"), ((x > INDEX_MAX) & m, f"is too large (indices are int32, at most {INDEX_MAX})")):
                if bad.any():
                    i, t = np.argwhere(bad)[0]
                    raise InputError(f"trajectory {i}, step {t}: {name} {x[i, t]} {why}")

    @classmethod
    def from_lengths(cls, states: Any, actions: Any, lengths: Any) -> "Demonstrations":
        """Padded ``[N, T]`` arrays whose trajectory ``i`` is its first ``lengths[i]`` steps.

        Values within the lengths must be integers or integer-valued numbers (``2.0``); anything
        else (``1.5``, NaN, negative, a bool) is an error naming the trajectory and step. Padding is
        ignored, whatever it holds (NaN included).
        """
        states = _as_array(states, "states")
        actions = _as_array(actions, "actions")
        lengths = _as_array(lengths, "lengths")
        if states.ndim != 2 or lengths.shape != states.shape[:1]:
            raise InputError(f"lengths must have shape [N] = ({states.shape[0] if states.ndim else '?'},), got {lengths.shape}")
        if actions.shape != states.shape:
            raise InputError(f"actions must have the shape of states {tuple(states.shape)}, got {tuple(actions.shape)}")
        lengths = integer_indices(lengths, True, "length", lambda index: f"trajectory {index[0]}", negative_ok=True)
        if np.any(lengths < 0) or np.any(lengths > states.shape[1]):
            i = int(np.argmax((lengths < 0) | (lengths > states.shape[1])))
            raise InputError(f"trajectory {i} has length {lengths[i]}, outside 0..{states.shape[1]}")
        mask = np.arange(states.shape[1])[None, :] < lengths[:, None]
        where = lambda index: f"trajectory {index[0]}, step {index[1]}"
        states = integer_indices(np.asarray(states), mask, "state", where)
        actions = integer_indices(np.asarray(actions), mask, "action", where)
        return cls(states, actions, mask)

    @classmethod
    def from_trajectories(cls, trajectories: Sequence[Any], *, grid: GridMDP | None = None) -> "Demonstrations":
        """From a list of ``(states, actions)`` pairs of equal-length sequences, one per trajectory.

        ``states[t]`` is a state index and ``actions[t]`` the action taken there (integers, or
        integer-valued numbers such as ``2.0``; ``1.5``, NaN, negative values and bools are errors
        naming the trajectory and step). With ``grid`` (a :class:`~deepirl.grid.GridMDP`) a trajectory's
        states may instead be ``(row, col)`` cells, converted to ``s = row * width + col`` after
        checking ``0 <= row < height`` and ``0 <= col < width``: a column past the edge is an error,
        never a wrap into the next row. Without ``grid``, cells are an error that says to pass it.
        Trajectories may differ in length (padded, masked); an empty one holds no pair.

        For example, ``from_trajectories([([(0, 0), (0, 1), (1, 1)], [2, 1, 0])], grid=grid)`` is the
        trajectory of states ``0, 1, width + 1`` with actions right, down, stay.
        """
        return demo_sequences.from_trajectories(cls, trajectories, grid=grid)

    @classmethod
    def from_paths(cls, grid: GridMDP, paths: Sequence[Any]) -> "Demonstrations":
        """From paths on ``grid``: each a sequence of ``(row, col)`` cells visited in order.

        The action of step ``t`` is the grid action (:data:`~deepirl.grid.GRID_ACTIONS`) whose intended
        move goes from cell ``t`` to cell ``t + 1``: *stay* if they are equal, else *down*, *right*,
        *up* or *left*; cells that are not 4-connected neighbours are an error naming the path and
        step. The last cell of a path has no action and is not a pair: a path of ``L`` cells gives a
        trajectory of ``L - 1`` pairs, so it needs at least 2 cells (its last cell may be terminal).
        Cells outside the grid are errors, never wrapped into the next row. Trajectory ``i`` of the
        result is path ``i``.
        """
        return demo_sequences.from_paths(cls, grid, paths)

    @classmethod
    def from_pairs(cls, states: Any, actions: Any) -> "Demonstrations":
        """Independent ``(state, action)`` pairs with no order: pair ``k`` is trajectory ``k``, one step.

        For statistics of a bag of pairs (``μ_D`` and the MaxEnt gradient depend only on the pairs):
        as no pair follows another, no move is checked against the dynamics. ``states`` and
        ``actions`` have one shape (any; flattened in C order); values as in :meth:`from_lengths`.
        """
        states = _as_array(states, "states")
        actions = _as_array(actions, "actions")
        if actions.shape != states.shape:
            raise InputError(f"actions must have the shape of states {tuple(states.shape)}, got {tuple(actions.shape)}")
        states = np.asarray(states).reshape(-1, 1)
        actions = np.asarray(actions).reshape(-1, 1)
        if states.shape[0] == 0:
            raise InputError("no pairs given: demonstrations must hold at least one (state, action) pair")
        return cls.from_lengths(states, actions, np.ones(states.shape[0], np.int64))

    @property
    def num_trajectories(self) -> int:
        return self.states.shape[0]

    @property
    def num_pairs(self) -> jax.Array:
        return jnp.sum(self.mask)

    def validate(self, mdp: MDP) -> None:
        """Raise :class:`~deepirl.InputError` unless the demonstrations are possible under ``mdp``.

        Checks that every pair is in range and not in a terminal state, and that every move between
        two consecutive in-mask steps has ``P(states[i, t + 1] | states[i, t], actions[i, t]) > 0``
        under ``mdp.transitions`` (a move of probability 0 is impossible for the demonstrator). Also
        rejects demonstrations with no pairs at all. Skipped under tracing.
        """
        if not is_concrete(self.states, self.actions, self.mask, mdp):
            return
        m = np.asarray(self.mask)
        if not m.any():
            raise InputError("demonstrations are empty: no (state, action) pair is marked in the mask")
        states, actions = np.asarray(self.states), np.asarray(self.actions)
        for name, x, size in (("state", states, mdp.num_states), ("action", actions, mdp.num_actions)):
            bad = (x >= size) & m
            if bad.any():
                i, t = np.argwhere(bad)[0]
                raise InputError(f"trajectory {i}, step {t}: {name} {x[i, t]} is outside 0..{size - 1}")
        terminal = np.asarray(mdp.terminal)
        bad = terminal[np.where(m, states, 0)] & m
        if bad.any():
            i, t = np.argwhere(bad)[0]
            raise InputError(f"trajectory {i}, step {t}: state {states[i, t]} is terminal, where no action is taken")
        self._check_dynamics(mdp, states, actions, m)

    @staticmethod
    def _check_dynamics(mdp: MDP, states: np.ndarray, actions: np.ndarray, m: np.ndarray) -> None:
        """Every move between consecutive in-mask steps has probability > 0 (successors summed)."""
        if states.shape[1] < 2:
            return
        moves = m[:, :-1] & m[:, 1:]
        if not moves.any():
            return
        # Steps that are not moves ask for (0, 0), always in range.
        here = np.where(moves, states[:, :-1], 0)
        taken = np.where(moves, actions[:, :-1], 0)
        there = np.where(moves, states[:, 1:], 0)
        bad = moves & ~(_move_probabilities(mdp, here, taken, there) > 0)
        if not bad.any():
            return
        i, t = (int(j) for j in np.argwhere(bad)[0])
        s, a, s2 = int(states[i, t]), int(actions[i, t]), int(states[i, t + 1])
        count = int(bad.sum())
        more = f" ({count} impossible moves in all)" if count > 1 else ""
        if isinstance(mdp, GridMDP):
            (r, c), (r2, c2) = _cell(s, mdp.width), _cell(s2, mdp.width)
            why = ""
            if abs(r2 - r) + abs(c2 - c) > 1:
                why = "; the cells are not neighbours"
                if r2 == r + 1 and c == mdp.width - 1 and c2 == 0:
                    why += " (a step past the last column does not wrap into the next row)"
            elif float(mdp.determinism) == 1.0:
                why = "; with determinism 1 only the intended move happens"
            raise InputError(
                f"trajectory {i}, step {t}: the move from cell ({r}, {c}) (state {s}) to cell ({r2}, {c2}) (state {s2}, "
                f"step {t + 1}) with action {a} ({GRID_ACTIONS[a]}) is impossible under the MDP's dynamics "
                f"(probability 0){why}{more}"
            )
        raise InputError(
            f"trajectory {i}, step {t}: the move from state {s} to state {s2} (step {t + 1}) with action {a} is "
            f"impossible under the MDP's dynamics: P({s2} | {s}, {a}) = 0{more}"
        )

    def state_action_counts(self, num_states: int, num_actions: int, dtype: Any = None) -> jax.Array:
        """Empirical counts ``μ_D(s, a) [S, A]``: how often each pair occurs (undiscounted)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        flat = self.states * num_actions + self.actions
        counts = jnp.zeros((num_states * num_actions,), dtype).at[flat.ravel()].add(
            self.mask.ravel().astype(dtype), mode="drop"
        )
        return counts.reshape(num_states, num_actions)

    def state_counts(self, num_states: int, dtype: Any = None) -> jax.Array:
        """Empirical state counts ``μ_D(s) [S]`` (undiscounted)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return jnp.zeros((num_states,), dtype).at[self.states.ravel()].add(
            self.mask.ravel().astype(dtype), mode="drop"
        )
