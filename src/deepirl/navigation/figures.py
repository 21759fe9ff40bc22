"""Figures for the navigation model: cost maps with demonstrated and planned paths, forecasts,
terrain images and the training curve.

Conventions (as in :mod:`deepirl.navigation.moves`): a map is ``[H, W, C]``, a cell is
``(row, col)`` with row 0 the top row, and cell arrays are int ``[n, 2]`` of ``(row, col)``. Maps
are drawn with ``imshow(origin="upper")`` so row 0 is at the top; paths are lines through the cell
centres, ``x = col`` and ``y = row``.

Like :mod:`deepirl.figures`, everything is built with matplotlib's object API on the Agg canvas (no
pyplot), and figures are written with :func:`deepirl.figures.save_figure`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ..errors import InputError
from ..figures import new_figure, save_figure

__all__ = [
    "path_figure",
    "cost_maps_figure",
    "terrain_image",
    "rgb_image",
    "nll_curve_figure",
    "draw_paths",
    "save_figure",
    "FORECAST_FLOOR",
]

#: The smallest relative visitation shown on a forecast panel (log10 scale from -4 to 0).
FORECAST_FLOOR = 1e-4
#: Most panels a row of :func:`cost_maps_figure` holds.
MAX_COLUMNS = 4

_COST_CMAP = "viridis"
_FORECAST_CMAP = "cividis"
_DEMONSTRATED = "white"
_LIKELY = "#ff2d8a"  # magenta-pink: stands out on viridis and cividis
_LIKELY_END = "most likely path ends"
_SAMPLED = "#3df2ff"  # cyan
_TRAIN, _HELD_OUT = "#1f5fd6", "#d62728"
#: Channel names (compared without regard to case) that make a map's channels an image's colours.
RGB_NAMES = ("red", "green", "blue")
ALPHA_NAME = "alpha"


# ----------------------------------------------------------------------------------------------
# input checks


def _map2d(value: Any, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """``value`` as a finite float ``[H, W]`` array (of ``shape`` when given)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name} must be a numeric [H, W] map: {error}") from None
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise InputError(f"{name} must be a 2-D [H, W] map, got shape {array.shape}")
    if shape is not None and array.shape != tuple(shape):
        raise InputError(f"{name} must have the map's shape {tuple(shape)}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} holds non-finite values")
    return array


