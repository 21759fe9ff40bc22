"""The DATA/ directory of the own-data format: :func:`load_dataset` reads it, :func:`write_dataset` writes it.

The format (users and other tools write it; docs/own-data.md)::

    DATA/
      maps/NAME.npy    float [H, W, C]: the C feature channels of one map ([H, W] is one channel);
                       maps may differ in H and W, not in C
      maps/NAME.npz    the same, under the key "features"
      maps/NAME.png    8-bit grey / RGB / RGBA image (also .jpg, .jpeg): its bands scaled to [0, 1]
      maps/NAME.tif    GeoTIFF (also .tiff): its bands are the channels (needs rasterio: deepirl[geo])
      maps/NAME.transform.json
                       optional, beside any map file: its world-to-pixel transform and/or its cell size
                       in pixels (the format is :mod:`.transforms`'s docstring)
      paths.csv        header ``path,map,row,col``: one line per visited point, in visiting order; ``map``
                       is a file name in maps/ without its extension; row 0 is the top row; a path's
                       first point is its start and its last its goal. ``path,map,x,y`` gives world
                       coordinates instead, for GeoTIFF maps (the raster's transform) and maps with a
                       transform file (its homography). Either header may have a fifth column ``t`` or
                       ``frame`` (a number) that orders each path's points.
      channels.txt     optional: one name per channel

Points are pixels of the map file (``row,col`` as given; ``x,y`` the pixel holding the point, floored);
with a cell size k (``cell=``/``--cell``, or the transform file's ``cell``) the map's pixels are
pooled into cells of k x k pixels and a pixel (row, col) lies in cell (row // k, col // k).

Without a ``t``/``frame`` column a path's lines must be consecutive in paths.csv; a path whose lines
are interleaved with another path's is refused (it is almost always two paths given the same id by
mistake). With one, a path's points are ordered by it (stable) and lines may interleave, as real
tracks sorted by frame do; two points of one path at the same time are refused. The cells are then
checked and repaired as :mod:`.data` checks cells given from Python (``connectivity``, ``fill_gaps``,
``drop_repeats``); the map files are read by :mod:`.maps`.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed, plural
from .data import Dataset
from .demo_paths import DemoPath, check_cells, zero_repairs
from .maps import MAP_SUFFIXES, MapFile, read_map_file, world_matrix
from ..planning.goal.grid_moves import check_connectivity
from .transforms import TRANSFORM_SUFFIX, check_cell, world_to_pixel

__all__ = ["load_dataset", "write_dataset"]

_HEADER_ROWCOL = ("path", "map", "row", "col")
_HEADER_XY = ("path", "map", "x", "y")
_ORDER_COLUMNS = ("t", "frame")
_HEADERS = tuple(h + extra for h in (_HEADER_ROWCOL, _HEADER_XY) for extra in ((), *((c,) for c in _ORDER_COLUMNS)))


def _map_files(maps_dir: Path) -> dict[str, Path]:
    found: dict[str, Path] = {}
    transforms: list[Path] = []
    for entry in sorted(maps_dir.iterdir()):
        if entry.is_file() and entry.name.lower().endswith(TRANSFORM_SUFFIX):
            transforms.append(entry)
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
    for entry in transforms:
        _check_transform_name(entry, found)
    return found


def _check_transform_name(entry: Path, found: dict[str, Path]) -> None:
    """Refuses a transform file that belongs to no map: it would be ignored, and its map read without it."""
    if not entry.name.endswith(TRANSFORM_SUFFIX):
        raise InputError(f"{entry}: a transform file is named exactly NAME{TRANSFORM_SUFFIX} (in lower case)")
    name = entry.name[: -len(TRANSFORM_SUFFIX)]
    if name not in found:
        stem = Path(name).stem
        hint = (f"; name it {stem}{TRANSFORM_SUFFIX}, without the map's extension"
                if Path(name).suffix.lower() in MAP_SUFFIXES and stem in found else "")
        raise InputError(f"{entry}: a transform file for map {name!r}, but maps/ has no map file of that name "
                         f"(maps: {listed(found)}){hint}")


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
            f"{path}: {plural(len(lines), 'channel name')} for maps with {plural(num_channels, 'channel')}; "
            "give one name a line, one for each channel"
        )
    return tuple(lines)


def _csv_rows(path: Path) -> tuple[list[str] | None, list[tuple[int, list[str]]]]:
    """The header and the non-blank rows of paths.csv, each with its line number (the header is line 1)."""
    try:
        handle = open(path, newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    with handle:
        reader = csv.reader(handle)
        try:
            header = next(reader, None)
            rows = [(reader.line_num, row) for row in reader if row and any(v.strip() for v in row)]
        except csv.Error as exc:
            raise InputError(f"{path} line {reader.line_num}: {exc}") from None
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not UTF-8 text ({exc})") from None
    return header, rows


def _parse_header(header: list[str] | None, path: Path) -> tuple[str, ...]:
    """The header's fields, lower case: path,map then row,col or x,y, then optionally t or frame."""
    if header is None:
        raise InputError(f"{path}: the file is empty; its first line must be the header path,map,row,col")
    fields = tuple(h.strip().lower() for h in header)
    if fields not in _HEADERS:
        raise InputError(
            f"{path} line 1: header is {','.join(header)!r}; it must be path,map,row,col "
            "(or path,map,x,y for GeoTIFF maps and maps with a transform file), optionally with a fifth "
            "column t or frame that orders each path's points"
        )
    return fields


