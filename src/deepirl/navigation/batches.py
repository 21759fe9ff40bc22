"""The training data of the navigation model, padded into buckets and cut into batches.

Each map is padded (edge replication, :func:`deepirl.navigation.network.pad_map`) to its *bucket*,
both sides rounded up to a multiple of ``bucket``, with a validity mask; its paths are grouped by
goal, and each goal's paths summed into one pair of sparse count maps (:class:`GoalCounts`), since a
goal's likelihood reads its paths only through them. A batch (:func:`batch_arrays`) holds maps of
one bucket, padded to ``batch`` maps by repeating maps whose goals are left out and to a power-of-two
number of goals (goals of weight 0): so one compiled step serves every batch of a bucket shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .data import Dataset
from .network import pad_map
from .paths import path_counts

__all__ = ["GoalCounts", "PreparedMap", "bucket_shape", "prepare_maps", "batch_indices", "batch_arrays"]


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


def batch_indices(prepared: Sequence[PreparedMap], batch: int, rng: np.random.Generator | None) -> list[list[int]]:
    """Indices of ``prepared`` in batches of at most ``batch`` maps of one bucket shape; shuffled with ``rng``."""
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for index, item in enumerate(prepared):
        by_shape.setdefault(item.valid.shape, []).append(index)
    batches = []
    for indices in by_shape.values():
        if rng is not None:
            indices = list(rng.permutation(indices))
        batches += [indices[i:i + batch] for i in range(0, len(indices), batch)]
    if rng is not None:
        batches = [batches[i] for i in rng.permutation(len(batches))]
    return batches


def batch_arrays(prepared: Sequence[PreparedMap], indices: Sequence[int], batch: int, dtype: Any) -> dict[str, np.ndarray]:
    """The arrays of one step: ``batch`` maps (repeated to fill) and their goals, padded to a power of two."""
    chosen = [prepared[i] for i in indices]
    filled = (chosen * batch)[:batch] if len(chosen) < batch else chosen
    goals = [(m, goal) for m, item in enumerate(chosen) for goal in item.goals]
    count = 1 << max(0, math.ceil(math.log2(max(len(goals), 1))))
    shape = chosen[0].valid.shape
    goal_map = np.zeros(count, np.int32)
    goal_cell = np.zeros((count, 2), np.int32)
    left = np.zeros((count, *shape), dtype)
    entered = np.zeros((count, *shape), dtype)
    for g, (m, goal) in enumerate(goals):
        goal_map[g], goal_cell[g] = m, goal.goal
        left[g], entered[g] = goal.dense(shape, dtype)
    first = goals[0][1].goal if goals else (0, 0)
    goal_cell[len(goals):] = first  # padding goals: weight 0 (no counts), a valid cell of map 0
    return {
        "features": np.stack([item.features for item in filled]).astype(dtype),
        "valid": np.stack([item.valid for item in filled]),
        "goal_map": goal_map, "goal_cell": goal_cell, "left": left, "entered": entered,
        "moves": np.asarray(sum(goal.moves for _, goal in goals), dtype),
    }
