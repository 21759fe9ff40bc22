"""Map files of the own-data format: their features ``[H, W, C]``, pooled to grid cells, and their world coordinates.

``maps/NAME.npy`` (float ``[H, W, C]``; ``[H, W]`` is one channel), ``maps/NAME.npz`` (the same under
the key ``"features"``), ``maps/NAME.png`` / ``.jpg`` / ``.jpeg`` (8-bit grey / RGB / RGBA, read by
Pillow: its bands scaled to [0, 1]) and ``maps/NAME.tif`` / ``.tiff`` (GeoTIFF: its bands are the
channels; needs rasterio, the extra ``deepirl[geo]``). Features become read-only float32 (float64 when
given as float64); strings, complex numbers, dates and objects are refused, as are NaN, infinities and
a GeoTIFF's nodata value (named by the file's pixel, before pooling).

A map file's pixels are pooled into grid cells of k x k pixels when a cell size is set (``cell=``, or
the map's transform file ``maps/NAME.transform.json``; :mod:`.transforms` has the format), and world
points reach its pixels by the transform file's homography or a GeoTIFF's own transform.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed
from .transforms import MapTransform, pool_pixels, resolve_cell, sibling_transform

__all__ = [
    "MAP_SUFFIXES", "GEO_SUFFIXES", "IMAGE_SUFFIXES", "MapFile", "as_features", "load_map", "read_map_file",
    "world_matrix", "map_transform", "xy_to_cell",
]

#: The map file extensions read from maps/ (compared without regard to case).
MAP_SUFFIXES = (".npy", ".npz", ".png", ".jpg", ".jpeg", ".tif", ".tiff")
GEO_SUFFIXES = (".tif", ".tiff")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_RASTERIO_MISSING = "reading GeoTIFF maps needs rasterio: pip install 'deepirl[geo]'"


def as_features(array: Any, where: str) -> np.ndarray:
    """``array`` as read-only float features ``[H, W, C]``; ``where`` names it in errors."""
    try:
        arr = np.asarray(array)
    except Exception as exc:  # ragged lists and the like
        raise InputError(f"{where}: features are not an array ({exc})") from None
    kind = arr.dtype.kind
    if kind == "c":
        raise InputError(f"{where}: features are complex ({arr.dtype}); they must be real numbers")
    if kind not in "biuf":
        raise InputError(f"{where}: features must be numbers, got {arr.dtype} values")
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3:
        raise InputError(f"{where}: features must be [H, W] or [H, W, C], got shape {list(arr.shape)}")
    if min(arr.shape) == 0:
        raise InputError(f"{where}: features of shape {list(arr.shape)} are empty")
    dtype = np.float64 if arr.dtype == np.float64 else np.float32
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.array(arr, dtype=dtype, copy=True)
    bad = ~np.isfinite(out)
    if bad.any():
        r, c, k = (int(v) for v in np.argwhere(bad)[0])
        more = int(bad.sum()) - 1
        raise InputError(
            f"{where}: feature at row {r}, col {c}, channel {k} is {float(out[r, c, k])}"
            + (f" ({more} more non-finite values)" if more else "")
            + "; features must be finite"
        )
    out.setflags(write=False)
    return out


def _read_image(path: Path) -> np.ndarray:
    from PIL import Image

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            if mode == "P":
                img = img.convert("RGBA" if "transparency" in img.info else "RGB")
            elif mode == "1":
                img = img.convert("L")
            elif mode == "PA":
                img = img.convert("RGBA")
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                raise InputError(
                    f"{path}: image mode {mode!r} is not an 8-bit grey, RGB or RGBA image; "
                    "save other features as .npy, .npz or GeoTIFF"
                )
            data = np.asarray(img)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{path}: cannot read the image ({exc})") from None
    return data.astype(np.float32) / np.float32(255.0)


def _open_geotiff(path: Path):
    try:
        import rasterio
    except ImportError:
        raise InputError(_RASTERIO_MISSING) from None
    try:
        return rasterio.open(path)
    except Exception as exc:
        raise InputError(f"{path}: cannot read the GeoTIFF ({exc})") from None


def _read_geotiff(path: Path) -> np.ndarray:
    with _open_geotiff(path) as src:
        try:
            bands = src.read()  # [C, H, W]
        except Exception as exc:
            raise InputError(f"{path}: cannot read the GeoTIFF's bands ({exc})") from None
        nodata = src.nodatavals
    if bands.dtype.kind in "iub":
        bands = bands.astype(np.float32)
    data = np.moveaxis(bands, 0, -1)
    for k, value in enumerate(nodata):
        if value is not None and data.dtype.kind == "f":
            data[..., k][data[..., k] == value] = np.nan  # reported as non-finite, naming the cell
    return data


def _check_map_path(path: Path) -> None:
    """Refuses what is not a map file, before its transform file is read."""
    if path.suffix.lower() not in MAP_SUFFIXES:
        raise InputError(f"{path}: maps must be one of {', '.join(MAP_SUFFIXES)} files")
    if not path.is_file():
        raise InputError(f"{path}: no such map file")


def _read_pixels(path: Path) -> np.ndarray:
    """The features of every pixel of a map file, checked by :func:`as_features` (so a bad value is
    named by the file's own row and column)."""
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise InputError(f"{path}: cannot read the array ({exc})") from None
    elif suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as archive:
                if "features" not in archive.files:
                    raise InputError(
                        f"{path}: no array under the key 'features' (it has {listed(archive.files)})"
                    )
                data = archive["features"]
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"{path}: cannot read the archive ({exc})") from None
    elif suffix in IMAGE_SUFFIXES:
        data = _read_image(path)
    else:
        data = _read_geotiff(path)
    return as_features(data, str(path))


