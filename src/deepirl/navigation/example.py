"""The example that ships: a dataset of synthetic towns with paths sampled from the model itself.

:func:`town_dataset` builds ``num_maps`` towns (:func:`deepirl.navigation.town.make_town`, seeds
``seed, seed + 1, …``), picks start and goal pairs on pavement and grass, and samples each path from
the goal-conditioned soft policy of the towns' true cost (SPEC §14: the same model the learner
fits). A sample that has not reached its goal within the step cap is drawn again (at most
``tries`` times per pair; it is then dropped and counted). ``deepirl town`` writes the result in
the own-data format, with ``true_cost/NAME.npy`` beside it for scoring.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..validation import check_int
from .data import Dataset, dataset_from_arrays
from ..planning.goal.grid_moves import check_connectivity
from .paths import sample_paths
from .town import Town, TownConfig, make_town, sample_endpoints
from .terrain import TOWN_CHANNELS

__all__ = ["TownDataset", "town_dataset", "map_name"]


def map_name(index: int) -> str:
    """The name of the ``index``-th town's map: ``town000``, ``town001``, …"""
    return f"town{index:03d}"


@dataclass(frozen=True)
class TownDataset:
    """The dataset, the towns it was drawn from (their true costs), and the pairs that were dropped."""

    dataset: Dataset
    towns: dict[str, Town]
    dropped: int

    def true_costs(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(town.cost) for name, town in self.towns.items()}


def town_dataset(
    num_maps: int = 24,
    paths_per_map: int = 6,
    *,
    seed: int = 0,
    config: TownConfig | None = None,
    connectivity: int = 8,
    discount: float = 0.99,
    tries: int = 5,
) -> TownDataset:
    """``num_maps`` towns with ``paths_per_map`` demonstrated paths each, reproducible from ``seed``.

    Args:
        num_maps: the number of towns (maps ``town000``, ``town001``, ...), at least 1.
        paths_per_map: start-goal pairs drawn per town (paths ``NAME-0``, ``NAME-1``, ...), at least 1.
        seed: town ``i`` is ``make_town(config, seed + i)``; also seeds its pairs and the samples.
        config: the towns' :class:`~deepirl.navigation.town.TownConfig`; None: the default.
        connectivity: 8 or 4, the moves of the sampled paths.
        discount: gamma of the soft values the paths are sampled from.
        tries: samples drawn per pair before it is dropped, at least 1.

    Returns:
        The :class:`TownDataset`: the dataset, the towns by map name, and the number of dropped pairs.
    """
    num_maps = check_int("num_maps", num_maps, 1)
    paths_per_map = check_int("paths_per_map", paths_per_map, 1)
    tries = check_int("tries", tries, 1)
    connectivity = check_connectivity(connectivity)
    config = TownConfig() if config is None else config
    key = jax.random.key(check_int("seed", seed, 0))
    maps, paths, towns, dropped = {}, {}, {}, 0
    for index in range(num_maps):
        name = map_name(index)
        town = make_town(config, seed + index)
        towns[name], maps[name] = town, np.asarray(town.features)
        reward = -jnp.asarray(town.cost, jnp.float32)
        valid = jnp.ones(town.shape, bool)
        for number, (start, goal) in enumerate(sample_endpoints(town, paths_per_map, seed + index)):
            for _ in range(tries):
                key, draw = jax.random.split(key)
                cells = sample_paths(draw, reward, valid, start, goal, 1, connectivity=connectivity, discount=discount)[0]
                if tuple(cells[-1]) == tuple(goal) and len(cells) >= 2:
                    paths[f"{name}-{number}"] = (name, cells)
                    break
            else:
                dropped += 1
    if not paths:
        raise InputError("no sampled path reached its goal; raise the step cap or the costs")
    dataset = dataset_from_arrays(maps, paths, channels=TOWN_CHANNELS, connectivity=connectivity)
    return TownDataset(dataset, towns, dropped)
