"""Figures: reward maps side by side (as the paper's Figures 2-4 and 7), and what every figure shares
(a figure of panels, markers a cell wide, colours, saving). A benchmark world's own drawing is
:mod:`deepirl.paper.benchmarks.world_figures`'.

Reward maps are drawn in grey on one colour scale, white high and black low, as in the paper.
Figures are built with matplotlib's object API and the Agg canvas — no pyplot, no global backend
state — so they work headless and in parallel workers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .errors import InputError

__all__ = ["draw_reward_map", "reward_maps_figure", "save_figure", "colour_palette", "new_figure", "marker_area"]

#: Inches per panel side.
PANEL_INCHES = 4.0
#: Marker diameter as a fraction of a cell.
MARKER_FRACTION = 0.6
_REWARD_CMAP = "gray"  # white = high, black = low


def colour_palette(count: int) -> list[tuple[float, float, float, float]]:
    """``count`` distinguishable object colours (tab10, or tab20 beyond ten)."""
    cmap = colormaps["tab10" if count <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(count)]


def new_figure(columns: int, rows: int = 1, *, width: float = PANEL_INCHES, height: float = PANEL_INCHES,
               title_inches: float = 0.4) -> Figure:
    """A figure of ``columns x rows`` panels of ``width x height`` inches (and ``title_inches`` for its
    title), drawn by Agg without pyplot: nothing global is touched, so figures can be made in threads."""
    figure = Figure(figsize=(width * columns, height * rows + title_inches), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _as_map(reward: Any, shape: tuple[int, int] | None, name: str) -> np.ndarray:
    """A reward as an ``[H, W]`` array; ``[S]`` vectors need ``shape``."""
    reward = np.asarray(reward, dtype=np.float64)
    if reward.ndim == 3 and reward.shape[2] == 1:
        reward = reward[..., 0]
    if reward.ndim == 1 and shape is not None and reward.size == shape[0] * shape[1]:
        reward = reward.reshape(shape)
    if reward.ndim != 2 or (shape is not None and reward.shape != shape):
        expected = f"{shape}" if shape is not None else "[H, W]"
        raise InputError(f"{name} must be a reward map of shape {expected}, got {reward.shape}")
    if not np.all(np.isfinite(reward)):
        raise InputError(f"{name} holds non-finite values")
    return reward


def marker_area(ax: Axes, cells: int) -> float:
    """Scatter marker area (points²) for a marker :data:`MARKER_FRACTION` of a cell wide, on a map ``cells`` wide."""
    width_points = ax.get_position().width * ax.figure.get_figwidth() * 72.0
    return (MARKER_FRACTION * width_points / cells) ** 2


def draw_reward_map(ax: Axes, reward_map: Any, *, vmin: float, vmax: float, title: str = "") -> Any:
    """One reward map ``[H, W]`` on ``ax``, rows downwards (row 0 at the top), on ``[vmin, vmax]``."""
    image = ax.imshow(np.asarray(reward_map), cmap=_REWARD_CMAP, vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return image


def _normalised(reward_map: np.ndarray) -> np.ndarray:
    low, high = reward_map.min(), reward_map.max()
    return np.zeros_like(reward_map) if high == low else (reward_map - low) / (high - low)


def reward_maps_figure(
    true_reward: Any,
    learned: Mapping[str, Any] | Sequence[Any],
    *,
    normalise: bool = False,
    true_title: str = "ground truth",
    overlay: Callable[[Axes], None] | None = None,
) -> Figure:
    """Ground truth and learned reward maps side by side, on one colour scale (white high, black low).

    ``learned`` maps titles to rewards (``[H, W]``, or ``[S]`` row-major), or is a sequence of them
    (titled "learned 1", …). The shared scale spans all maps. MaxEnt IRL identifies a reward only up
    to shift and scale, so ``normalise=True`` first min-max scales every map to [0, 1] — still one
    scale, now comparing shapes. ``overlay(ax)`` draws on the ground truth's panel (a benchmark
    world's objects or colours: :func:`deepirl.paper.benchmarks.world_figures.world_overlay`).
    """
    truth = _as_map(true_reward, None, "true_reward")
    items = list(learned.items()) if isinstance(learned, Mapping) else [(f"learned {i + 1}", r) for i, r in enumerate(learned)]
    maps = [(true_title, truth)] + [(str(t), _as_map(r, truth.shape, f"learned reward {t!r}")) for t, r in items]
    if normalise:
        maps = [(t, _normalised(m)) for t, m in maps]
    vmin = min(float(m.min()) for _, m in maps)
    vmax = max(float(m.max()) for _, m in maps)
    figure = new_figure(len(maps))
    axes = figure.subplots(1, len(maps), squeeze=False)[0]
    for ax, (title, reward_map) in zip(axes, maps):
        image = draw_reward_map(ax, reward_map, vmin=vmin, vmax=vmax, title=title)
    if overlay is not None:
        overlay(axes[0])
    figure.colorbar(image, ax=list(axes), shrink=0.8, label="normalised reward" if normalise else "reward")
    return figure


def save_figure(figure: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write ``figure`` (format from the suffix, e.g. ``.png``); returns the path."""
    path = Path(path)
    figure.savefig(path, dpi=dpi)
    return path
