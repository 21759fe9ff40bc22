"""What a cell of a synthetic town is and what it costs: the feature channels of a town map (five
one-hot terrains and the slope), the true cost of each cell (:func:`true_cost`, a function of the
cell's own features alone) and the terrains' colours for figures. The towns themselves are laid out
by :mod:`deepirl.navigation.town`.

Pedestrians: pavement is cheapest, grass next, roads can be crossed but cost, rough ground is slow,
buildings are effectively (but finitely) impassable; every cell on a slope costs :data:`SLOPE_COST`
times its slope more, buildings excepted.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import InputError

__all__ = [
    "TOWN_CHANNELS",
    "TERRAINS",
    "ROAD",
    "PAVEMENT",
    "GRASS",
    "ROUGH",
    "BUILDING",
    "SLOPE_CHANNEL",
    "TRUE_COST",
    "SLOPE_COST",
    "TERRAIN_COLOURS",
    "true_cost",
    "town_channels_text",
]

#: The feature channels of a town map, in order: five one-hot terrain channels (exactly one is 1 in
#: every cell), then the continuous slope in ``[0, 1]``.
TOWN_CHANNELS: tuple[str, ...] = ("road", "pavement", "grass", "rough", "building", "slope")
#: The terrain kinds; :attr:`Town.terrain` holds the index into this tuple.
TERRAINS: tuple[str, ...] = TOWN_CHANNELS[:5]
ROAD, PAVEMENT, GRASS, ROUGH, BUILDING = range(5)
#: Index of the slope channel in :attr:`Town.features`.
SLOPE_CHANNEL = 5

#: The base true cost of one cell of each terrain (for a pedestrian). Every passable cost is well
#: above the entropy of the moves (log 8 = 2.08): with discount gamma a walker L moves from its goal
#: heads for it only while c L < (c - log 8) / (1 - gamma), about L < 65 moves for c = 6 and gamma =
#: 0.99 (docs/own-data.md, "Discount and distance"); cheaper cells would make distant walkers wander.
TRUE_COST: Mapping[str, float] = {
    "road": 9.0,  # crossing allowed, but costly
    "pavement": 6.0,  # cheapest
    "grass": 7.0,
    "rough": 12.0,
    "building": 40.0,  # effectively impassable, but finite
}
#: Added cost per unit of slope on every non-building cell.
SLOPE_COST = 4.0

#: An RGB colour (0..255) per terrain, in :data:`TERRAINS` order, for figures.
TERRAIN_COLOURS: tuple[tuple[int, int, int], ...] = (
    (95, 95, 100),  # road: asphalt grey
    (205, 200, 185),  # pavement: pale stone
    (110, 175, 80),  # grass: green
    (160, 130, 75),  # rough: brown
    (170, 75, 60),  # building: brick red
)

_COST_TABLE = np.array([TRUE_COST[name] for name in TERRAINS], dtype=np.float64)


def true_cost(features) -> np.ndarray:
    """The true cost ``[..., H, W]`` of town ``features`` ``[..., H, W, 6]`` (the :data:`TOWN_CHANNELS`).

    Per cell: ``sum_k TRUE_COST[k] * features[k]`` over the terrain channels, plus
    ``SLOPE_COST * slope * (1 - building)``; a function of the cell's own features alone. float64.
    """
    f = np.asarray(features, dtype=np.float64)
    if f.ndim < 1 or f.shape[-1] != len(TOWN_CHANNELS):
        raise InputError(f"town features must have {len(TOWN_CHANNELS)} channels {TOWN_CHANNELS} last, got shape {f.shape}")
    if not np.all(np.isfinite(f)):
        raise InputError("town features must be finite")
    base = f[..., :SLOPE_CHANNEL] @ _COST_TABLE
    return base + SLOPE_COST * f[..., SLOPE_CHANNEL] * (1.0 - f[..., BUILDING])


def town_channels_text() -> str:
    """The channel names as the lines of a ``channels.txt`` (one name per line, in feature order)."""
    return "".join(f"{name}\n" for name in TOWN_CHANNELS)
