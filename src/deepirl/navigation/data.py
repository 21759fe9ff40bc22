"""Users' own maps and demonstrated paths: the on-disk format, its readers and writer, and the same from Python.

The format (users and other tools write it; docs/own-data.md)::

    DATA/
      maps/NAME.npy    float [H, W, C]: the C feature channels of one map ([H, W] is one channel);
                       maps may differ in H and W, not in C
      maps/NAME.npz    the same, under the key "features"
      maps/NAME.png    8-bit grey / RGB / RGBA image: its bands scaled to [0, 1] are the channels
      maps/NAME.tif    GeoTIFF (also .tiff): its bands are the channels (needs rasterio: deepirl[geo])
      paths.csv        header ``path,map,row,col``: one line per visited cell, in visiting order; ``map``
                       is a file name in maps/ without its extension; row 0 is the top row; a path's
                       first cell is its start and its last cell its goal. For GeoTIFF maps the header
                       ``path,map,x,y`` is accepted too: coordinates in the map's CRS, converted to cells
                       with the raster's transform (``~transform * (x, y) -> (col, row)``, floored).
      channels.txt     optional: one name per channel

Choices made here:

* A path's lines must be consecutive in paths.csv; a path whose lines are interleaved with another
  path's is refused (it is almost always two paths given the same id by mistake).
* Consecutive cells of a path must be neighbours under the connectivity
  (:mod:`deepirl.navigation.moves`). ``fill_gaps`` fills a gap with a Bresenham-style walk along the
  straight line (valid under 4- or 8-connectivity); ``drop_repeats`` drops a cell equal to the one
  before it. Repeats are dropped before gaps are filled. Each repair is counted in
  :attr:`Dataset.repairs`.
* Features become float32, or stay float64 when given as float64; strings, complex numbers, dates
  and objects are refused, as are NaN and infinities (and a GeoTIFF's nodata value).
* Arrays held by :class:`DemoPath` and :class:`Dataset` are read-only copies.
* Equality of :class:`DemoPath` ignores ``line``; equality of :class:`Dataset` ignores ``repairs``
  (both record where the data came from, not what it is).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed
from .maps import GEO_SUFFIXES, MAP_SUFFIXES, as_features, load_map, map_transform, xy_to_cell
from .moves import check_connectivity, moves

__all__ = [
    "DemoPath",
    "Dataset",
    "dataset_from_arrays",
    "load_dataset",
    "write_dataset",
    "fill_line",
]

_HEADER_ROWCOL = ("path", "map", "row", "col")
_HEADER_XY = ("path", "map", "x", "y")
_REPAIR_KEYS = ("gaps_filled", "cells_added", "repeats_dropped")


def _zero_repairs() -> dict[str, int]:
    return {key: 0 for key in _REPAIR_KEYS}


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


# ----------------------------------------------------------------------------------------------------
# Paths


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


def _neighbour_steps(connectivity: int) -> set[tuple[int, int]]:
    return set(moves(connectivity))


def _check_cells(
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
                f"{_plural(int(repeat.sum()), 'repeated cell')}; "
                "a path needs a start and a goal at least one move apart"
            )
    steps = cells[1:] - cells[:-1]
    allowed = _neighbour_steps(connectivity)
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


# ----------------------------------------------------------------------------------------------------
# Dataset


def _check_name(name: Any, what: str) -> str:
    if not isinstance(name, str):
        raise InputError(f"{what} names must be text, got {name!r}")
    if not name or name != name.strip() or name in (".", "..") or any(ch in name for ch in "/\\\0\n\r"):
        raise InputError(
            f"{what} name {name!r} cannot be used: it must be non-empty text without path separators, "
            "line breaks or leading/trailing spaces"
        )
    return name


@dataclass(frozen=True, eq=False, repr=False)
class Dataset:
    """Maps (features ``[H, W, C]``, the same C for all) and the paths demonstrated on them.

    ``channels`` names the C channels (``"channel 0"``, ... when not given); ``connectivity`` (4 or 8)
    is the moves the paths were checked under; ``repairs`` counts the repairs made while loading or
    building the data (``gaps_filled``, ``cells_added``, ``repeats_dropped``); a dataset taken from
    another by :meth:`select_maps` or :meth:`split` keeps the counts of the one it came from.
    Equality ignores ``repairs``.
    """

    maps: dict[str, np.ndarray]
    paths: tuple[DemoPath, ...] = ()
    channels: tuple[str, ...] = ()
    connectivity: int = 8
    repairs: dict[str, int] = field(default_factory=_zero_repairs)

    def __post_init__(self):
        connectivity = check_connectivity(self.connectivity)
        maps: dict[str, np.ndarray] = {}
        first: str | None = None
        for name, features in dict(self.maps).items():
            _check_name(name, "map")
            arr = features
            held = (
                isinstance(arr, np.ndarray) and not arr.flags.writeable and arr.ndim == 3
                and arr.dtype in (np.float32, np.float64)
            )
            if not held:  # read-only float [H, W, C] arrays were checked when first taken in
                arr = as_features(features, f"map {name!r}")
            if first is not None and arr.shape[2] != maps[first].shape[2]:
                raise InputError(
                    f"map {name!r} has {_plural(arr.shape[2], 'channel')} but map {first!r} has "
                    f"{maps[first].shape[2]}; all maps need the same channels"
                )
            first = first or name
            maps[name] = arr
        channels = tuple(self.channels)
        if not channels and first is not None:
            channels = tuple(f"channel {k}" for k in range(maps[first].shape[2]))
        if first is not None and len(channels) != maps[first].shape[2]:
            raise InputError(
                f"{_plural(len(channels), 'channel name')} given for maps with "
                f"{_plural(maps[first].shape[2], 'channel')}"
            )
        for k, c in enumerate(channels):
            if not isinstance(c, str) or not c.strip() or c != c.strip() or "\n" in c or "\r" in c:
                raise InputError(
                    f"channel {k}: channel names must be non-empty text without line breaks or "
                    f"leading/trailing spaces, got {c!r}"
                )
        if len(set(channels)) != len(channels):
            raise InputError(f"channel names must differ, got {list(channels)}")
        paths = tuple(self.paths)
        seen: set[str] = set()
        allowed = _neighbour_steps(connectivity)
        for p in paths:
            if not isinstance(p, DemoPath):
                raise InputError(f"paths must be DemoPath, got {type(p).__name__}")
            if p.name in seen:
                raise InputError(f"two paths are named {p.name!r}; path names must differ")
            seen.add(p.name)
            if p.map not in maps:
                raise InputError(f"path {p.name!r} is on map {p.map!r}, which is not one of the maps ({listed(maps)})")
            h, w = maps[p.map].shape[:2]
            cells = p.cells
            if (
                cells.shape[0] < 2
                or cells.min(initial=0) < 0
                or (cells[:, 0] >= h).any()
                or (cells[:, 1] >= w).any()
                or any((int(d[0]), int(d[1])) not in allowed for d in cells[1:] - cells[:-1])
            ):
                # Names the exact problem (one cell, off the map, repeat, gap).
                _check_cells(
                    p.name, p.map, cells, (h, w), connectivity=connectivity, fill_gaps=False,
                    drop_repeats=False, repairs=_zero_repairs(), lines=None, source="path",
                )
        repairs = _zero_repairs()
        repairs.update({k: int(v) for k, v in dict(self.repairs).items()})
        object.__setattr__(self, "maps", maps)
        object.__setattr__(self, "paths", paths)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "connectivity", connectivity)
        object.__setattr__(self, "repairs", repairs)

    @property
    def num_channels(self) -> int:
        """C, the number of feature channels of every map."""
        return len(self.channels)

    def paths_on(self, map_name: str) -> tuple[DemoPath, ...]:
        """The paths demonstrated on map ``map_name``, in order."""
        if map_name not in self.maps:
            raise InputError(f"no map {map_name!r} (maps: {listed(self.maps)})")
        return tuple(p for p in self.paths if p.map == map_name)

    def select_maps(self, names: Iterable[str]) -> Dataset:
        """The dataset of maps ``names`` (in that order) and the paths on them."""
        if isinstance(names, str):
            names = [names]
        chosen = list(dict.fromkeys(names))
        unknown = [n for n in chosen if n not in self.maps]
        if unknown:
            raise InputError(f"no map {listed(unknown)} in this dataset (maps: {listed(self.maps)})")
        keep = set(chosen)
        return Dataset(
            maps={n: self.maps[n] for n in chosen},
            paths=tuple(p for p in self.paths if p.map in keep),
            channels=self.channels,
            connectivity=self.connectivity,
            repairs=dict(self.repairs),
        )

    def split(self, val_fraction: float, seed: int = 0) -> tuple[Dataset, Dataset]:
        """``(train, val)``: ``val`` holds out a random ``val_fraction`` of the maps, whole, with their paths.

        With ``val_fraction > 0`` each side gets at least one map (``round(val_fraction * maps)``,
        clipped), which needs at least two maps; ``val_fraction == 0`` gives ``(self, empty)``. The
        choice is drawn with ``numpy.random.default_rng(seed)``, so a seed gives the same split.
        """
        try:
            fraction = float(val_fraction)
        except (TypeError, ValueError):
            raise InputError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}") from None
        if not (0.0 <= fraction < 1.0):
            raise InputError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
        names = list(self.maps)
        if fraction == 0.0:
            return self, self.select_maps([])
        if len(names) < 2:
            raise InputError(
                f"a validation split holds out whole maps and needs at least 2 maps; this dataset has "
                f"{len(names)}: set val_fraction to 0 or add maps"
            )
        num_val = min(max(int(round(fraction * len(names))), 1), len(names) - 1)
        held = set(np.random.default_rng(seed).permutation(len(names))[:num_val].tolist())
        train = [n for i, n in enumerate(names) if i not in held]
        val = [n for i, n in enumerate(names) if i in held]
        return self.select_maps(train), self.select_maps(val)

    def summary(self) -> str:
        """One line, e.g. ``"12 maps (20x30 to 64x64, 3 channels), 40 paths, 812 moves"``."""
        shapes = [a.shape[:2] for a in self.maps.values()]
        inside = []
        if shapes:
            small = min(shapes, key=lambda s: (s[0] * s[1], s))
            large = max(shapes, key=lambda s: (s[0] * s[1], s))
            size = f"{small[0]}x{small[1]}"
            if large != small:
                size += f" to {large[0]}x{large[1]}"
            inside.append(size)
        inside.append(_plural(self.num_channels, "channel"))
        moves_total = sum(p.num_moves for p in self.paths)
        return (
            f"{_plural(len(self.maps), 'map')} ({', '.join(inside)}), "
            f"{_plural(len(self.paths), 'path')}, {_plural(moves_total, 'move')}"
        )

    def __repr__(self) -> str:
        return f"Dataset({self.summary()}, connectivity={self.connectivity})"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Dataset):
            return NotImplemented
        return (
            list(self.maps) == list(other.maps)
            and all(
                a.shape == b.shape and np.array_equal(a, b) for a, b in zip(self.maps.values(), other.maps.values())
            )
            and self.paths == other.paths
            and self.channels == other.channels
            and self.connectivity == other.connectivity
        )

    __hash__ = None  # type: ignore[assignment]


def _python_cells(name: str, cells: Any) -> np.ndarray:
    try:
        arr = np.asarray(cells)
    except Exception as exc:
        raise InputError(f"path {name!r}: cells are not an array ({exc})") from None
    if arr.size == 0:
        raise InputError(f"path {name!r} has no cells; a path needs a start and a goal at least one move apart")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InputError(f"path {name!r}: cells must have shape [n, 2] (row, col), got {list(arr.shape)}")
    if arr.dtype.kind not in "iu":
        raise InputError(f"path {name!r}: cells must be integers (row, col), got {arr.dtype}")
    return arr.astype(np.int64)


def dataset_from_arrays(
    maps: Mapping[str, Any],
    paths: Iterable[tuple[str, Any]] | Mapping[str, tuple[str, Any]],
    *,
    channels: Iterable[str] | None = None,
    connectivity: int = 8,
    fill_gaps: bool = False,
    drop_repeats: bool = False,
) -> Dataset:
    """The :class:`Dataset` of in-memory maps and paths, checked and repaired as :func:`load_dataset` does.

    ``maps`` maps names to features ``[H, W, C]`` (or ``[H, W]``); ``paths`` is an iterable of
    ``(map_name, cells)`` (named ``"0"``, ``"1"``, ...) or a mapping ``name -> (map_name, cells)``;
    ``cells`` are integer ``(row, col)`` ``[n, 2]``, start first, goal last.
    """
    connectivity = check_connectivity(connectivity)
    if not isinstance(maps, Mapping) or not maps:
        raise InputError("maps must be a non-empty mapping of map name -> features [H, W, C]")
    checked: dict[str, np.ndarray] = {}
    for name, features in maps.items():
        _check_name(name, "map")
        checked[name] = as_features(features, f"map {name!r}")
    if isinstance(paths, Mapping):
        items = [(str(k), v) for k, v in paths.items()]
        if len({k for k, _ in items}) != len(items):
            raise InputError("two paths have the same name once written as text; path names must differ")
    else:
        items = [(str(i), v) for i, v in enumerate(paths)]
    for name, _ in items:
        if not name or name != name.strip() or "\n" in name or "\r" in name:
            raise InputError(
                f"path name {name!r} cannot be used: it must be non-empty text without line breaks "
                "or leading/trailing spaces"
            )
    repairs = _zero_repairs()
    built = []
    for name, entry in items:
        try:
            map_name, cells = entry
        except (TypeError, ValueError):
            raise InputError(f"path {name!r}: expected (map_name, cells), got {type(entry).__name__}") from None
        if map_name not in checked:
            raise InputError(f"path {name!r} is on map {map_name!r}, which is not one of the maps ({listed(checked)})")
        arr = _python_cells(name, cells)
        arr = _check_cells(
            name, map_name, arr, checked[map_name].shape[:2], connectivity=connectivity,
            fill_gaps=fill_gaps, drop_repeats=drop_repeats, repairs=repairs, lines=None, source="path",
        )
        built.append(DemoPath(name=name, map=map_name, cells=arr, line=None))
    return Dataset(
        maps=checked,
        paths=tuple(built),
        channels=tuple(channels) if channels is not None else (),
        connectivity=connectivity,
        repairs=repairs,
    )


# ----------------------------------------------------------------------------------------------------
# Reading and writing directories


def _map_files(maps_dir: Path) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for entry in sorted(maps_dir.iterdir()):
        if not entry.is_file() or entry.suffix.lower() not in MAP_SUFFIXES:
            continue
        name = entry.stem
        if name in found:
            raise InputError(
                f"{found[name]} and {entry}: two map files are named {name!r}; paths.csv names maps "
                "without their extension, so keep one of them"
            )
        found[name] = entry
    if not found:
        raise InputError(f"{maps_dir}: no map files ({', '.join(MAP_SUFFIXES)})")
    return found


def _read_channels(path: Path, num_channels: int) -> tuple[str, ...]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    lines = [line.strip() for line in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    for i, name in enumerate(lines, start=1):
        if not name:
            raise InputError(f"{path} line {i}: empty channel name")
        if name in lines[: i - 1]:
            raise InputError(f"{path} line {i}: channel name {name!r} appears twice")
    if len(lines) != num_channels:
        raise InputError(
            f"{path}: {_plural(len(lines), 'channel name')} for maps with {_plural(num_channels, 'channel')}; "
            "give one name a line, one for each channel"
        )
    return tuple(lines)


def _read_paths_csv(path: Path, map_files: dict[str, Path], maps: dict[str, np.ndarray]):
    """``[(name, map, cells, lines)]`` from paths.csv, each path's cells with their line numbers."""
    try:
        handle = open(path, newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    groups: list[list[Any]] = []  # [name, map, [cells], [lines]]
    finished: dict[str, int] = {}  # path name -> line of its last cell, for paths already closed
    transforms: dict[str, Any] = {}
    with handle:
        reader = csv.reader(handle)
        try:
            header = next(reader, None)
            if header is None:
                raise InputError(f"{path}: the file is empty; its first line must be the header path,map,row,col")
            fields = tuple(h.strip().lower() for h in header)
            if fields not in (_HEADER_ROWCOL, _HEADER_XY):
                raise InputError(
                    f"{path} line 1: header is {','.join(header)!r}; it must be path,map,row,col "
                    "(or path,map,x,y for GeoTIFF maps)"
                )
            use_xy = fields == _HEADER_XY
            for row in reader:
                line = reader.line_num
                if not row or all(not v.strip() for v in row):
                    continue
                at = f"{path} line {line}"
                if len(row) != 4:
                    raise InputError(f"{at}: expected 4 values ({','.join(fields)}), got {len(row)}")
                name, map_name, a, b = (v.strip() for v in row)
                if not name:
                    raise InputError(f"{at}: empty path id")
                if map_name not in map_files:
                    hint = ""
                    stem = Path(map_name).stem
                    if Path(map_name).suffix.lower() in MAP_SUFFIXES and stem in map_files:
                        hint = f"; write the map's name without its extension ({stem!r})"
                    raise InputError(
                        f"{at}: map {map_name!r} is not in {path.parent / 'maps'} (known maps: {listed(map_files)}){hint}"
                    )
                if use_xy:
                    if map_files[map_name].suffix.lower() not in GEO_SUFFIXES:
                        raise InputError(
                            f"{at}: x, y coordinates need a GeoTIFF map, but map {map_name!r} is "
                            f"{map_files[map_name].name}; give its cells with the header path,map,row,col"
                        )
                    try:
                        x, y = float(a), float(b)
                    except ValueError:
                        raise InputError(f"{at}: x and y must be numbers, got {a!r} and {b!r}") from None
                    if not (math.isfinite(x) and math.isfinite(y)):
                        raise InputError(f"{at}: x and y must be finite, got {a!r} and {b!r}")
                    if map_name not in transforms:
                        transforms[map_name] = map_transform(map_files[map_name])
                    r, c = xy_to_cell(transforms[map_name], x, y)
                    h, w = maps[map_name].shape[:2]
                    if not (0 <= r < h and 0 <= c < w):
                        raise InputError(
                            f"{at}: point (x {a}, y {b}) falls in cell (row {r}, col {c}), off map {map_name!r}, "
                            f"which is {h}\u00d7{w} (rows 0-{h - 1}, cols 0-{w - 1})"
                        )
                else:
                    try:
                        r, c = int(a), int(b)
                    except ValueError:
                        raise InputError(f"{at}: row and col must be integers, got {a!r} and {b!r}") from None
                if groups and groups[-1][0] == name:
                    current = groups[-1]
                    if current[1] != map_name:
                        raise InputError(
                            f"{at}: path {name!r} is on map {current[1]!r} (from line {current[3][0]}) "
                            f"but this line puts it on {map_name!r}; a path stays on one map"
                        )
                else:
                    if groups:
                        finished[groups[-1][0]] = groups[-1][3][-1]
                    if name in finished:
                        raise InputError(
                            f"{at}: path {name!r} continues here, but its lines stopped at line "
                            f"{finished[name]}; a path's lines must be consecutive in paths.csv "
                            "(give different paths different ids)"
                        )
                    current = [name, map_name, [], []]
                    groups.append(current)
                current[2].append((r, c))
                current[3].append(line)
        except csv.Error as exc:
            raise InputError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not UTF-8 text ({exc})") from None
    return [(g[0], g[1], np.asarray(g[2], dtype=np.int64), np.asarray(g[3], dtype=np.int64)) for g in groups]


def load_dataset(
    directory: str | os.PathLike,
    *,
    connectivity: int = 8,
    fill_gaps: bool = False,
    drop_repeats: bool = False,
) -> Dataset:
    """The :class:`Dataset` in ``directory`` (maps/, paths.csv, optional channels.txt), checked and repaired as asked.

    Maps are ordered by name, paths as in paths.csv. Problems raise :class:`~deepirl.InputError`
    naming the file and, for paths.csv, the line (the header is line 1).
    """
    connectivity = check_connectivity(connectivity)
    root = Path(directory)
    if not root.is_dir():
        raise InputError(f"{root}: no such data directory (it needs maps/ and paths.csv)")
    maps_dir = root / "maps"
    csv_path = root / "paths.csv"
    if not maps_dir.is_dir():
        raise InputError(f"{maps_dir}: missing; a data directory needs maps/ holding one file per map")
    if not csv_path.is_file():
        raise InputError(f"{csv_path}: missing; a data directory needs paths.csv (header path,map,row,col)")
    files = _map_files(maps_dir)
    maps: dict[str, np.ndarray] = {}
    first: str | None = None
    for name, file in files.items():
        features = load_map(file)
        if first is not None and features.shape[2] != maps[first].shape[2]:
            raise InputError(
                f"{file}: map {name!r} has {_plural(features.shape[2], 'channel')} but map {first!r} "
                f"({files[first].name}) has {maps[first].shape[2]}; all maps need the same channels"
            )
        first = first or name
        maps[name] = features
    num_channels = maps[first].shape[2]  # type: ignore[index]
    channels_path = root / "channels.txt"
    channels = _read_channels(channels_path, num_channels) if channels_path.is_file() else ()
    repairs = _zero_repairs()
    built = []
    for name, map_name, cells, lines in _read_paths_csv(csv_path, files, maps):
        cells = _check_cells(
            name, map_name, cells, maps[map_name].shape[:2], connectivity=connectivity, fill_gaps=fill_gaps,
            drop_repeats=drop_repeats, repairs=repairs, lines=lines, source=str(csv_path),
        )
        built.append(DemoPath(name=name, map=map_name, cells=cells, line=int(lines[0])))
    return Dataset(maps=maps, paths=tuple(built), channels=channels, connectivity=connectivity, repairs=repairs)


def write_dataset(directory: str | os.PathLike, dataset: Dataset, *, overwrite: bool = False) -> Path:
    """Write ``dataset`` to ``directory`` as maps/NAME.npy, paths.csv (path,map,row,col) and channels.txt.

    An existing non-empty directory is refused unless ``overwrite``; then the map files in its maps/
    (.npy, .npz, .png, .tif, .tiff) are removed first, so that no map of older data stays behind, and
    paths.csv and channels.txt are replaced. Returns the directory.
    """
    if not isinstance(dataset, Dataset):
        raise InputError(f"write_dataset needs a Dataset, got {type(dataset).__name__}")
    root = Path(directory)
    if root.exists() and not root.is_dir():
        raise InputError(f"{root}: exists and is not a directory")
    if root.is_dir() and any(root.iterdir()) and not overwrite:
        raise InputError(f"{root}: directory exists and is not empty; pass overwrite=True to replace its data")
    maps_dir = root / "maps"
    maps_dir.mkdir(parents=True, exist_ok=True)
    for entry in maps_dir.iterdir():
        if entry.is_file() and entry.suffix.lower() in MAP_SUFFIXES:
            entry.unlink()
    for name, features in dataset.maps.items():
        np.save(maps_dir / f"{name}.npy", np.asarray(features), allow_pickle=False)
    with open(root / "paths.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(_HEADER_ROWCOL)
        for p in dataset.paths:
            for r, c in p.cells.tolist():
                writer.writerow((p.name, p.map, r, c))
    (root / "channels.txt").write_text("".join(f"{c}\n" for c in dataset.channels), encoding="utf-8")
    return root
