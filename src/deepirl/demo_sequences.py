"""Demonstrations from sequences: ragged lists of ``(states, actions)`` pairs, and paths of grid cells.

The parsing behind ``Demonstrations.from_trajectories`` and ``Demonstrations.from_paths``
(:mod:`deepirl.demos`), which call into this module and document the rules. Each trajectory or
path is read step by step — state indices or, on a grid, ``(row, col)`` cells, and action
indices — and every error names the trajectory (or path) and the step.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from .errors import InputError
from .grid import GridMDP
from .validation import integer_indices, short_repr

if TYPE_CHECKING:  # the class is passed in (cls): demos imports this module, not the other way round
    from .demos import Demonstrations

__all__ = ["from_trajectories", "from_paths"]

#: Grid moves (drow, dcol) of GRID_ACTIONS, in index order.
_GRID_MOVES = ((0, 0), (1, 0), (0, 1), (-1, 0), (0, -1))


def _is_sequence(x: Any) -> bool:
    """A sized, indexable container of elements (not a string, a mapping or a 0-d array)."""
    if isinstance(x, (np.ndarray, jax.Array)):
        return x.ndim >= 1
    if isinstance(x, (str, bytes, Mapping)):
        return False
    return isinstance(x, (Sequence, range)) or (hasattr(x, "__len__") and hasattr(x, "__getitem__"))


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) or (
        isinstance(x, (np.ndarray, jax.Array)) and x.ndim == 0
    )


def _element_error(label: str, i: int, seq: Any, expected: str) -> InputError:
    """The error for the first element of trajectory/path ``i`` that is not what is ``expected``."""
    elements = list(seq)
    cells = [_is_sequence(e) for e in elements]
    for t, e in enumerate(elements):
        if cells[t]:
            if len(e) != 2 or not all(_is_number(v) for v in e):
                return InputError(f"{label} {i}, step {t}: expected {expected}, got {short_repr(e)}")
        elif not _is_number(e):
            return InputError(f"{label} {i}, step {t}: expected {expected}, got {short_repr(e)}")
    if len(set(cells)) > 1:
        t = cells.index(not cells[0])
        return InputError(
            f"{label} {i}, step {t}: mixes state indices and (row, col) cells; give every state of a "
            f"trajectory the same way (got {short_repr(elements[t])} after {short_repr(elements[0])})"
        )
    return InputError(f"{label} {i}: expected {expected} at every step, got {short_repr(seq)}")


def _step_namer(label: str, i: int):
    return lambda index: f"{label} {i}, step {index[-1] if index else 0}"


def _has_bool(seq: Any, nested: bool = False) -> int | None:
    """Step of the first Python/NumPy bool in a plain sequence (``np.asarray`` would make it 0/1).

    ``nested``: the elements are cells, whose entries are looked at.
    """
    if isinstance(seq, (np.ndarray, jax.Array)):
        return None
    types = set(map(type, itertools.chain.from_iterable(seq) if nested else seq))
    if bool not in types and np.bool_ not in types:
        return None
    for t, e in enumerate(seq):
        if isinstance(e, (bool, np.bool_)):
            return t
        if _is_sequence(e) and not isinstance(e, (np.ndarray, jax.Array)) and any(isinstance(v, (bool, np.bool_)) for v in e):
            return t
    return None


def _cells_to_states(label: str, i: int, cells: np.ndarray, grid: GridMDP) -> np.ndarray:
    """``[L, 2]`` (row, col) cells as state indices ``row * width + col``; off-grid cells are errors."""
    where = _step_namer(label, i)
    rows = integer_indices(cells[:, 0], True, "row", where, negative_ok=True)
    cols = integer_indices(cells[:, 1], True, "column", where, negative_ok=True)
    outside = (rows < 0) | (rows >= grid.height) | (cols < 0) | (cols >= grid.width)
    if outside.any():
        t = int(np.argmax(outside))
        raise InputError(
            f"{label} {i}, step {t}: cell ({rows[t]}, {cols[t]}) is outside the {grid.height} x {grid.width} grid "
            f"(rows 0..{grid.height - 1}, columns 0..{grid.width - 1}); a column past the edge does not wrap "
            "into the next row"
        )
    return rows * grid.width + cols


def _parse_states(label: str, i: int, seq: Any, grid: GridMDP | None) -> np.ndarray:
    """The states of trajectory ``i``: integer indices, or (row, col) cells when ``grid`` is given."""
    expected = "a state index (an integer) or a (row, col) cell" if grid is not None else "a state index (an integer)"
    if len(seq) == 0:
        return np.zeros((0,), np.int64)
    try:
        arr = np.asarray(seq)
    except (ValueError, TypeError):
        raise _element_error(label, i, seq, expected) from None
    if arr.dtype == object or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[1] != 2):
        raise _element_error(label, i, seq, expected)
    t = _has_bool(seq, nested=arr.ndim == 2)
    if t is not None:
        element = short_repr(list(seq)[t])
        if arr.ndim == 2:
            raise InputError(f"{label} {i}, step {t}: cell {element} holds a bool, not a row or column")
        raise InputError(f"{label} {i}, step {t}: state {element} is a bool, not a state index")
    if arr.ndim == 1:
        return integer_indices(arr, True, "state", _step_namer(label, i))
    if grid is None:
        raise InputError(
            f"{label} {i}: the states are (row, col) cells (step 0 is {short_repr(list(seq)[0])}); pass grid= "
            "(the GridMDP) to Demonstrations.from_trajectories to convert them to state indices "
            "row * width + col, or give state indices"
        )
    return _cells_to_states(label, i, arr, grid)


def _parse_actions(label: str, i: int, seq: Any) -> np.ndarray:
    if len(seq) == 0:
        return np.zeros((0,), np.int64)
    try:
        arr = np.asarray(seq)
    except (ValueError, TypeError):
        arr = np.asarray([None])
    if arr.dtype == object or arr.ndim != 1:
        for t, e in enumerate(seq):
            if not _is_number(e):
                raise InputError(f"{label} {i}, step {t}: expected an action index (an integer), got {short_repr(e)}")
        raise InputError(f"{label} {i}: expected a sequence of action indices (integers), got {short_repr(seq)}")
    t = _has_bool(seq)
    if t is not None:
        raise InputError(f"{label} {i}, step {t}: action {short_repr(list(seq)[t])} is a bool, not an action index")
    return integer_indices(arr, True, "action", _step_namer(label, i))


def _check_grid(grid: Any, method: str) -> GridMDP:
    if not isinstance(grid, GridMDP):
        raise InputError(f"{method}: grid must be a GridMDP (it gives height and width), got {type(grid).__name__}")
    return grid


def from_trajectories(cls: type[Demonstrations], trajectories: Sequence[Any], *, grid: GridMDP | None = None) -> Demonstrations:
    """The body of :meth:`Demonstrations.from_trajectories` (``cls``: the class it is called on)."""
    if grid is not None:
        grid = _check_grid(grid, "from_trajectories")
    if not _is_sequence(trajectories):
        raise InputError(f"trajectories must be a list of (states, actions) pairs, got {short_repr(trajectories)}")
    if len(trajectories) == 0:
        raise InputError("no trajectories given: demonstrations must hold at least one (state, action) pair")
    parsed = []
    for i, traj in enumerate(trajectories):
        if not _is_sequence(traj) or len(traj) != 2 or not all(_is_sequence(x) for x in traj):
            hint = ""
            if _is_sequence(traj) and len(traj) and all(_is_sequence(c) and len(c) == 2 for c in traj):
                hint = "; for a path of (row, col) cells without actions use Demonstrations.from_paths(grid, paths)"
            raise InputError(
                f"trajectory {i}: expected a (states, actions) pair of equal-length sequences, got {short_repr(traj)}{hint}"
            )
        s, a = traj
        if len(s) != len(a):
            raise InputError(f"trajectory {i} has {len(s)} states but {len(a)} actions")
        parsed.append((_parse_states("trajectory", i, s, grid), _parse_actions("trajectory", i, a)))
    lengths = np.asarray([len(s) for s, _ in parsed])
    width = int(lengths.max())
    states = np.zeros((len(parsed), width), np.int64)
    actions = np.zeros((len(parsed), width), np.int64)
    for i, (s, a) in enumerate(parsed):
        states[i, : len(s)] = s
        actions[i, : len(a)] = a
    return cls.from_lengths(states, actions, lengths)


def from_paths(cls: type[Demonstrations], grid: GridMDP, paths: Sequence[Any]) -> Demonstrations:
    """The body of :meth:`Demonstrations.from_paths` (``cls``: the class it is called on)."""
    grid = _check_grid(grid, "from_paths")
    if not _is_sequence(paths):
        raise InputError(f"paths must be a list of paths, each a sequence of (row, col) cells, got {short_repr(paths)}")
    if len(paths) == 0:
        raise InputError("no paths given: demonstrations must hold at least one (state, action) pair")
    trajectories = []
    for i, path in enumerate(paths):
        if not _is_sequence(path):
            raise InputError(f"path {i}: expected a sequence of (row, col) cells, got {short_repr(path)}")
        if len(path) < 2:
            raise InputError(
                f"path {i} has {len(path)} cell(s): a path needs at least 2, since its last cell only ends the "
                "final move and is not a (state, action) pair"
            )
        try:
            cells = np.asarray(path)
        except (ValueError, TypeError):
            cells = np.asarray([None])
        if cells.dtype == object or cells.ndim != 2 or cells.shape[1] != 2:
            for t, e in enumerate(path):
                if not (_is_sequence(e) and len(e) == 2 and all(_is_number(v) for v in e)):
                    raise InputError(f"path {i}, step {t}: expected a (row, col) cell, got {short_repr(e)}")
            raise InputError(f"path {i}: expected a sequence of (row, col) cells, got {short_repr(path)}")
        t = _has_bool(path, nested=True)
        if t is not None:
            raise InputError(f"path {i}, step {t}: cell {short_repr(list(path)[t])} holds a bool, not a row or column")
        states = _cells_to_states("path", i, cells, grid)
        rows, cols = np.divmod(states, grid.width)
        delta = np.stack([np.diff(rows), np.diff(cols)], axis=1)
        actions = np.full(len(delta), -1, np.int64)
        for a, move in enumerate(_GRID_MOVES):
            actions[(delta == move).all(axis=1)] = a
        if (actions < 0).any():
            t = int(np.argmax(actions < 0))
            raise InputError(
                f"path {i}, step {t}: cells ({rows[t]}, {cols[t]}) and ({rows[t + 1]}, {cols[t + 1]}) are not "
                "neighbours: each step of a path stays or moves to one of the 4 adjacent cells"
            )
        trajectories.append((states[:-1], actions))
    return cls.from_trajectories(trajectories)
