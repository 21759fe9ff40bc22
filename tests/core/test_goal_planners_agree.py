"""The goal-conditioned planner's two forms of the paper's Algorithm 2 agree: on grid maps
(deepirl.planning.goal.goal_values, the own-data model's) and on any tabular MDP
(deepirl.planning.goal.goal_soft_value_iteration), on the same map written as a tabular MDP."""

from __future__ import annotations

import numpy as np
import pytest

from deepirl.mdp import TabularMDP
from deepirl.planning.goal import goal_soft_value_iteration, goal_values, moves


def _as_tabular(valid: np.ndarray, connectivity: int, discount: float) -> TabularMDP:
    """The map's cells as states ``row * W + col`` and its moves as actions, plus one sink state: a move
    that does not exist on the map (off it, or into an invalid cell) leads there, and nothing leaves
    it, so its value stays ``-inf`` and such a move adds nothing to a cell's log-sum."""
    height, width = valid.shape
    offsets = moves(connectivity)
    sink = height * width
    successors = np.full((sink + 1, len(offsets), 1), sink, np.int32)
    for row in range(height):
        for col in range(width):
            for action, (d_row, d_col) in enumerate(offsets):
                to_row, to_col = row + d_row, col + d_col
                if valid[row, col] and 0 <= to_row < height and 0 <= to_col < width and valid[to_row, to_col]:
                    successors[row * width + col, action, 0] = to_row * width + to_col
    return TabularMDP(successors, np.ones(successors.shape), discount=discount)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_the_grid_planner_gives_the_tabular_algorithm_2s_values(x64, connectivity):
    rng = np.random.default_rng(connectivity)
    valid = np.ones((5, 7), bool)
    valid[2, 1:5] = False  # a wall: the cells behind it reach the goal the long way round
    valid[4, 0] = False
    reward = -rng.uniform(0.1, 2.0, valid.shape)
    goal, discount = (4, 6), 0.9
    grid = goal_values(reward, valid, goal, connectivity=connectivity, discount=discount, tol=1e-13)
    assert bool(grid.converged)
    # A fixed number of sweeps, not a tolerance: the sink's stand-in for -inf moves by a huge amount
    # every sweep. 400 sweeps at 0.9 leave the values within 0.9**400 of the fixed point.
    tabular = goal_soft_value_iteration(_as_tabular(valid, connectivity, discount), np.append(reward.ravel(), 0.0),
                                        goal[0] * valid.shape[1] + goal[1], discount=discount, horizon=400)
    tabular_values = np.asarray(tabular.v)[:-1].reshape(valid.shape)
    grid_values = np.asarray(grid.values)
    assert np.array_equal(np.isfinite(grid_values), valid) and np.array_equal(np.isfinite(tabular_values), valid)
    np.testing.assert_allclose(grid_values[valid], tabular_values[valid], rtol=1e-10, atol=1e-10)