def _cells(value: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    """``value`` as an int ``[n, 2]`` array of ``(row, col)`` cells, ``n >= 1``, all on the map."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"{name} must be an [n, 2] array of (row, col) cells: {error}") from None
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < 1:
        raise InputError(f"{name} must be a non-empty [n, 2] array of (row, col) cells, got shape {array.shape}")
    if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
        raise InputError(f"{name} must hold whole-number (row, col) cells")
    cells = array.astype(np.int64)
    height, width = shape
    off = (cells[:, 0] < 0) | (cells[:, 0] >= height) | (cells[:, 1] < 0) | (cells[:, 1] >= width)
    if np.any(off):
        i = int(np.argmax(off))
        raise InputError(
            f"{name} step {i} cell {tuple(cells[i].tolist())} is off the {height}x{width} map "
            f"(rows 0..{height - 1}, cols 0..{width - 1})"
        )
    return cells


def _default_names(names: Sequence[str] | None, count: int) -> bool:
    """Whether ``names`` are no names or deepirl's defaults ``"channel 0"``, ... (what a map without
    ``channels.txt`` gets)."""
    return names is None or list(names) == [f"channel {k}" for k in range(count)]


def _unit(values: np.ndarray) -> np.ndarray:
    """``values`` in ``[0, 1]``: as they are when there, divided by 255 when in ``[0, 255]``, else
    stretched from their minimum to their maximum (0 when all equal)."""
    low, high = float(values.min()), float(values.max())
    if low >= 0.0 and high <= 1.0:
        return values
    if low >= 0.0 and high <= 255.0:
        return values / 255.0
    return (values - low) / (high - low) if high > low else np.zeros_like(values)


def rgb_image(features: Any, channel_names: Sequence[str] | None = None) -> np.ndarray | None:
    """The colour image ``float [H, W, 3]`` in ``[0, 1]`` that a map's features are, or None.

    The rule, in order:

    1. **Named colours**: channels named ``red``, ``green`` and ``blue`` (any case, anywhere among
       the channels, beside any others such as ``obstacle``) are the image; their values are taken as
       they are when in ``[0, 1]``, divided by 255 when in ``[0, 255]``, else stretched together from
       their minimum to their maximum. A channel named ``alpha`` is its opacity.
    2. **An image file's channels**: otherwise, 3 or 4 channels without names (or with deepirl's
       defaults ``"channel 0"``, ..., which a map without ``channels.txt`` gets) whose values all lie
       in ``[0, 1]`` are RGB or RGBA — what a PNG or JPEG map reads as (its bands scaled to ``[0, 1]``).

    An opacity is drawn over white, as an image viewer shows it. Any other map is not an image (None):
    a figure shows its channel 0 in grey.
    """
    array = np.asarray(features, dtype=np.float64)
    if array.ndim == 2:
        array = array[..., None]
    count = array.shape[2]
    names = None if channel_names is None else [str(name).lower() for name in channel_names]
    alpha = None
    if names is not None and all(colour in names for colour in RGB_NAMES):
        rgb = _unit(array[..., [names.index(colour) for colour in RGB_NAMES]])
        if ALPHA_NAME in names:
            alpha = _unit(array[..., names.index(ALPHA_NAME)])
    elif count in (3, 4) and _default_names(channel_names, count) and array.min() >= 0.0 and array.max() <= 1.0:
        rgb = array[..., :3]
        alpha = array[..., 3] if count == 4 else None
    else:
        return None
    if alpha is not None:
        rgb = rgb * alpha[..., None] + (1.0 - alpha[..., None])
    return rgb


def _base_image(base: Any, shape: tuple[int, int], channel_names: Sequence[str] | None) -> tuple[np.ndarray, str, bool]:
    """``(image, title, is_rgb)`` for the map panel: a colour image (:func:`rgb_image`), or channel 0 of
    features in grey."""
    try:
        array = np.asarray(base, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"base must be an RGB image [H, W, 3] or features [H, W, C]: {error}") from None
    if array.ndim == 2:
        array = array[..., None]
    if array.ndim != 3 or array.shape[2] < 1:
        raise InputError(f"base must be an RGB image [H, W, 3] or features [H, W, C], got shape {array.shape}")
    if array.shape[:2] != tuple(shape):
        raise InputError(f"base must cover the cost map's {tuple(shape)} cells, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError("base holds non-finite values")
    if channel_names is not None and len(list(channel_names)) != array.shape[2]:
        raise InputError(f"channel_names must name all {array.shape[2]} channels of base, got {len(list(channel_names))}")
    rgb = rgb_image(array, channel_names)
    if rgb is not None:
        return rgb, "map", True
    title = "channel 0" if channel_names is None else str(list(channel_names)[0])
    return array[..., 0], title, False


# ----------------------------------------------------------------------------------------------
# drawing helpers


def _outlined(width: float) -> list:
    return [patheffects.withStroke(linewidth=width + 2.0, foreground="black")]


def _frame(ax: Axes, shape: tuple[int, int]) -> None:
    """Cell centres at integer coordinates, row 0 at the top, no ticks."""
    height, width = shape
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def draw_paths(
    ax: Axes,
    *,
    demonstrated: np.ndarray | None = None,
    likely: np.ndarray | None = None,
    samples: Sequence[np.ndarray] = (),
    start: Sequence[int] | None = None,
    goal: Sequence[int] | None = None,
) -> list[Line2D]:
    """Checked ``(row, col)`` paths on ``ax`` as lines through cell centres (``x = col``, ``y = row``).

    Sampled paths thin and translucent (underneath, one legend entry "sampled"), the demonstrated path
    solid white with a black outline, the most likely path dashed on top (so it shows where the two
    coincide). The start (circle) is ``start``, else the demonstrated path's first cell, else the most
    likely path's; the goal (star) is ``goal``, else the demonstrated path's last cell — never the end
    of the most likely path, which gets a marker of its own ("most likely path ends", a cross in its
    colour) wherever it is not the goal: short of the goal, or with no goal known. Returns the lines,
    labelled "sampled" (first) / "_sampled" (the rest), "demonstrated", "most likely", "start",
    "goal", "most likely path ends".
    """
    lines: list[Line2D] = []
    for i, path in enumerate(samples):
        (line,) = ax.plot(path[:, 1], path[:, 0], color=_SAMPLED, linewidth=1.0, alpha=0.5,
                          label="sampled" if i == 0 else "_sampled", zorder=2)
        lines.append(line)
    if demonstrated is not None:
        (line,) = ax.plot(demonstrated[:, 1], demonstrated[:, 0], color=_DEMONSTRATED, linewidth=3.0,
                          linestyle="-", label="demonstrated", zorder=3, path_effects=_outlined(3.0))
        lines.append(line)
    if likely is not None:
        (line,) = ax.plot(likely[:, 1], likely[:, 0], color=_LIKELY, linewidth=2.0, linestyle="--",
                          label="most likely", zorder=4)
        lines.append(line)
    if start is None:
        start = demonstrated[0] if demonstrated is not None else None if likely is None else likely[0]
    if goal is None and demonstrated is not None:
        goal = demonstrated[-1]
    for cell, marker, size, label in ((start, "o", 9, "start"), (goal, "*", 15, "goal")):
        if cell is not None:
            (line,) = ax.plot([cell[1]], [cell[0]], linestyle="none", marker=marker, markersize=size,
                              markerfacecolor="white", markeredgecolor="black", markeredgewidth=1.2,
                              label=label, zorder=5)
            lines.append(line)
    if likely is not None and (goal is None or tuple(likely[-1]) != tuple(goal)):
        end = likely[-1]
        (line,) = ax.plot([end[1]], [end[0]], linestyle="none", marker="X", markersize=10,
                          markerfacecolor=_LIKELY, markeredgecolor="black", markeredgewidth=1.0,
                          label=_LIKELY_END, zorder=6)
        lines.append(line)
    return lines


# ----------------------------------------------------------------------------------------------
# figures


def path_figure(
    cost: Any,
    *,
    demonstrated: Any = None,
    likely: Any = None,
    forecast: Any = None,
    samples: Sequence[Any] = (),
    title: str = "",
    base: Any = None,
    channel_names: Sequence[str] | None = None,
    start: Any = None,
    goal: Any = None,
) -> Figure:
    """A cost map ``[H, W]`` with paths on it, and optionally the map and the forecast beside it.

    Panels, left to right:

    * **map** (only with ``base``): in colour when :func:`rgb_image` finds an image in ``base`` (an RGB
      image ``[H, W, 3]`` in ``[0, 1]`` such as :func:`terrain_image` gives; channels named red, green,
      blue; an image file's 3 or 4 channels), titled "map"; else channel 0 of the features ``[H, W, C]``
      in grey, titled ``channel_names[0]`` ("channel 0" without names);
    * **cost**: the cost map with a colour bar "cost", and the paths — ``demonstrated`` (solid white),
      ``likely`` (the most likely path, dashed) and ``samples`` (thin, translucent) — with the start
      (circle) and the goal (star; ``goal``, else the demonstrated path's last cell) and, where the most
      likely path ends elsewhere, its end (cross, "most likely path ends"), and a legend;
    * **forecast** (only with ``forecast``, expected visits ``[H, W]`` ≥ 0 as from
      :func:`~deepirl.navigation.planner.expected_visitation`): ``log10(visits / max)``, floored at
      ``log10(FORECAST_FLOOR)``, with colour bar "visits (log10, relative)" and the same paths.

    Paths are int ``[n, 2]`` ``(row, col)`` cells on the map; ``start`` and ``goal`` are ``(row, col)``
    cells (a forecast's, when no path was demonstrated; with one, they must be its first and last
    cells). ``title`` is the figure's title.
    """
    cost = _map2d(cost, "cost")
    shape = cost.shape
    demonstrated = None if demonstrated is None else _cells(demonstrated, shape, "demonstrated")
    likely = None if likely is None else _cells(likely, shape, "likely")
    samples = [_cells(s, shape, f"samples[{i}]") for i, s in enumerate(samples)]
    ends = {}
    for name, cell, index in (("start", start, 0), ("goal", goal, -1)):
        if cell is None:
            continue
        if np.ndim(cell) != 1 or np.size(cell) != 2:
            raise InputError(f"{name} must be one (row, col) cell, got {cell!r}")
        ends[name] = tuple(_cells(np.reshape(cell, (1, 2)), shape, name)[0].tolist())
        if demonstrated is not None and ends[name] != tuple(demonstrated[index].tolist()):
            raise InputError(f"{name} {ends[name]} is not the demonstrated path's {'first' if index == 0 else 'last'} "
                             f"cell {tuple(demonstrated[index].tolist())}")
    if base is not None:
        base_image, base_title, base_rgb = _base_image(base, shape, channel_names)
    elif channel_names is not None:
        raise InputError("channel_names names the channels of base, but no base was given")
    if forecast is not None:
        forecast = _map2d(forecast, "forecast", shape)
        if np.any(forecast < 0):
            raise InputError("forecast must hold non-negative expected visits")

    panels = 1 + (base is not None) + (forecast is not None)
    figure = new_figure(panels)
    axes = list(figure.subplots(1, panels, squeeze=False)[0])
    paths = {"demonstrated": demonstrated, "likely": likely, "samples": samples, **ends}

    if base is not None:
        ax = axes.pop(0)
        if base_rgb:
            ax.imshow(base_image, origin="upper", interpolation="nearest")
        else:
            image = ax.imshow(base_image, origin="upper", cmap="gray", interpolation="nearest")
            figure.colorbar(image, ax=ax, shrink=0.8, label=base_title)
        ax.set_title(base_title)
        _frame(ax, shape)

    ax = axes.pop(0)
    image = ax.imshow(cost, origin="upper", cmap=_COST_CMAP, interpolation="nearest")
    figure.colorbar(image, ax=ax, shrink=0.8, label="cost")
    ax.set_title("cost")
    lines = draw_paths(ax, **paths)
    _frame(ax, shape)
    if lines:
        legend = ax.legend(loc="best", fontsize="small", framealpha=0.85, facecolor="0.7")
        legend.set_zorder(10)

    if forecast is not None:
        ax = axes.pop(0)
        peak = float(forecast.max())
        relative = forecast / peak if peak > 0 else np.zeros_like(forecast)
        shown = np.log10(np.maximum(relative, FORECAST_FLOOR))
        image = ax.imshow(shown, origin="upper", cmap=_FORECAST_CMAP, interpolation="nearest",
                          vmin=math.log10(FORECAST_FLOOR), vmax=0.0)
        figure.colorbar(image, ax=ax, shrink=0.8, label="visits (log10, relative)")
        ax.set_title("forecast")
        draw_paths(ax, **paths)
        _frame(ax, shape)

    if title:
        figure.suptitle(title)
    return figure


def cost_maps_figure(costs: Mapping[str, Any], *, truth: Any = None, title: str = "") -> Figure:
    """Cost maps in a grid (at most :data:`MAX_COLUMNS` a row), each with its own colour bar "cost".

    ``costs`` maps panel titles to ``[H, W]`` cost maps — learned costs of several maps (any shapes),
    or with ``truth`` (``[H, W]``, first panel "true cost") learned costs of that one map, which must
    then all have its shape. ``title`` is the figure's title.
    """
    if not isinstance(costs, Mapping):
        raise InputError(f"costs must map titles to [H, W] cost maps, got {type(costs).__name__}")
    maps: list[tuple[str, np.ndarray]] = []
    shape = None
    if truth is not None:
        truth = _map2d(truth, "truth")
        shape = truth.shape
        maps.append(("true cost", truth))
    for key, value in costs.items():
        maps.append((str(key), _map2d(value, f"costs[{key!r}]", shape)))
    if not maps:
        raise InputError("costs holds no cost maps (and no truth was given)")

    columns = min(len(maps), MAX_COLUMNS)
    rows = math.ceil(len(maps) / columns)
    figure = new_figure(columns, rows)
    for i, (panel_title, cost) in enumerate(maps):
        ax = figure.add_subplot(rows, columns, i + 1)
        image = ax.imshow(cost, origin="upper", cmap=_COST_CMAP, interpolation="nearest")
        figure.colorbar(image, ax=ax, shrink=0.8, label="cost")
        ax.set_title(panel_title)
        _frame(ax, cost.shape)
    if title:
        figure.suptitle(title)
    return figure


def terrain_image(features: Any, colours: Sequence[Sequence[float]]) -> np.ndarray:
    """An RGB image ``float [H, W, 3]`` in ``[0, 1]`` of one-hot terrain channels.

    The first ``len(colours)`` channels of ``features`` (``[H, W, C]``) are the terrains; a cell is
    coloured as the first of them that is set (> 0.5), black when none is. ``colours`` is ``[K, 3]``:
    integers in ``0..255`` (as :data:`~deepirl.navigation.town.TERRAIN_COLOURS`) or floats in ``[0, 1]``.
    """
    palette = np.asarray(colours)
    if palette.ndim != 2 or palette.shape[1] != 3 or palette.shape[0] < 1:
        raise InputError(f"colours must be a non-empty [K, 3] list of RGB colours, got shape {palette.shape}")
    if np.issubdtype(palette.dtype, np.integer):
        if palette.min() < 0 or palette.max() > 255:
            raise InputError("colours given as integers must lie in 0..255")
        palette = palette.astype(np.float64) / 255.0
    elif np.issubdtype(palette.dtype, np.floating):
        if not np.all(np.isfinite(palette)) or palette.min() < 0.0 or palette.max() > 1.0:
            raise InputError("colours given as floats must lie in [0, 1] (or give integers 0..255)")
        palette = palette.astype(np.float64)
    else:
        raise InputError(f"colours must be numbers, got {palette.dtype}")
    try:
        features = np.asarray(features, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(f"features must be a numeric [H, W, C] map: {error}") from None
    count = palette.shape[0]
    if features.ndim != 3 or features.shape[2] < count:
        raise InputError(
            f"features must be an [H, W, C] map with at least the {count} terrain channels of colours, "
            f"got shape {features.shape}"
        )
    terrain = features[..., :count]
    if not np.all(np.isfinite(terrain)):
        raise InputError("features' terrain channels hold non-finite values")
    is_set = terrain > 0.5
    index = np.argmax(is_set, axis=-1)
    return np.where(is_set.any(axis=-1)[..., None], palette[index], 0.0)


def nll_curve_figure(
    history: Sequence[Mapping[str, Any]],
    *,
    constant_val: float | None = None,
    constant_train: float | None = None,
    title: str = "",
) -> Figure:
    """NLL per move against epoch: "train" and, where recorded, "held-out" (``val_nll``).

    ``history`` is the training record, one mapping per epoch with ``"epoch"``, ``"train_nll"`` and
    optionally ``"val_nll"`` (as :class:`~deepirl.navigation.train` keeps). The best constant cost's
    NLL is drawn as dashed horizontal lines ("constant cost (train)", "constant cost (held-out)") in
    the colour of its curve; the epoch of least held-out NLL is marked with a star and a dotted line
    ("best held-out (epoch N)").
    """
    if isinstance(history, (str, bytes, Mapping)) or not isinstance(history, Sequence) or not history:
        raise InputError("history must be a non-empty list of {'epoch', 'train_nll', 'val_nll'?} records")
    epochs, train, val_epochs, val = [], [], [], []
    for i, record in enumerate(history):
        if not isinstance(record, Mapping) or "epoch" not in record or "train_nll" not in record:
            raise InputError(f"history[{i}] must be a mapping with 'epoch' and 'train_nll', got {record!r}")
        try:
            epoch, nll = float(record["epoch"]), float(record["train_nll"])
            held_out = record.get("val_nll")
            held_out = None if held_out is None else float(held_out)
        except (TypeError, ValueError):
            raise InputError(f"history[{i}] must hold numbers, got {record!r}") from None
        epochs.append(epoch)
        train.append(nll)
        if held_out is not None:
            val_epochs.append(epoch)
            val.append(held_out)
    for name, value in (("constant_val", constant_val), ("constant_train", constant_train)):
        if value is not None and not (isinstance(value, (int, float, np.number)) and math.isfinite(float(value))):
            raise InputError(f"{name} must be a finite number, got {value!r}")

    figure = new_figure(1)
    ax = figure.add_subplot()
    ax.plot(epochs, train, color=_TRAIN, marker="o", markersize=3, label="train")
    if constant_train is not None:
        ax.axhline(float(constant_train), color=_TRAIN, linestyle="--", linewidth=1.0, label="constant cost (train)")
    if val:
        ax.plot(val_epochs, val, color=_HELD_OUT, marker="o", markersize=3, label="held-out")
        best = int(np.nanargmin(val)) if np.any(np.isfinite(val)) else None
        if best is not None:
            best_epoch = val_epochs[best]
            shown = int(best_epoch) if float(best_epoch).is_integer() else best_epoch
            ax.axvline(best_epoch, color="0.5", linestyle=":", linewidth=1.0, zorder=1)
            ax.plot([best_epoch], [val[best]], linestyle="none", marker="*", markersize=14, color=_HELD_OUT,
                    markeredgecolor="black", label=f"best held-out (epoch {shown})", zorder=4)
    if constant_val is not None:
        ax.axhline(float(constant_val), color=_HELD_OUT, linestyle="--", linewidth=1.0,
                   label="constant cost (held-out)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("NLL per move")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return figure
