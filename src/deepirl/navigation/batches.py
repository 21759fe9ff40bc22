"""The training data of the navigation model, padded into buckets and cut into batches.

Each map is padded (edge replication, :func:`deepirl.navigation.network_inputs.pad_map`) to its *bucket*,
both sides rounded up to a multiple of ``bucket``, with a validity mask; its paths are grouped by
goal, and each goal's paths summed into one pair of sparse count maps (:class:`GoalCounts`), since a
goal's likelihood reads its paths only through them. A step takes a batch of *goals* from the maps
of one bucket shape (:func:`goal_batches`): an epoch is one pass over every goal, so one map
with 300 paths gets as many steps as 300 maps with one path each. A batch's arrays
(:func:`goal_batch_arrays`) hold its goals, padded to a fixed count by inactive goals, and the
distinct maps they lie on, padded to the next of 1, 2, 4, 6, 8, 12, 16, ... (:func:`map_slots`): so
one compiled step serves every batch of a bucket shape and map count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .data import Dataset
from .network_inputs import pad_map
from .paths import path_counts

__all__ = ["GoalCounts", "PreparedMap", "bucket_shape", "prepare_maps", "goal_batches", "goal_batch_arrays",
           "count_goals", "map_slots"]


@dataclass(frozen=True)
class GoalCounts:
    """The paths of one map that end in ``goal``: their summed ``left``/``entered`` counts, kept sparse
    (the cells a path visits, ``[n, 2]``, with their counts) so that a dataset of many paths takes
    memory in proportion to its moves, not to paths times cells; :meth:`dense` draws them on the
    bucket-sized ``[Hb, Wb]`` grid when a batch is built."""

    goal: tuple[int, int]
    cells: np.ndarray  # int32 [n, 2]: every cell with a nonzero count
    left_counts: np.ndarray  # [n]
    entered_counts: np.ndarray  # [n]
    moves: int
    paths: int

    @classmethod
    def of(cls, goal: tuple[int, int], left: np.ndarray, entered: np.ndarray, moves: int, paths: int) -> GoalCounts:
        cells = np.argwhere((left != 0) | (entered != 0)).astype(np.int32)
        rows, cols = cells[:, 0], cells[:, 1]
        return cls(goal, cells, left[rows, cols].astype(np.float32), entered[rows, cols].astype(np.float32), moves, paths)

    def dense(self, shape: tuple[int, int], dtype: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(left, entered)`` as ``[H, W]`` arrays of ``dtype``."""
        left, entered = np.zeros(shape, dtype), np.zeros(shape, dtype)
        left[self.cells[:, 0], self.cells[:, 1]] = self.left_counts
        entered[self.cells[:, 0], self.cells[:, 1]] = self.entered_counts
        return left, entered


@dataclass(frozen=True)
class PreparedMap:
    """One map padded to its bucket: ``features [Hb, Wb, C]``, ``valid [Hb, Wb]``, its goals' counts."""

    name: str
    features: np.ndarray
    valid: np.ndarray
    goals: tuple[GoalCounts, ...]

    @property
    def moves(self) -> int:
        return sum(goal.moves for goal in self.goals)


