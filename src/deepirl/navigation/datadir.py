"""The DATA/ directory of the own-data format: :func:`load_dataset` reads it, :func:`write_dataset` writes it.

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

A path's lines must be consecutive in paths.csv; a path whose lines are interleaved with another
path's is refused (it is almost always two paths given the same id by mistake). The cells read are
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
from ..validation import listed
from .data import Dataset, DemoPath, _check_cells, _plural, _zero_repairs
from .maps import GEO_SUFFIXES, MAP_SUFFIXES, load_map, map_transform, xy_to_cell
from .moves import check_connectivity

__all__ = ["load_dataset", "write_dataset"]

_HEADER_ROWCOL = ("path", "map", "row", "col")
_HEADER_XY = ("path", "map", "x", "y")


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
