"""A demonstrated path on a user's map: its cells, their checks, and the repairs a reader may make.

Consecutive cells of a path must be neighbours under the connectivity (:mod:`deepirl.planning.goal.grid_moves`).
``fill_gaps`` fills a gap with a Bresenham-style walk along the straight line (valid under 4- or
8-connectivity); ``drop_repeats`` drops a cell equal to the one before it. Repeats are dropped before
gaps are filled, and each repair is counted (:func:`zero_repairs`, :attr:`deepirl.navigation.Dataset.repairs`).
A :class:`DemoPath` holds a read-only copy of its cells, and its equality ignores ``line`` (where the
path came from, not what it is).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import plural
from ..planning.goal.grid_moves import check_connectivity, moves

__all__ = ["DemoPath", "fill_line", "check_cells", "neighbour_steps", "zero_repairs"]


_REPAIR_KEYS = ("gaps_filled", "cells_added", "repeats_dropped")


def zero_repairs() -> dict[str, int]:
    """The counts of repairs a reader makes to paths (gaps filled, cells added, repeats dropped), all 0."""
    return {key: 0 for key in _REPAIR_KEYS}


@dataclass(frozen=True, eq=False)
class DemoPath:
    """One demonstrated path: the cells ``(row, col)`` it visits on map ``map``, start first, goal last.

    ``name`` is the path's id in paths.csv (as text); ``line`` the paths.csv line of its first cell
    (the header is line 1), or None for a path built from Python. Equality ignores ``line``.
    """

    name: str
    map: str
    cells: np.ndarray
    line: int | None = None

    def __post_init__(self):
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.shape[1] != 2 or cells.dtype.kind not in "iu":
            raise InputError(
                f"path {self.name!r}: cells must be integers of shape [n, 2] (row, col), "
                f"got {cells.dtype} of shape {list(cells.shape)}"
            )
        cells = np.array(cells, dtype=np.int64, copy=True)
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "map", str(self.map))

    @property
    def start(self) -> tuple[int, int]:
        """The first cell ``(row, col)``."""
        return int(self.cells[0, 0]), int(self.cells[0, 1])

    @property
    def goal(self) -> tuple[int, int]:
        """The last cell ``(row, col)``."""
        return int(self.cells[-1, 0]), int(self.cells[-1, 1])

    @property
    def num_moves(self) -> int:
        """The number of moves: one less than the number of cells."""
        return int(self.cells.shape[0]) - 1

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DemoPath):
            return NotImplemented
        return self.name == other.name and self.map == other.map and np.array_equal(self.cells, other.cells)

    __hash__ = None  # type: ignore[assignment]


def fill_line(a: tuple[int, int], b: tuple[int, int], connectivity: int) -> np.ndarray:
    """The cells of a walk from ``a`` to ``b`` along the straight line between them, ``a`` and ``b`` included.

    Consecutive cells are neighbours under ``connectivity``: with 8 the walk is Bresenham's line
    (``max(|d_row|, |d_col|)`` moves), with 4 it steps one axis at a time, choosing the step that stays
    closest to the line (``|d_row| + |d_col|`` moves). Returns int64 ``[n, 2]``.
    """
    connectivity = check_connectivity(connectivity)
    r, c = int(a[0]), int(a[1])
    r1, c1 = int(b[0]), int(b[1])
    dr, dc = abs(r1 - r), abs(c1 - c)
    sr, sc = (1 if r1 > r else -1), (1 if c1 > c else -1)
    out = [(r, c)]
    if connectivity == 8:
        err = dc - dr
        while (r, c) != (r1, c1):
            e2 = 2 * err
            if e2 > -dr:
                err -= dr
                c += sc
            if e2 < dc:
                err += dc
                r += sr
            out.append((r, c))
    else:
        ir = ic = 0  # steps taken along each axis
        while ir < dr or ic < dc:
            # Step along the column axis when its next half-step lies earlier on the line.
            if ir == dr or (ic < dc and (1 + 2 * ic) * dr < (1 + 2 * ir) * dc):
                ic += 1
                c += sc
            else:
                ir += 1
                r += sr
            out.append((r, c))
    return np.asarray(out, dtype=np.int64)


def neighbour_steps(connectivity: int) -> set[tuple[int, int]]:
    """The ``(drow, dcol)`` of one move under ``connectivity``: what consecutive cells of a path may differ by."""
    return set(moves(connectivity))


def check_cells(
    name: str,
    map_name: str,
    cells: np.ndarray,
    shape: tuple[int, int],
    *,
    connectivity: int,
    fill_gaps: bool,
    drop_repeats: bool,
    repairs: dict[str, int],
    lines: np.ndarray | None,
    source: str,
) -> np.ndarray:
    """The path's cells, checked (and repaired as asked); ``repairs`` is updated in place.

    ``lines`` holds the paths.csv line of each cell, or None for cells from Python (then a cell is
    named by its index). ``source`` names where the path came from (``"paths.csv"`` or ``"path"``).
    """

    def at(i: int) -> str:
        if lines is None:
            return f"path {name!r} cell {i}"
        return f"{source} line {int(lines[i])} (path {name!r})"

    def at_step(i: int) -> str:  # the move from cell i - 1 to cell i
        if lines is None:
            return f"path {name!r} step {i} (cells {i - 1} and {i})"
        return f"{source} lines {int(lines[i - 1])}-{int(lines[i])}: path {name!r} step {i}"

    height, width = shape
    n = cells.shape[0]
    if n < 2:
        raise InputError(
            f"{at(0)}: path {name!r} has only one cell; a path needs a start and a goal at least one move apart"
        )
    off = (cells[:, 0] < 0) | (cells[:, 0] >= height) | (cells[:, 1] < 0) | (cells[:, 1] >= width)
    if off.any():
        i = int(np.argmax(off))
        raise InputError(
            f"{at(i)}: cell (row {int(cells[i, 0])}, col {int(cells[i, 1])}) is off map {map_name!r}, "
            f"which is {height}\u00d7{width} (rows 0-{height - 1}, cols 0-{width - 1})"
        )
    repeat = np.all(cells[1:] == cells[:-1], axis=1)
    if repeat.any():
        if not drop_repeats:
            i = int(np.argmax(repeat)) + 1
            raise InputError(
                f"{at_step(i)} repeats cell ({int(cells[i, 0])}, {int(cells[i, 1])}) (no move); "
                "every step must move to a neighbouring cell: remove the repeat, or pass --drop-repeats "
                "(drop_repeats=True) to drop repeated cells"
            )
        keep = np.concatenate([[True], ~repeat])
        repairs["repeats_dropped"] += int(repeat.sum())
        cells = cells[keep]
        if lines is not None:
            lines = lines[keep]
        if cells.shape[0] < 2:
            raise InputError(
                f"{at(0)}: path {name!r} has only one cell after dropping "
                f"{plural(int(repeat.sum()), 'repeated cell')}; "
                "a path needs a start and a goal at least one move apart"
            )
    steps = cells[1:] - cells[:-1]
    allowed = neighbour_steps(connectivity)
    bad = np.array([(int(d[0]), int(d[1])) not in allowed for d in steps], dtype=bool)
    if bad.any():
        if not fill_gaps:
            i = int(np.argmax(bad)) + 1
            a, b = cells[i - 1], cells[i]
            raise InputError(
                f"{at_step(i)} goes from cell ({int(a[0])}, {int(a[1])}) to ({int(b[0])}, {int(b[1])}), "
                f"which are not neighbours under {connectivity}-connectivity; add the cells between them, "
                "or pass --fill-gaps (fill_gaps=True) to fill the straight line between them"
            )
        pieces = [cells[:1]]
        for i in range(1, cells.shape[0]):
            if bad[i - 1]:
                walk = fill_line(tuple(cells[i - 1]), tuple(cells[i]), connectivity)
                pieces.append(walk[1:])
                repairs["gaps_filled"] += 1
                repairs["cells_added"] += walk.shape[0] - 2
            else:
                pieces.append(cells[i : i + 1])
        cells = np.concatenate(pieces, axis=0)
    return cells
