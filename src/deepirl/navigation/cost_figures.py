"""Figures for the navigation model: cost maps with demonstrated and planned paths, forecasts and
the training curve (what a map itself looks like as a picture: :mod:`deepirl.navigation.map_images`).

Conventions (as in :mod:`deepirl.planning.goal.grid_moves`): a map is ``[H, W, C]``, a cell is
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
from ..figures import new_figure
from .map_images import base_image

__all__ = ["path_figure", "cost_maps_figure", "nll_curve_figure", "draw_paths", "FORECAST_FLOOR"]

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
      :func:`~deepirl.planning.goal.grid_policy.expected_visitation`): ``log10(visits / max)``, floored at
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
        base_picture, base_title, base_rgb = base_image(base, shape, channel_names)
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
            ax.imshow(base_picture, origin="upper", interpolation="nearest")
        else:
            image = ax.imshow(base_picture, origin="upper", cmap="gray", interpolation="nearest")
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


def nll_curve_figure(
    history: Sequence[Mapping[str, Any]],
    *,
    constant_val: float | None = None,
    constant_train: float | None = None,
    title: str = "",
) -> Figure:
    """NLL per move against epoch: "train" and, where recorded, "held-out" (``val_nll``).

    ``history`` is the training record, one mapping per epoch with ``"epoch"``, ``"train_nll"`` and
    optionally ``"val_nll"`` (as :class:`~deepirl.navigation.fit` keeps). The best constant cost's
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
