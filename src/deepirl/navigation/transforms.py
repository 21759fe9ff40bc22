"""World coordinates and grid cells of any map: the transform file ``maps/NAME.transform.json``, and pooling.

Real tracks come as positions in metres with a homography to a reference image, not as cells, and the
image is rarely at the resolution one wants to learn a cost at. A transform file beside a map file
``maps/NAME.<ext>`` (any format: .npy, .npz, .png, .jpg, .jpeg, .tif, .tiff) says both. It is one JSON
object with these keys (docs/own-data.md, "World coordinates"):

``"world_to_pixel": [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]``
    a 3x3 homography taking world ``(x, y, 1)`` to ``(u, v, w)``; the point's pixel column is ``u / w``,
    its pixel row ``v / w``, in the map file's pixels. Pixel (row r, col c) covers the continuous square
    ``[c, c + 1) x [r, r + 1)``, so a point lands in pixel ``(floor(row), floor(col))``.
``"pixel_to_world": [[...], [...], [...]]``
    its inverse, as many datasets ship it (e.g. an ``H.txt`` taking image pixels to world); it is
    inverted here. Give exactly one of the two.
``"origin": [x0, y0], "pixel_size": s`` (``s`` a number or ``[sx, sy]``, > 0)
    the affine shorthand: world ``(x0, y0)`` is the top-left corner of pixel (0, 0), x grows with
    columns and y *decreases* with rows (north-up, as a GeoTIFF): col = (x - x0) / sx,
    row = (y0 - y) / sy. ``"y_axis": "down"`` (default ``"up"``) makes y grow with rows (image-style):
    row = (y - y0) / sy. Not together with a homography.
``"cell": k`` (an integer >= 1, default 1)
    pixels per grid cell: the map's picture is pooled into cells of k x k pixels, the mean per band,
    so users keep their source image as it came. An edge cell that holds fewer pixels (the map's side
    is not a multiple of k) is the mean of the pixels it holds. Pixel (row, col) lies in cell
    ``(row // k, col // k)``.

A file may give only ``"cell"`` (pooling without world coordinates). A GeoTIFF carries its own
transform, so its transform file may give ``"cell"`` only. Unknown or repeated keys, a matrix that is
not 3x3 finite numbers, a singular homography, a non-integer cell and the like are refused naming the
file and the key; a point that maps to ``w <= 0`` (behind the image plane) or to a non-finite pixel is
refused naming the paths.csv line and the file (:func:`world_to_pixel`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed

__all__ = [
    "TRANSFORM_SUFFIX", "MapTransform", "transform_file", "read_transform", "sibling_transform", "check_cell",
    "resolve_cell", "pool_pixels", "world_to_pixel", "affine_matrix",
]

#: What a map's transform file is called: maps/NAME.transform.json beside maps/NAME.<ext>.
TRANSFORM_SUFFIX = ".transform.json"
_MATRIX_KEYS = ("world_to_pixel", "pixel_to_world")
_AFFINE_KEYS = ("origin", "pixel_size", "y_axis")
_KEYS = (*_MATRIX_KEYS, *_AFFINE_KEYS, "cell")


@dataclass(frozen=True, eq=False)
class MapTransform:
    """One transform file, read and checked.

    ``world_to_pixel`` is the 3x3 homography (float64; None when the file gives only a cell size),
    ``key`` the key it came from (``"world_to_pixel"``, ``"pixel_to_world"`` or ``"origin"``), ``cell``
    the file's cell size (None when it gives none) and ``source`` the file, for messages.
    """

    source: Path
    world_to_pixel: np.ndarray | None
    key: str | None
    cell: int | None

    @property
    def where(self) -> str:
        """The file and the key of its world mapping, as messages name them."""
        return f"{self.source} ({self.key})"


def transform_file(map_path: str | os.PathLike) -> Path:
    """The transform file of a map file: ``maps/NAME.transform.json`` for ``maps/NAME.<ext>``."""
    path = Path(map_path)
    return path.with_name(path.stem + TRANSFORM_SUFFIX)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's keys, refusing a repeated one (json would silently keep the last)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"key {key!r} appears twice")
        out[key] = value
    return out


def _number(value: Any, where: str) -> float:
    """A finite JSON number (true/false are not numbers here, though Python counts them as ints)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where} must be a finite number, got {json.dumps(value)}")
    return float(value)


