"""A benchmark world drawn: its true reward map with its objects (Objectworld) or cell colours
(Binaryworld) on top, alone or as the overlay of :func:`deepirl.figures.reward_maps_figure`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ...figures import colour_palette, draw_reward_map, marker_area, new_figure
from .binaryworld import Binaryworld
from .objectworld import Objectworld
from .world import GridWorld

__all__ = ["draw_world", "world_figure", "draw_overlay", "world_overlay"]

_BLUE, _RED = "#1f5fd6", "#d62728"


def _draw_objects(ax: Axes, world: Objectworld) -> None:
    """Objects as discs: an outer-colour disc with a smaller inner-colour disc on top (a ring and a centre)."""
    outer = np.asarray(world.outer_colour)
    inner = np.asarray(world.inner_colour)
    rows, cols = np.nonzero(outer >= 0)
    outer_palette = colour_palette(world.config.num_outer)
    inner_palette = colour_palette(world.config.num_inner)
    area = marker_area(ax, world.width)
    ax.scatter(cols, rows, s=area, c=[outer_palette[o] for o in outer[rows, cols]], edgecolors="black", linewidths=0.5)
    ax.scatter(cols, rows, s=area / 3.0, c=[inner_palette[i] for i in inner[rows, cols]], edgecolors="white", linewidths=0.5)


def _draw_colours(ax: Axes, world: Binaryworld) -> None:
    """Each cell's colour as a small dot, blue or red."""
    blue = np.asarray(world.blue)
    area = marker_area(ax, world.width) / 4.0
    for mask, colour in ((blue, _BLUE), (~blue, _RED)):
        rows, cols = np.nonzero(mask)
        ax.scatter(cols, rows, s=area, c=colour, linewidths=0)


def draw_overlay(ax: Axes, world: GridWorld) -> None:
    """What the world is made of: objects (Objectworld) or cell colours (Binaryworld); else nothing."""
    if isinstance(world, Objectworld):
        _draw_objects(ax, world)
    elif isinstance(world, Binaryworld):
        _draw_colours(ax, world)


def draw_world(ax: Axes, world: GridWorld, *, title: str = "") -> Any:
    """A world's true reward map with its objects (Objectworld) or cell colours (Binaryworld) on top."""
    reward = np.asarray(world.reward_map)
    image = draw_reward_map(ax, reward, vmin=float(reward.min()), vmax=float(reward.max()), title=title)
    draw_overlay(ax, world)
    return image


def world_figure(world: GridWorld, *, title: str = "") -> Figure:
    """One panel: :func:`draw_world` with a colour bar of the reward."""
    figure = new_figure(1)
    ax = figure.add_subplot()
    image = draw_world(ax, world, title=title)
    figure.colorbar(image, ax=ax, shrink=0.8, label="true reward")
    return figure


def world_overlay(world: GridWorld) -> Callable[[Axes], None]:
    """``overlay(ax)`` drawing ``world``'s objects or colours: :func:`deepirl.figures.reward_maps_figure`'s ``overlay``."""
    return functools.partial(draw_overlay, world=world)
