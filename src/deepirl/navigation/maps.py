"""Map files of the own-data format: their features ``[H, W, C]`` and, for GeoTIFFs, world coordinates.

``maps/NAME.npy`` (float ``[H, W, C]``; ``[H, W]`` is one channel), ``maps/NAME.npz`` (the same under
the key ``"features"``), ``maps/NAME.png`` (8-bit grey / RGB / RGBA: its bands scaled to [0, 1]) and
``maps/NAME.tif`` / ``.tiff`` (GeoTIFF: its bands are the channels; needs rasterio, the extra
``deepirl[geo]``). Features become read-only float32 (float64 when given as float64); strings, complex
numbers, dates and objects are refused, as are NaN, infinities and a GeoTIFF's nodata value.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation import listed

__all__ = ["MAP_SUFFIXES", "GEO_SUFFIXES", "as_features", "load_map", "map_transform", "xy_to_cell"]

#: The map file extensions read from maps/ (compared without regard to case).
MAP_SUFFIXES = (".npy", ".npz", ".png", ".tif", ".tiff")
GEO_SUFFIXES = (".tif", ".tiff")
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


def _read_png(path: Path) -> np.ndarray:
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


def load_map(path: str | os.PathLike) -> np.ndarray:
    """The features ``[H, W, C]`` of one map file: .npy, .npz (key ``"features"``), .png or .tif/.tiff.

    Features are read-only, float32 (float64 when the file holds float64). A PNG's bands are scaled to
    [0, 1]; a GeoTIFF's bands are its channels and its nodata cells are refused as non-finite.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MAP_SUFFIXES:
        raise InputError(f"{path}: maps must be one of {', '.join(MAP_SUFFIXES)} files")
    if not path.is_file():
        raise InputError(f"{path}: no such map file")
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
    elif suffix == ".png":
        data = _read_png(path)
    else:
        data = _read_geotiff(path)
    return as_features(data, str(path))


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