@dataclass(frozen=True, eq=False)
class MapFile:
    """A map file read for its grid: paths.csv gives pixels of the file, so the reader needs the file's
    size in ``pixels`` ``(H, W)``, the ``cell`` size and the ``transform`` file (None if there is none)
    beside the ``features`` pooled to cells ``[ceil(H / cell), ceil(W / cell), C]``."""

    path: Path
    features: np.ndarray
    pixels: tuple[int, int]
    cell: int
    transform: MapTransform | None


def read_map_file(path: str | os.PathLike, cell: int | None = None) -> MapFile:
    """One map file, its pixels pooled to cells of ``cell`` (else its transform file's ``cell``, else 1).

    A ``cell`` that differs from the transform file's is refused naming both; so is a transform file
    that maps the world to the pixels of a GeoTIFF, which has its own transform.
    """
    path = Path(path)
    _check_map_path(path)
    transform = sibling_transform(path)
    if transform is not None and transform.world_to_pixel is not None and path.suffix.lower() in GEO_SUFFIXES:
        raise InputError(
            f"{transform.source}: {transform.key}: map {path.name} is a GeoTIFF, whose own transform takes x, y to "
            "its pixels; its transform file may give only \"cell\""
        )
    size = resolve_cell(cell, transform, path)
    pixels = _read_pixels(path)
    return MapFile(path=path, features=pool_pixels(pixels, size), pixels=pixels.shape[:2], cell=size, transform=transform)


def load_map(path: str | os.PathLike, cell: int | None = None) -> np.ndarray:
    """The features of one map file (.npy, .npz with key ``"features"``, .png/.jpg/.jpeg or .tif/.tiff),
    pooled to grid cells: ``[H, W, C]``, or ``[ceil(H / k), ceil(W / k), C]`` with cell size k.

    The cell size is ``cell``, else the ``cell`` of the map's transform file (``NAME.transform.json``
    beside it), else 1 — so a map predicted on is pooled as it was for training. Features are
    read-only, float32 (float64 when the file holds float64). An image's bands are scaled to [0, 1]; a
    GeoTIFF's bands are its channels and its nodata cells are refused as non-finite.
    """
    return read_map_file(path, cell).features


def world_matrix(map_file: MapFile) -> tuple[np.ndarray, str] | None:
    """The homography taking world ``(x, y, 1)`` to the file's pixels ``(col, row, 1)`` and what gave it
    (for messages): the transform file's, else a GeoTIFF's own transform; None when the map has neither."""
    transform = map_file.transform
    if transform is not None and transform.world_to_pixel is not None:
        return transform.world_to_pixel, transform.where
    if map_file.path.suffix.lower() not in GEO_SUFFIXES:
        return None
    try:
        inverse = ~map_transform(map_file.path)  # maps (x, y) to (col, row)
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{map_file.path}: its GeoTIFF transform cannot be inverted ({exc})") from None
    matrix = np.array([[inverse.a, inverse.b, inverse.c], [inverse.d, inverse.e, inverse.f], [0.0, 0.0, 1.0]])
    return matrix, f"the GeoTIFF transform of {map_file.path.name}"


def map_transform(path: str | os.PathLike):
    """The affine transform of a GeoTIFF map (``rasterio``'s ``Affine``): ``transform * (col, row) -> (x, y)``."""
    path = Path(path)
    if path.suffix.lower() not in GEO_SUFFIXES:
        raise InputError(f"{path}: only GeoTIFF maps (.tif, .tiff) have a transform to map x, y to cells")
    with _open_geotiff(path) as src:
        return src.transform


def xy_to_cell(transform, x: float, y: float) -> tuple[int, int]:
    """The cell ``(row, col)`` holding point ``(x, y)`` of a raster with affine ``transform``."""
    inverse = ~transform  # maps (x, y) to (col, row)
    x, y = float(x), float(y)
    if all(hasattr(inverse, name) for name in "abcdef"):  # an affine.Affine: written out, as its operator changes
        col = inverse.a * x + inverse.b * y + inverse.c
        row = inverse.d * x + inverse.e * y + inverse.f
    else:
        col, row = inverse * (x, y)
    return int(math.floor(row)), int(math.floor(col))