def _matrix(value: Any, where: str) -> np.ndarray:
    """A 3x3 matrix of finite numbers (whether it is invertible is :func:`_inverse`'s)."""
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) and len(r) == 3 for r in value)):
        raise InputError(f"{where} must be a 3x3 matrix, three rows of three numbers, got {json.dumps(value)}")
    return np.array([[_number(v, f"{where} row {i + 1}") for v in row] for i, row in enumerate(value)])


def _inverse(matrix: np.ndarray, where: str) -> np.ndarray:
    """The inverse of a homography. Singular means no inverse, or one that does not invert it in
    floating point; a condition-number test would refuse the large offsets of UTM coordinates."""
    try:
        inverse = np.linalg.inv(matrix)
    except np.linalg.LinAlgError:
        inverse = None
    if inverse is None or not np.isfinite(inverse).all() or np.abs(inverse @ matrix - np.eye(3)).max() > 1e-6:
        raise InputError(f"{where} is singular (it has no inverse); a homography must map the plane one to one")
    return inverse


def affine_matrix(origin: tuple[float, float], size: tuple[float, float], y_down: bool) -> np.ndarray:
    """The world-to-pixel homography of the affine shorthand: col = (x - x0) / sx and row = (y0 - y) / sy
    (y up) or (y - y0) / sy (y down)."""
    (x0, y0), (sx, sy) = origin, size
    sign = 1.0 if y_down else -1.0
    return np.array([[1.0 / sx, 0.0, -x0 / sx], [0.0, sign / sy, -sign * y0 / sy], [0.0, 0.0, 1.0]])


def _affine(record: dict[str, Any], where: str) -> np.ndarray:
    """The homography of ``origin``, ``pixel_size`` and ``y_axis``, each checked."""
    missing = [key for key in ("origin", "pixel_size") if key not in record]
    if missing:
        raise InputError(f"{where}: {missing[0]} is missing; the affine shorthand needs origin and pixel_size "
                         "(y_axis is optional)")
    origin = record["origin"]
    if not (isinstance(origin, list) and len(origin) == 2):
        raise InputError(f"{where}: origin must be [x0, y0], two numbers, got {json.dumps(origin)}")
    x0, y0 = (_number(v, f"{where}: origin") for v in origin)
    size = record["pixel_size"]
    sizes = size if isinstance(size, list) else [size, size]
    if len(sizes) != 2:
        raise InputError(f"{where}: pixel_size must be a number or [sx, sy], got {json.dumps(size)}")
    sx, sy = (_number(v, f"{where}: pixel_size") for v in sizes)
    if sx <= 0 or sy <= 0:
        raise InputError(f"{where}: pixel_size must be > 0, got {json.dumps(size)}; "
                         "a y axis that grows with rows is \"y_axis\": \"down\"")
    axis = record.get("y_axis", "up")
    if axis not in ("up", "down"):
        raise InputError(f"{where}: y_axis must be \"up\" or \"down\", got {json.dumps(axis)}")
    return affine_matrix((x0, y0), (sx, sy), axis == "down")