def bucket_shape(height: int, width: int, bucket: int) -> tuple[int, int]:
    """``(height, width)`` rounded up to multiples of ``bucket``."""
    return (-(-height // bucket) * bucket, -(-width // bucket) * bucket)


def _goal_counts(paths: Sequence[Any], shape: tuple[int, int], connectivity: int) -> tuple[GoalCounts, ...]:
    by_goal: dict[tuple[int, int], list[Any]] = {}
    for path in paths:
        by_goal.setdefault(tuple(int(v) for v in path.goal), []).append(path)
    counts = []
    for goal, group in sorted(by_goal.items()):
        left = np.zeros(shape)
        entered = np.zeros(shape)
        for path in group:
            path_left, path_entered = path_counts(path.cells, shape, connectivity=connectivity)
            left += path_left
            entered += path_entered
        counts.append(GoalCounts.of(goal, left, entered, sum(p.num_moves for p in group), len(group)))
    return tuple(counts)


def prepare_maps(dataset: Dataset, bucket: int, *, with_paths_only: bool = True) -> list[PreparedMap]:
    """Every map of ``dataset`` (with at least one path, unless told otherwise) padded to its bucket."""
    prepared = []
    for name, features in dataset.maps.items():
        paths = dataset.paths_on(name)
        if with_paths_only and not paths:
            continue
        shape = bucket_shape(features.shape[0], features.shape[1], bucket)
        if shape == tuple(features.shape[:2]):  # already a bucket's size: the dataset's array, not a copy
            padded, valid = np.asarray(features), np.ones(shape, bool)
        else:
            padded, valid = (np.asarray(a) for a in pad_map(features, *shape))
        prepared.append(PreparedMap(name, padded, valid, _goal_counts(paths, shape, dataset.connectivity)))
    return prepared


def goal_batches(prepared: Sequence[PreparedMap], goals_per_step: int,
                 rng: np.random.Generator | None) -> list[list[tuple[int, int]]]:
    """Every goal of ``prepared`` once, as ``(map index, goal index)``, in batches of at most
    ``goals_per_step`` goals of one bucket shape.

    With ``rng`` the maps of a bucket shape are shuffled, and each map's goals, and the goals are laid
    out map after map before being cut into batches: a step then holds the goals of a few maps (a map
    with many goals is spread over several steps, several maps with few goals share one), so the
    network runs on about as many maps per epoch as there are maps, not once per goal — drawing each
    goal from any map made an epoch of the 24-town example 5x slower, all of it in the network. The
    batches' order is shuffled too; without ``rng`` everything comes in map order (evaluation). A
    shape's goals are cut into ``ceil(n / goals_per_step)`` batches whose sizes differ by at most one,
    so little padding is solved.
    """
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for m, item in enumerate(prepared):
        by_shape.setdefault(item.valid.shape, []).append(m)
    batches: list[list[tuple[int, int]]] = []
    for maps in by_shape.values():
        if rng is not None:
            maps = [maps[i] for i in rng.permutation(len(maps))]
        refs = []
        for m in maps:
            goals = range(len(prepared[m].goals))
            refs += [(m, int(g)) for g in (rng.permutation(len(goals)) if rng is not None else goals)]
        count = -(-len(refs) // goals_per_step)
        bounds = np.linspace(0, len(refs), count + 1).round().astype(int)
        batches += [refs[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    if rng is not None:
        batches = [batches[i] for i in rng.permutation(len(batches))]
    return batches


def map_slots(maps: int) -> int:
    """The map slots of a step on ``maps`` distinct maps: the least of 1, 2, 4, 6, 8, 12, 16, 24, ...
    (powers of two, and three times those from 2 on) that holds them. The network runs on every slot
    and the padding slots repeat a map, so the padding is wasted work: at most a third of the slots
    here, where padding to a power of two wasted up to half (5 maps, the usual step of 16 goals on
    maps of 4 paths, took 8 slots: 45 % of an epoch's network runs were padding). Few sizes, since
    each is compiled once: 3 maps take 4 slots, as a third size for steps of 3 and 4 maps (the
    24-town example) cost more compiling than the padding it saved."""
    maps = max(int(maps), 1)
    power = 1 << (maps - 1).bit_length()  # the least power of two >= maps
    three_quarters = 3 * power // 4  # three times the power of two below it
    return three_quarters if maps <= three_quarters and power >= 8 else power


def goal_batch_arrays(prepared: Sequence[PreparedMap], refs: Sequence[tuple[int, int]], goals_per_step: int,
                      dtype: Any) -> dict[str, np.ndarray]:
    """The arrays of one step over the goals ``refs`` (:func:`goal_batches`).

    ``features [M, Hb, Wb, C]`` and ``valid [M, Hb, Wb]`` hold the distinct maps of the goals (the
    network runs once per map, however many goals it has), ``M`` padded to :func:`map_slots` by
    repeating the first; ``goal_map [G]``, ``goal_cell [G, 2]``, ``left``/``entered [G, Hb, Wb]`` and ``active
    [G]`` the goals, padded to ``G = goals_per_step`` by inactive goals (no counts, the first goal's
    cell): so one compiled step serves every batch of a bucket shape and map count.
    """
    maps = list(dict.fromkeys(m for m, _ in refs))
    slot = {m: k for k, m in enumerate(maps)}
    slots = map_slots(len(maps))
    filled = (maps * slots)[:slots]
    shape = prepared[maps[0]].valid.shape
    count = max(goals_per_step, len(refs))
    goal_map = np.zeros(count, np.int32)
    goal_cell = np.zeros((count, 2), np.int32)
    left = np.zeros((count, *shape), dtype)
    entered = np.zeros((count, *shape), dtype)
    active = np.zeros(count, bool)
    moves = 0
    for k, (m, g) in enumerate(refs):
        goal = prepared[m].goals[g]
        goal_map[k], goal_cell[k], active[k] = slot[m], goal.goal, True
        left[k], entered[k] = goal.dense(shape, dtype)
        moves += goal.moves
    goal_cell[len(refs):] = goal_cell[0]
    return {
        "features": np.stack([prepared[m].features for m in filled]).astype(dtype),
        "valid": np.stack([prepared[m].valid for m in filled]),
        "goal_map": goal_map, "goal_cell": goal_cell, "left": left, "entered": entered, "active": active,
        "moves": np.asarray(moves, dtype),
    }


def count_goals(prepared: Sequence[PreparedMap]) -> int:
    """The number of goals (solves) of one pass over ``prepared``."""
    return sum(len(item.goals) for item in prepared)