def _off_map(what: str, point: tuple[int, int], map_file: MapFile, name: str) -> str:
    """The message for a pixel off its map, saying the map's size (in pixels and cells once pooled)."""
    (r, c), (h, w) = point, map_file.pixels
    unit = "cell" if map_file.cell == 1 else "pixel"
    size = f"which is {h}\u00d7{w}" if map_file.cell == 1 else f"whose file is {h}\u00d7{w} pixels"
    pooled = "" if map_file.cell == 1 else f"; {map_file.features.shape[0]}\u00d7{map_file.features.shape[1]} cells of {map_file.cell}"
    return f"{what} {unit} (row {r}, col {c}), off map {name!r}, {size} (rows 0-{h - 1}, cols 0-{w - 1}{pooled})"


def _point_cell(
    a: str, b: str, use_xy: bool, map_file: MapFile, name: str, at: str, matrices: dict[str, Any],
) -> tuple[int, int]:
    """The grid cell of one paths.csv point: its pixel (given, or from x, y by the map's homography),
    checked to lie on the map file, then pooled to its cell ``(row // k, col // k)``."""
    if use_xy:
        try:
            x, y = float(a), float(b)
        except ValueError:
            raise InputError(f"{at}: x and y must be numbers, got {a!r} and {b!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"{at}: x and y must be finite, got {a!r} and {b!r}")
        if name not in matrices:
            matrices[name] = world_matrix(map_file)
        if matrices[name] is None:
            raise InputError(
                f"{at}: x, y coordinates need a GeoTIFF map, but map {name!r} is {map_file.path.name} and has no "
                f"transform file; add maps/{name}{TRANSFORM_SUFFIX} (docs/own-data.md, World coordinates), or give "
                "its cells with the header path,map,row,col"
            )
        matrix, source = matrices[name]
        pixel = world_to_pixel(matrix, x, y, at, source)
        what = f"point (x {a}, y {b}) falls in"
    else:
        try:
            pixel = int(a), int(b)
        except ValueError:
            raise InputError(f"{at}: row and col must be integers, got {a!r} and {b!r}") from None
        if map_file.cell == 1:
            return pixel  # as given; a cell off the map is refused with its path by check_cells
        what = "the point is in"
    (r, c), (h, w) = pixel, map_file.pixels
    if not (0 <= r < h and 0 <= c < w):
        raise InputError(f"{at}: {_off_map(what, pixel, map_file, name)}")
    return r // map_file.cell, c // map_file.cell


def _order_value(text: str, column: str, at: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{at}: {column} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"{at}: {column} must be finite, got {text!r}")
    return value


def _consecutive_paths(points: list[tuple[int, str, str, tuple[int, int], float | None]], path: Path) -> list[list[Any]]:
    """``[name, map, cells, lines]`` per path of points in file order, a path's lines consecutive."""
    groups: list[list[Any]] = []
    finished: dict[str, int] = {}  # path name -> line of its last cell, for paths already closed
    for line, name, map_name, cell, _ in points:
        if groups and groups[-1][0] == name:
            current = groups[-1]
            if current[1] != map_name:
                raise InputError(
                    f"{path} line {line}: path {name!r} is on map {current[1]!r} (from line {current[3][0]}) "
                    f"but this line puts it on {map_name!r}; a path stays on one map"
                )
        else:
            if groups:
                finished[groups[-1][0]] = groups[-1][3][-1]
            if name in finished:
                raise InputError(
                    f"{path} line {line}: path {name!r} continues here, but its lines stopped at line "
                    f"{finished[name]}; a path's lines must be consecutive in paths.csv (give different "
                    "paths different ids, or add a t or frame column to order each path's points by it)"
                )
            current = [name, map_name, [], []]
            groups.append(current)
        current[2].append(cell)
        current[3].append(line)
    return groups


def _ordered_paths(
    points: list[tuple[int, str, str, tuple[int, int], float | None]], path: Path, column: str,
) -> list[list[Any]]:
    """``[name, map, cells, lines]`` per path (in the order paths first appear), its points ordered by
    ``column`` (stable); lines may interleave, as real tracks sorted by frame do. Two points of a path
    at the same time are refused: which comes first would be a guess."""
    paths: dict[str, list[Any]] = {}
    for line, name, map_name, cell, t in points:
        if name not in paths:
            paths[name] = [map_name, line, []]
        elif paths[name][0] != map_name:
            raise InputError(
                f"{path} line {line}: path {name!r} is on map {paths[name][0]!r} (from line {paths[name][1]}) "
                f"but this line puts it on {map_name!r}; a path stays on one map"
            )
        paths[name][2].append((t, line, cell))
    groups = []
    for name, (map_name, _, entries) in paths.items():
        entries.sort(key=lambda e: e[0])
        for (t0, line0, _), (t1, line1, _) in zip(entries, entries[1:]):
            if t0 == t1:
                first, second = sorted((line0, line1))
                raise InputError(
                    f"{path} lines {first} and {second}: path {name!r} has two points at {column} {t0:g}; "
                    f"a path is at one place at a time (give each point its own {column})"
                )
        groups.append([name, map_name, [e[2] for e in entries], [e[1] for e in entries]])
    return groups


def _read_paths_csv(path: Path, map_files: dict[str, MapFile]):
    """``[(name, map, cells, lines)]`` from paths.csv, each path's cells (of the pooled grid) with their line numbers."""
    header, rows = _csv_rows(path)
    fields = _parse_header(header, path)
    use_xy = fields[2:4] == ("x", "y")
    column = fields[4] if len(fields) == 5 else None
    matrices: dict[str, Any] = {}
    points = []
    for line, row in rows:
        at = f"{path} line {line}"
        if len(row) != len(fields):
            raise InputError(f"{at}: expected {len(fields)} values ({','.join(fields)}), got {len(row)}")
        name, map_name, a, b = (v.strip() for v in row[:4])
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
        cell = _point_cell(a, b, use_xy, map_files[map_name], map_name, at, matrices)
        t = None if column is None else _order_value(row[4].strip(), column, at)
        points.append((line, name, map_name, cell, t))
    groups = _consecutive_paths(points, path) if column is None else _ordered_paths(points, path, column)
    return [(g[0], g[1], np.asarray(g[2], dtype=np.int64), np.asarray(g[3], dtype=np.int64)) for g in groups]


def load_dataset(
    directory: str | os.PathLike,
    *,
    connectivity: int = 8,
    fill_gaps: bool = False,
    drop_repeats: bool = False,
    cell: int | None = None,
) -> Dataset:
    """The :class:`Dataset` in ``directory`` (maps/, paths.csv, optional channels.txt), checked and repaired as asked.

    ``cell`` pools every map's pixels into cells of ``cell`` x ``cell`` pixels (``--cell``); without it
    each map's transform file gives its cell size, else 1. paths.csv's points are pixels of the map
    files (or world x, y), taken to the cells of the pooled grid. Maps are ordered by name, paths as
    they first appear in paths.csv. Problems raise :class:`~deepirl.InputError` naming the file and, for
    paths.csv, the line (the header is line 1).

    Args:
        directory: the data directory (a path).
        connectivity: 8 or 4, the moves consecutive cells of a path must be one of.
        fill_gaps: fill a step between non-neighbouring cells with the straight line between them,
            instead of raising.
        drop_repeats: drop a cell equal to the one before it, instead of raising.
        cell: the cell size in pixels (a positive int); None: each map's transform file's, else 1.

    Returns:
        The checked :class:`Dataset`, its repairs counted in :attr:`Dataset.repairs`.
    """
    connectivity = check_connectivity(connectivity)
    if cell is not None:
        check_cell(cell, "--cell (cell=)")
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
    read: dict[str, MapFile] = {}
    first: str | None = None
    for name, file in files.items():
        read[name] = read_map_file(file, cell)
        features = read[name].features
        if first is not None and features.shape[2] != maps[first].shape[2]:
            raise InputError(
                f"{file}: map {name!r} has {plural(features.shape[2], 'channel')} but map {first!r} "
                f"({files[first].name}) has {maps[first].shape[2]}; all maps need the same channels"
            )
        first = first or name
        maps[name] = features
    num_channels = maps[first].shape[2]  # type: ignore[index]
    channels_path = root / "channels.txt"
    channels = _read_channels(channels_path, num_channels) if channels_path.is_file() else ()
    repairs = zero_repairs()
    built = []
    for name, map_name, cells, lines in _read_paths_csv(csv_path, read):
        cells = check_cells(
            name, map_name, cells, maps[map_name].shape[:2], connectivity=connectivity, fill_gaps=fill_gaps,
            drop_repeats=drop_repeats, repairs=repairs, lines=lines, source=str(csv_path),
        )
        built.append(DemoPath(name=name, map=map_name, cells=cells, line=int(lines[0])))
    return Dataset(maps=maps, paths=tuple(built), channels=channels, connectivity=connectivity, repairs=repairs)


def write_dataset(directory: str | os.PathLike, dataset: Dataset, *, overwrite: bool = False) -> Path:
    """Write ``dataset`` to ``directory`` as maps/NAME.npy, paths.csv (path,map,row,col) and channels.txt.

    The maps written are the dataset's grids (pooled, if it was loaded with a cell size) and the paths
    their cells, so the directory reads back as ``dataset`` with cell size 1. An existing non-empty
    directory is refused unless ``overwrite``; then the map files in its maps/ (.npy, .npz, .png, .jpg,
    .jpeg, .tif, .tiff) and their transform files (NAME.transform.json) are removed first, so that no
    map or transform of older data stays behind to re-pool or re-place the maps written, and paths.csv
    and channels.txt are replaced. Returns the directory.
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
        if entry.is_file() and (entry.suffix.lower() in MAP_SUFFIXES or entry.name.lower().endswith(TRANSFORM_SUFFIX)):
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