def check_cell(value: Any, where: str) -> int:
    """A cell size, pixels per side of a grid cell: an integer >= 1 (4.0 and true are refused, as typos)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{where} must be an integer >= 1 (pixels per grid cell side), got {value!r}")
    return int(value)


def _world_mapping(record: dict[str, Any], path: Path) -> tuple[np.ndarray | None, str | None]:
    """The world-to-pixel homography the record gives and the key it came from, (None, None) if none."""
    given = [key for key in _MATRIX_KEYS if key in record]
    affine = [key for key in _AFFINE_KEYS if key in record]
    if len(given) + bool(affine) > 1:
        both = [*given, *affine[:1]]
        raise InputError(f"{path}: {both[0]} and {both[1]} both map the world to pixels; give exactly one of "
                         "world_to_pixel, pixel_to_world or origin with pixel_size")
    if affine:
        return _affine(record, str(path)), "origin"
    if not given:
        return None, None
    key = given[0]
    matrix = _matrix(record[key], f"{path}: {key}")
    inverse = _inverse(matrix, f"{path}: {key}")
    return (matrix if key == "world_to_pixel" else inverse), key


def read_transform(path: str | os.PathLike) -> MapTransform:
    """The transform file at ``path``, checked (the format is this module's docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    try:
        record = json.loads(text, object_pairs_hook=_unique_keys)
    except ValueError as exc:
        raise InputError(f"{path}: not a valid transform file ({exc})") from None
    if not isinstance(record, dict):
        raise InputError(f"{path}: a transform file is one JSON object, e.g. {{\"world_to_pixel\": [[...]]}}")
    unknown = [key for key in record if key not in _KEYS]
    if unknown:
        raise InputError(f"{path}: unknown key {unknown[0]!r} (the keys are {listed(_KEYS, limit=len(_KEYS))})")
    matrix, key = _world_mapping(record, path)
    cell = check_cell(record["cell"], f"{path}: cell") if "cell" in record else None
    if matrix is None and cell is None:
        raise InputError(f"{path}: gives neither a world mapping (world_to_pixel, pixel_to_world, or origin with "
                         "pixel_size) nor a cell size")
    matrix = None if matrix is None else np.array(matrix, dtype=np.float64)
    if matrix is not None:
        matrix.setflags(write=False)
    return MapTransform(source=path, world_to_pixel=matrix, key=key, cell=cell)


def sibling_transform(map_path: str | os.PathLike) -> MapTransform | None:
    """The transform file beside a map file, read, or None when there is none."""
    path = transform_file(map_path)
    return read_transform(path) if path.is_file() else None


def resolve_cell(cell: int | None, transform: MapTransform | None, map_path: str | os.PathLike) -> int:
    """The cell size of one map: ``cell`` (``--cell``), else its transform file's, else 1.

    Both given and different is refused naming both, since either could be the one meant.
    """
    given = None if cell is None else check_cell(cell, "--cell (cell=)")
    own = None if transform is None else transform.cell
    if given is not None and own is not None and given != own:
        raise InputError(f"{transform.source}: cell is {own} but --cell (cell=) is {given} for map {Path(map_path).name}; "
                         "give the cell size once, or the same in both")
    return given or own or 1


def pool_pixels(pixels: np.ndarray, cell: int) -> np.ndarray:
    """Features ``[H, W, C]`` of pixels pooled into cells of ``cell`` x ``cell`` pixels, the mean per band.

    The grid is ``[ceil(H / cell), ceil(W / cell), C]``; an edge cell holding fewer pixels is the mean
    of those it holds, so no pixel is dropped and none is invented. Sums are taken in float64 and the
    result has the dtype of ``pixels``, read-only. With ``cell`` 1 the pixels are returned as they are.
    """
    if cell == 1:
        return pixels
    h, w, c = pixels.shape
    rows, cols = -(-h // cell), -(-w // cell)
    padded = np.zeros((rows * cell, cols * cell, c), np.float64)
    padded[:h, :w] = pixels
    sums = padded.reshape(rows, cell, cols, cell, c).sum(axis=(1, 3))
    held_rows = np.minimum(cell, h - cell * np.arange(rows))
    held_cols = np.minimum(cell, w - cell * np.arange(cols))
    out = (sums / (held_rows[:, None] * held_cols[None, :])[:, :, None]).astype(pixels.dtype)
    out.setflags(write=False)
    return out


def world_to_pixel(matrix: np.ndarray, x: float, y: float, where: str, source: str) -> tuple[int, int]:
    """The pixel ``(row, col)`` holding world point ``(x, y)`` under homography ``matrix``.

    ``where`` (the paths.csv line) and ``source`` (the transform's file and key) name a refused point:
    one with ``w <= 0`` is on or behind the image plane's horizon, and a non-finite pixel has no cell.
    """
    m = matrix
    u = m[0, 0] * x + m[0, 1] * y + m[0, 2]
    v = m[1, 0] * x + m[1, 1] * y + m[1, 2]
    w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(w)) or w <= 0:
        raise InputError(
            f"{where}: point (x {x}, y {y}) maps to w = {float(w)} under {source}; a point needs w > 0 (in front "
            "of the image plane) and a finite pixel (if every point gives w < 0, the matrix's sign is flipped: "
            "multiply it by -1)"
        )
    col, row = u / w, v / w
    if not (math.isfinite(col) and math.isfinite(row)):
        raise InputError(f"{where}: point (x {x}, y {y}) maps to pixel (row {row}, col {col}) under {source}; "
                         "a point needs a finite pixel")
    return int(math.floor(row)), int(math.floor(col))
