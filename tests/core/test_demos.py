"""Demonstrations: builders refuse what they would silently change; validate checks the dynamics."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import deepirl
from deepirl.demos import _grid_transitions_numpy, _move_probabilities

D = deepirl.Demonstrations
GRID = deepirl.grid_mdp(20, 30)  # the grid: s = row * 30 + col

# Few distinct grid shapes: each one compiles the sampler once.
SHAPES = [(1, 4), (3, 3), (4, 5)]
CORRUPTIBLE = [(3, 3), (4, 5)]  # every cell has a non-neighbour
FAST = settings(max_examples=12, deadline=None)


def _raises(match: str):
    return pytest.raises(deepirl.InputError, match=re.escape(match))


# --- the cases: impossible moves ---------------------------------------------------------


def test_a_jump_between_non_adjacent_cells_is_an_error():
    demos = D([[0, 1, 2], [0, 599, 598]], [[2, 2, 0], [2, 4, 0]])
    with pytest.raises(deepirl.InputError) as error:
        demos.validate(GRID)
    message = str(error.value)
    assert message.startswith("trajectory 1, step 0: the move from cell (0, 0) (state 0) to cell (19, 29) (state 599, step 1)")
    assert "with action 2 (right) is impossible under the MDP's dynamics" in message
    assert "not neighbours" in message
    # The same check runs eagerly where demonstrations enter: the likelihood, the gradient, Problem.
    reward = jnp.zeros(GRID.num_states)
    for call in (
        lambda: deepirl.maxent_log_likelihood(GRID, reward, demos),
        lambda: deepirl.maxent_gradient(GRID, reward, demos),
        lambda: deepirl.Problem(GRID, jnp.zeros((GRID.num_states, 2)), demos),
    ):
        with _raises("trajectory 1, step 0: the move from cell (0, 0)"):
            call()


def test_a_column_past_the_edge_does_not_wrap_into_the_next_row():
    # State 30 is (1, 0): "right" from (0, 29) hits the wall and stays; it never reaches (1, 0).
    with _raises("trajectory 0, step 1: the move from cell (0, 29) (state 29) to cell (1, 0) (state 30, step 2)") as error:
        D([[28, 29, 30]], [[2, 2, 0]]).validate(GRID)
    assert "does not wrap into the next row" in str(error.value)
    D([[28, 29, 29]], [[2, 2, 0]]).validate(GRID)  # the wall: right from the last column stays
    # As cells, a column past the edge is refused before it becomes a state index.
    with _raises("trajectory 0, step 2: cell (0, 30) is outside the 20 x 30 grid (rows 0..19, columns 0..29)"):
        D.from_trajectories([([(0, 28), (0, 29), (0, 30)], [2, 2, 0])], grid=GRID)
    with _raises("trajectory 0, step 0: cell (-1, 3) is outside the 20 x 30 grid"):
        D.from_trajectories([([(-1, 3)], [0])], grid=GRID)
    with _raises("trajectory 0, step 1: cell (20, 0) is outside"):
        D.from_trajectories([([(19, 0), (20, 0)], [1, 0])], grid=GRID)


def test_a_tabular_transition_of_probability_zero_is_impossible():
    # 0 --a0--> 1 surely; 0 --a1--> {0, 2}; "1 -> 0" is listed for (1, a0) only with probability 0.
    mdp = deepirl.TabularMDP(
        [[[1, 0], [0, 2]], [[1, 0], [2, 2]], [[2, 0], [0, 0]]],
        [[[1.0, 0.0], [0.5, 0.5]], [[1.0, 0.0], [0.25, 0.75]], [[1.0, 0.0], [1.0, 0.0]]],
        discount=0.9,
    )
    D([[0, 1, 2, 2, 0, 2]], [[0, 1, 0, 1, 1, 0]]).validate(mdp)  # a successor listed twice adds up
    with _raises("trajectory 0, step 1: the move from state 1 to state 0 (step 2) with action 0 is impossible under the MDP's dynamics: P(0 | 1, 0) = 0"):
        D([[0, 1, 0]], [[0, 0, 0]]).validate(mdp)  # a zero-probability padding entry is no successor
    with _raises("P(1 | 0, 1) = 0"):
        D([[0, 1]], [[1, 0]]).validate(mdp)
    dense = deepirl.TabularMDP.from_dense(np.array([[[1.0, 0.0]], [[0.5, 0.5]]]), discount=0.9)
    with _raises("trajectory 0, step 0: the move from state 0 to state 1"):
        D([[0, 1]], [[0, 0]]).validate(dense)


def test_slips_make_non_intended_neighbouring_moves_possible():
    demos = D([[0, 1]], [[1, 0]])  # "down" from (0, 0), arriving at (0, 1): a slip to the right
    demos.validate(deepirl.grid_mdp(20, 30, determinism=0.7))
    with _raises("trajectory 0, step 0: the move from cell (0, 0) (state 0) to cell (0, 1) (state 1, step 1) with action 1 (down) is impossible") as error:
        demos.validate(deepirl.grid_mdp(20, 30, determinism=1.0))
    assert "with determinism 1 only the intended move happens" in str(error.value)
    with _raises("P(1 | 0, 1) = 0"):
        demos.validate(deepirl.grid_mdp(20, 30, determinism=1.0).to_tabular())
    # Slips never reach a non-neighbour, whatever the determinism.
    with _raises("not neighbours"):
        D([[0, 31]], [[1, 0]]).validate(deepirl.grid_mdp(20, 30, determinism=0.2))


def test_only_consecutive_in_mask_steps_are_checked_and_all_bad_moves_are_counted():
    # Padding holds anything; a gap in the mask (an unobserved step) is not a move.
    D.from_lengths([[0, 1, 599, 7]], [[2, 0, 0, 0]], [2]).validate(GRID)
    D([[0, 599, 598, 568]], [[0, 0, 3, 0]], [[True, False, True, True]]).validate(GRID)
    with _raises("trajectory 0, step 2: the move from cell (19, 28)"):
        D([[0, 599, 598, 0]], [[0, 0, 3, 0]], [[True, False, True, True]]).validate(GRID)
    with _raises("(3 impossible moves in all)"):
        D([[0, 100, 200, 300]], [[0, 0, 0, 0]]).validate(GRID)
    # Range and terminal checks come first and keep their messages.
    with _raises("trajectory 0, step 1: state 600 is outside 0..599"):
        D([[0, 600]], [[0, 0]]).validate(GRID)
    terminal = np.zeros(600, bool)
    terminal[599] = True
    with _raises("trajectory 0, step 1: state 599 is terminal"):
        D([[0, 599]], [[0, 0]]).validate(deepirl.grid_mdp(20, 30, terminal=terminal))


# --- non-integer values, malformed input ---------------------------------------------------------


def test_non_integer_states_are_refused_not_truncated():
    with _raises("trajectory 1, step 1: state 1.5 is not an integer (it would be truncated)"):
        D.from_trajectories([([0, 1], [2, 0]), ([0, 1.5], [2, 0])])
    with _raises("trajectory 0, step 1: state 1.5 is not an integer"):
        D.from_lengths([[0, 1.5, 0]], [[2, 0, 0]], [2])
    with _raises("trajectory 0, step 0: action 2.5 is not an integer"):
        D.from_trajectories([([0], [2.5])])
    with _raises("trajectory 0, step 1: state nan is not a finite number"):
        D.from_trajectories([([0, np.nan], [2, 0])])
    with _raises("trajectory 0, step 0: state inf is not a finite number"):
        D.from_lengths([[np.inf]], [[0]], [1])
    with _raises("trajectory 0, step 1: state True is a bool, not a state index"):
        D.from_trajectories([([0, True], [2, 0])])
    with _raises("trajectory 0, step 0: action False is a bool"):
        D.from_trajectories([([0], [False])])
    with _raises("trajectory 0, step 1: state -1 is negative"):
        D.from_trajectories([([0, -1], [2, 0])])
    with _raises("trajectory 0, step 0: state 'a' is not an integer"):
        D.from_trajectories([(["a"], [0])])
    with _raises("trajectory 0, step 0: state 4294967297 is too large (indices are int32"):
        D([[2**32 + 1]], [[0]])  # would wrap to state 1 in int32
    with _raises("trajectory 0, step 0: state 4294967297 is too large"):
        D.from_trajectories([([2**32 + 1], [0])])
    with _raises("trajectory 1: length 1.5 is not an integer"):
        D.from_lengths([[0], [0]], [[0], [0]], [1, 1.5])
    with _raises("states must be integers, got dtype float64"):
        D([[0.0, 1.0]], [[0, 0]])  # the constructor stays strict about dtypes
    # Integer-valued numbers are exact and accepted; padding may hold anything, NaN included.
    demos = D.from_trajectories([([0, 1.0, np.float32(2)], [2.0, 2, np.int8(0)])])
    np.testing.assert_array_equal(demos.states, [[0, 1, 2]])
    np.testing.assert_array_equal(demos.actions, [[2, 2, 0]])
    demos = D.from_lengths([[0.0, 1.0, np.nan]], [[2.0, 0.0, np.nan]], [2.0])
    np.testing.assert_array_equal(demos.states[:, :2], [[0, 1]])
    np.testing.assert_array_equal(demos.mask, [[True, True, False]])


def test_cells_need_a_grid_and_are_converted_row_major():
    with _raises("trajectory 0: the states are (row, col) cells (step 0 is (0, 0)); pass grid= (the GridMDP)"):
        D.from_trajectories([([(0, 0), (0, 1)], [2, 0])])
    demos = D.from_trajectories([([(0, 0), (0, 1), (1, 1)], [2, 1, 0]), ([5, 35], [1, 0])], grid=GRID)
    np.testing.assert_array_equal(demos.states, [[0, 1, 31], [5, 35, 0]])
    np.testing.assert_array_equal(demos.mask, [[True, True, True], [True, True, False]])
    demos.validate(GRID)
    as_arrays = D.from_trajectories([(np.array([[19, 29], [19, 28]]), np.array([4, 0]))], grid=GRID)
    np.testing.assert_array_equal(as_arrays.states, [[599, 598]])
    with _raises("trajectory 0, step 1: mixes state indices and (row, col) cells"):
        D.from_trajectories([([0, (0, 1)], [2, 0])], grid=GRID)
    with _raises("trajectory 0, step 1: expected a state index (an integer) or a (row, col) cell, got (0, 1, 2)"):
        D.from_trajectories([([(0, 0), (0, 1, 2)], [2, 0])], grid=GRID)
    with _raises("trajectory 0, step 0: column 1.5 is not an integer"):
        D.from_trajectories([([(0, 1.5)], [0])], grid=GRID)
    with _raises("from_trajectories: grid must be a GridMDP"):
        D.from_trajectories([([0], [0])], grid=GRID.to_tabular())


def test_malformed_trajectories_say_what_is_expected():
    with _raises("trajectory 0: expected a (states, actions) pair of equal-length sequences, got 5"):
        D.from_trajectories([5])
    with _raises("trajectory 1: expected a (states, actions) pair of equal-length sequences, got ([0], [0], [0])"):
        D.from_trajectories([([0], [0]), ([0], [0], [0])])
    with _raises("for a path of (row, col) cells without actions use Demonstrations.from_paths(grid, paths)"):
        D.from_trajectories([[(0, 0), (0, 1), (0, 2)]])  # used to fail with "too many values to unpack"
    with _raises("trajectory 0: expected a (states, actions) pair"):
        D.from_trajectories([(0, [0])])
    with _raises("trajectory 0, step 1: expected an action index (an integer), got [1]"):
        D.from_trajectories([([0, 1], [2, [1]])])
    with _raises("trajectory 0, step 1: expected a state index (an integer), got None"):
        D.from_trajectories([([0, None], [0, 0])])
    with _raises("trajectory 0, step 0: action (1+0j) is not an integer (dtype complex64)"):
        D.from_trajectories([([0], [np.complex64(1)])])
    with _raises("trajectory 0, step 0: cell (0, True) holds a bool, not a row or column"):
        D.from_trajectories([([(0, True)], [0])], grid=GRID)
    with _raises("trajectory 0, step 1: state True is a bool"):
        D.from_trajectories([([0, np.bool_(True)], [0, 0])])
    with _raises("trajectories must be a list of (states, actions) pairs"):
        D.from_trajectories(7)
    with _raises("trajectory 0 has 2 states but 1 actions"):
        D.from_trajectories([([0, 1], [0])])
    with _raises("states must be a rectangular [N, T] array, got ragged or mixed input"):
        D([[0, 1], [2]], [[0, 0], [0]])
    with _raises("states must be a rectangular [N, T] array"):
        D.from_lengths([[0, 1], [2]], [[0, 0], [0]], [2, 1])
    # An empty trajectory holds no pair and is kept as padding.
    demos = D.from_trajectories([([], []), ([3], [1])])
    np.testing.assert_array_equal(demos.mask, [[False], [True]])


# --- from_paths, from_pairs ----------------------------------------------------------------------


def test_paths_of_cells_get_the_actions_of_their_moves():
    path = [(0, 0), (0, 1), (1, 1), (1, 1), (0, 1), (0, 0)]
    demos = D.from_paths(GRID, [path, [(19, 29), (19, 29)]])
    np.testing.assert_array_equal(demos.states, [[0, 1, 31, 31, 1], [599, 0, 0, 0, 0]])
    np.testing.assert_array_equal(demos.actions[0], [2, 1, 0, 3, 4])  # right, down, stay, up, left
    np.testing.assert_array_equal(demos.mask.sum(axis=1), [5, 1])  # the last cell is not a pair
    demos.validate(deepirl.grid_mdp(20, 30, determinism=1.0))
    terminal = np.zeros(600, bool)
    terminal[1] = True
    D.from_paths(GRID, [[(0, 0), (0, 1)]]).validate(deepirl.grid_mdp(20, 30, terminal=terminal))  # ends at a goal
    with _raises("path 0, step 1: cells (0, 1) and (1, 2) are not neighbours"):
        D.from_paths(GRID, [[(0, 0), (0, 1), (1, 2)]])
    with _raises("path 0, step 0: cells (0, 29) and (1, 0) are not neighbours"):
        D.from_paths(GRID, [[(0, 29), (1, 0)]])
    with _raises("path 1, step 1: cell (0, 30) is outside the 20 x 30 grid"):
        D.from_paths(GRID, [[(0, 0), (0, 1)], [(0, 29), (0, 30)]])
    with _raises("path 0 has 1 cell(s): a path needs at least 2"):
        D.from_paths(GRID, [[(0, 0)]])
    with _raises("path 0, step 0: expected a (row, col) cell, got 0"):
        D.from_paths(GRID, [[0, 1]])
    with _raises("path 0, step 1: row 0.5 is not an integer"):
        D.from_paths(GRID, [[(0, 0), (0.5, 0)]])
    with _raises("no paths given"):
        D.from_paths(GRID, [])
    with _raises("from_paths: grid must be a GridMDP"):
        D.from_paths(GRID.to_tabular(), [[(0, 0), (0, 1)]])


def test_pairs_without_order_are_one_step_trajectories():
    rng = np.random.default_rng(0)
    states, actions = rng.integers(600, size=(4, 6)), rng.integers(5, size=(4, 6))
    with pytest.raises(deepirl.InputError, match="impossible under the MDP's dynamics"):
        D(states, actions).validate(GRID)
    pairs = D.from_pairs(states, actions)
    pairs.validate(GRID)  # no pair follows another
    assert pairs.states.shape == (24, 1)
    np.testing.assert_array_equal(pairs.state_action_counts(600, 5), D(states, actions).state_action_counts(600, 5))
    with _raises("trajectory 3, step 0: state 1.5 is not an integer"):
        D.from_pairs([0, 1, 2, 1.5], [0, 0, 0, 0])
    with _raises("actions must have the shape of states"):
        D.from_pairs([0, 1], [0])


# --- the NumPy fast path is the MDP's own dynamics -----------------------------------------------


@pytest.mark.parametrize("determinism", [0.0, 0.7, 1.0])
def test_grid_rows_in_numpy_match_grid_transitions(determinism):
    rng = np.random.default_rng(1)
    for height, width in [(1, 1), (1, 5), (4, 1), (3, 7)]:
        grid = deepirl.grid_mdp(height, width, determinism=determinism)
        states, actions = rng.integers(grid.num_states, size=(6, 9)), rng.integers(5, size=(6, 9))
        ours = _grid_transitions_numpy(grid, states, actions)
        theirs = grid.transitions(jnp.asarray(states), jnp.asarray(actions))
        np.testing.assert_array_equal(ours[0], theirs[0])
        np.testing.assert_array_equal(ours[1], theirs[1])
        targets = rng.integers(grid.num_states, size=(6, 9))
        dense = grid.to_dense()[states, actions, targets]
        np.testing.assert_allclose(_move_probabilities(grid, states, actions, targets), dense, atol=1e-6)
        tabular = grid.to_tabular()
        np.testing.assert_allclose(_move_probabilities(tabular, states, actions, targets), dense, atol=1e-6)


class _OwnDynamicsGrid(deepirl.grid.GridMDP):
    """A subclass that redefines ``transitions``: validate must call it, not a copy."""

    def transitions(self, states, actions):
        successors, probs = super().transitions(states, actions)
        return successors, jnp.zeros_like(probs).at[..., 0].set(1.0)  # successor 0 is the cell itself


def test_an_mdp_with_its_own_transitions_is_checked_through_them():
    odd = _OwnDynamicsGrid(3, 3)  # every action but "stay" keeps the agent in place, surely
    D([[4, 4]], [[2, 0]]).validate(odd)
    with _raises("trajectory 0, step 0: the move from cell (1, 1) (state 4) to cell (1, 2) (state 5, step 1) with action 2 (right)"):
        D([[4, 5]], [[2, 0]]).validate(odd)
    D([[4, 5]], [[2, 0]]).validate(deepirl.grid_mdp(3, 3))


# --- properties ----------------------------------------------------------------------------------


def _sampled(shape, determinism, seed, terminal_fraction=0.0):
    height, width = shape
    rng = np.random.default_rng(seed)
    terminal = rng.random(height * width) < terminal_fraction
    if terminal.all():
        terminal[0] = False
    start = (~terminal) / (~terminal).sum()
    grid = deepirl.grid_mdp(height, width, determinism=determinism, terminal=terminal, start=start)
    policy = rng.dirichlet(np.full(5, 0.5), size=height * width)
    demos = deepirl.sample_demonstrations(grid, policy, 4, 6, key=jax.random.key(seed))
    return grid, demos


@FAST
@given(
    shape=st.sampled_from(SHAPES),
    determinism=st.sampled_from([0.0, 0.3, 0.7, 1.0]) | st.floats(0.0, 1.0),
    seed=st.integers(0, 2**16),
    terminal_fraction=st.sampled_from([0.0, 0.3]),
)
def test_sampled_demonstrations_always_validate(shape, determinism, seed, terminal_fraction):
    grid, demos = _sampled(shape, determinism, seed, terminal_fraction)
    demos.validate(grid)
    demos.validate(grid.to_tabular())


@FAST
@given(shape=st.sampled_from(CORRUPTIBLE), seed=st.integers(0, 2**16), data=st.data())
def test_a_corrupted_step_of_a_deterministic_demonstration_is_caught(shape, seed, data):
    grid, demos = _sampled(shape, 1.0, seed)
    states = np.array(demos.states)
    i = data.draw(st.integers(0, states.shape[0] - 1), label="trajectory")
    t = data.draw(st.integers(1, states.shape[1] - 1), label="step")
    width = grid.width
    (r, c) = divmod(int(states[i, t - 1]), width)
    far = [s for s in range(grid.num_states) if abs(s // width - r) + abs(s % width - c) > 1]
    states[i, t] = data.draw(st.sampled_from(far), label="replacement")
    corrupted = D(states, demos.actions, demos.mask)
    for mdp in (grid, grid.to_tabular()):
        with pytest.raises(deepirl.InputError) as error:
            corrupted.validate(mdp)
        message = str(error.value)
        assert message.startswith(f"trajectory {i}, step {t - 1}: the move from ")
        assert f"(state {states[i, t]}, step {t})" in message or f"to state {states[i, t]} (step {t})" in message
        assert "impossible under the MDP's dynamics" in message
