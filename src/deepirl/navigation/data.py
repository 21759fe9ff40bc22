"""Users' own maps and demonstrated paths in memory: the Dataset, and building one from Python.

The paths' cells, their checks and repairs are :mod:`deepirl.navigation.demo_paths`'; the on-disk
format (the DATA/ directory, docs/own-data.md) is read and written by :mod:`deepirl.navigation.datadir`,
which checks the cells it reads with the same checks.

Choices made here:

* Repairs of the paths (``fill_gaps``, ``drop_repeats``) are counted in :attr:`Dataset.repairs`.
* Features become float32, or stay float64 when given as float64; strings, complex numbers, dates
  and objects are refused, as are NaN and infinities (and a GeoTIFF's nodata value).
* Arrays held by :class:`DemoPath` and :class:`Dataset` are read-only copies.
* Equality of :class:`DemoPath` ignores ``line``; equality of :class:`Dataset` ignores ``repairs``
  (both record where the data came from, not what it is).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed, plural
from .demo_paths import DemoPath, check_cells, neighbour_steps, zero_repairs
from .maps import as_features
from ..planning.goal.grid_moves import check_connectivity

__all__ = ["Dataset", "dataset_from_arrays", "HOLD_OUT_MAPS_FROM"]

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


def _check_fraction(val_fraction: Any) -> float:
    try:
        fraction = float(val_fraction)
    except (TypeError, ValueError):
        raise InputError(f"val_fraction must be a number in [0, 1), got {val_fraction!r}") from None
    if not (0.0 <= fraction < 1.0):
        raise InputError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
    return fraction


#: :meth:`Dataset.hold_out` holds out whole maps from this many maps with paths, paths below it.
HOLD_OUT_MAPS_FROM = 5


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
    repairs: dict[str, int] = field(default_factory=zero_repairs)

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
                    f"map {name!r} has {plural(arr.shape[2], 'channel')} but map {first!r} has "
                    f"{maps[first].shape[2]}; all maps need the same channels"
                )
            first = first or name
            maps[name] = arr
        channels = tuple(self.channels)
        if not channels and first is not None:
            channels = tuple(f"channel {k}" for k in range(maps[first].shape[2]))
        if first is not None and len(channels) != maps[first].shape[2]:
            raise InputError(
                f"{plural(len(channels), 'channel name')} given for maps with "
                f"{plural(maps[first].shape[2], 'channel')}"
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
        allowed = neighbour_steps(connectivity)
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
                check_cells(
                    p.name, p.map, cells, (h, w), connectivity=connectivity, fill_gaps=False,
                    drop_repeats=False, repairs=zero_repairs(), lines=None, source="path",
                )
        repairs = zero_repairs()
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
        fraction = _check_fraction(val_fraction)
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

    def maps_without_paths(self) -> tuple[str, ...]:
        """The names of the maps no path is demonstrated on, in map order (training does not use them)."""
        used = {p.map for p in self.paths}
        return tuple(name for name in self.maps if name not in used)

    def split_paths(self, val_fraction: float, seed: int = 0) -> tuple[Dataset, Dataset]:
        """``(train, val)``: ``val`` holds out a random ``val_fraction`` of the paths (at least one, and
        at least one left to train on), each side keeping the maps its paths lie on; drawn with
        ``numpy.random.default_rng(seed)``. For datasets of too few maps to hold whole maps out
        (one scene with many walkers): held-out paths then share their maps with training paths."""
        fraction = _check_fraction(val_fraction)
        if fraction == 0.0:
            return self, self.select_maps([])
        if len(self.paths) < 2:
            raise InputError(f"holding out paths needs at least 2 paths; this dataset has {len(self.paths)}: "
                             "train on all of them with --val-fraction 0 (val_fraction=0), or add paths")
        num_val = min(max(int(round(fraction * len(self.paths))), 1), len(self.paths) - 1)
        held = set(np.random.default_rng(seed).permutation(len(self.paths))[:num_val].tolist())
        return self._with_paths([p for i, p in enumerate(self.paths) if i not in held]), \
            self._with_paths([p for i, p in enumerate(self.paths) if i in held])

    def _with_paths(self, paths: list[DemoPath]) -> Dataset:
        names = list(dict.fromkeys(p.map for p in paths))
        return Dataset(maps={n: self.maps[n] for n in names}, paths=tuple(paths), channels=self.channels,
                       connectivity=self.connectivity, repairs=dict(self.repairs))

    def hold_out(self, val_fraction: float, seed: int = 0) -> tuple[Dataset, Dataset, str]:
        """``(train, val, unit)``: whole maps held out (``unit == "maps"``, :meth:`split`) when at least
        :data:`HOLD_OUT_MAPS_FROM` maps have paths, else paths (``"paths"``, :meth:`split_paths`).

        Why the threshold: a held-out map is one sample of a map's difficulty, so with fewer maps the
        held-out NLL mostly measures which map was drawn (and a fraction of 0.2 cannot take a fifth
        of 2-4 maps); held-out paths on the training maps still measure what model selection needs,
        how well unseen walkers are predicted.
        """
        fraction = _check_fraction(val_fraction)
        if fraction == 0.0:
            return self, self.select_maps([]), "none"
        with_paths = [name for name in self.maps if self.paths_on(name)]
        if len(with_paths) >= HOLD_OUT_MAPS_FROM:
            train, val = self.select_maps(with_paths).split(fraction, seed)
            return train, val, "maps"
        train, val = self.split_paths(fraction, seed)
        return train, val, "paths"

    def summary(self) -> str:
        """One line, e.g. ``"12 maps (20x30 to 64x64, 3 channels), 40 paths, 812 moves"``.

        The maps counted and sized are those with paths; maps without paths are added as e.g.
        ``"10 maps with paths (20x30 to 64x64, 3 channels) and 2 without, 40 paths, 812 moves"``.
        """
        without = set(self.maps_without_paths())
        shapes = [a.shape[:2] for name, a in self.maps.items() if name not in without]
        inside = []
        if shapes:
            small = min(shapes, key=lambda s: (s[0] * s[1], s))
            large = max(shapes, key=lambda s: (s[0] * s[1], s))
            size = f"{small[0]}x{small[1]}"
            if large != small:
                size += f" to {large[0]}x{large[1]}"
            inside.append(size)
        inside.append(plural(self.num_channels, "channel"))
        moves_total = sum(p.num_moves for p in self.paths)
        counted = plural(len(self.maps) - len(without), "map")
        if without:
            counted += f" with paths ({', '.join(inside)}) and {len(without)} without"
        else:
            counted += f" ({', '.join(inside)})"
        return f"{counted}, {plural(len(self.paths), 'path')}, {plural(moves_total, 'move')}"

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
    """The :class:`Dataset` of in-memory maps and paths, checked and repaired as :func:`.datadir.load_dataset` does.

    ``maps`` maps names to features ``[H, W, C]`` (or ``[H, W]``); ``paths`` is an iterable of
    ``(map_name, cells)`` (named ``"0"``, ``"1"``, ...) or a mapping ``name -> (map_name, cells)``;
    ``cells`` are integer ``(row, col)`` ``[n, 2]``, start first, goal last.

    Args:
        maps: map name -> features ``[H, W, C]`` or ``[H, W]``; non-empty.
        paths: ``(map_name, cells)`` pairs, or a mapping path name -> ``(map_name, cells)``.
        channels: the C channel names; None: ``"channel 0"``, ``"channel 1"``, ...
        connectivity: 8 or 4, the moves consecutive cells must be one of.
        fill_gaps: fill a step between non-neighbouring cells with the straight line between them,
            instead of raising :class:`~deepirl.InputError`.
        drop_repeats: drop a cell equal to the one before it, instead of raising.

    Returns:
        The checked :class:`Dataset`, its repairs counted in :attr:`Dataset.repairs`.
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
    repairs = zero_repairs()
    built = []
    for name, entry in items:
        try:
            map_name, cells = entry
        except (TypeError, ValueError):
            raise InputError(f"path {name!r}: expected (map_name, cells), got {type(entry).__name__}") from None
        if map_name not in checked:
            raise InputError(f"path {name!r} is on map {map_name!r}, which is not one of the maps ({listed(checked)})")
        arr = _python_cells(name, cells)
        arr = check_cells(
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
