"""The moves of the grid maps' goal-conditioned model (the own-data navigation model): a cell's 8 (or 4) neighbours, one step each, no staying.

Conventions (docs/own-data.md): a map is ``[H, W, C]``, a cell is ``(row, col)`` with row 0 the top
row; move ``k`` takes cell ``(r, c)`` to ``(r + dr, c + dc)`` for ``(dr, dc) = moves(connectivity)[k]``.
A move that would leave the map, or enter a cell outside the map's valid region (the padding of a
smaller map in a batch), does not exist: it is not a move that stays in place.
"""

from __future__ import annotations

from ...errors import InputError

__all__ = ["CONNECTIVITIES", "MOVES_8", "moves", "check_connectivity", "are_neighbours"]

#: Up, down, left, right, then the diagonals up-left, up-right, down-left, down-right; the first
#: four are the moves of 4-connectivity.
MOVES_8: tuple[tuple[int, int], ...] = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
CONNECTIVITIES = (4, 8)


def check_connectivity(connectivity: int) -> int:
    """``connectivity`` if it is 4 or 8; an :class:`~deepirl.InputError` otherwise."""
    if isinstance(connectivity, bool) or connectivity not in CONNECTIVITIES:
        raise InputError(f"connectivity must be 4 or 8 (neighbouring cells a move reaches), got {connectivity!r}")
    return int(connectivity)


def moves(connectivity: int) -> tuple[tuple[int, int], ...]:
    """The ``(d_row, d_col)`` of each move under ``connectivity`` (4 or 8), in :data:`MOVES_8`'s order."""
    return MOVES_8[: check_connectivity(connectivity)]


def are_neighbours(a: tuple[int, int], b: tuple[int, int], connectivity: int) -> bool:
    """Whether one move takes cell ``a`` to cell ``b``."""
    return (int(b[0]) - int(a[0]), int(b[1]) - int(a[1])) in moves(connectivity)
