"""MDP construction: validation messages, dense/sparse round trips, grid stencils vs dense grids."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.grid import GRID_ACTIONS

from .. import oracles
from ..conftest import random_dense_mdp


def test_from_dense_round_trip():
    rng = np.random.default_rng(0)
    p, discount, _ = random_dense_mdp(rng, 8, 3)
    mdp = deepirl.TabularMDP.from_dense(p, discount=discount)
    assert mdp.num_states == 8 and mdp.num_actions == 3
    assert mdp.successors.shape[2] == int((p > 0).sum(axis=2).max())
    np.testing.assert_allclose(mdp.to_dense(), p, atol=1e-7)


def test_from_transitions_matches_dense():
    p = np.zeros((3, 2, 3))
    p[0, 0, 1] = 1.0
    p[0, 1, [0, 2]] = 0.5
    p[1, :, 1] = 1.0
    p[2, 0, [0, 1, 2]] = [0.2, 0.3, 0.5]
    p[2, 1, 2] = 1.0
    entries = [(s, a, t, p[s, a, t]) for s, a, t in zip(*np.nonzero(p))]
    mdp = deepirl.TabularMDP.from_transitions(entries, num_states=3, num_actions=2, discount=0.9)
    np.testing.assert_allclose(mdp.to_dense(), p, atol=1e-7)


def test_default_start_is_uniform_and_dtype_float32():
    mdp = deepirl.grid_mdp(3, 4)
    np.testing.assert_allclose(mdp.start, np.full(12, 1 / 12), rtol=1e-6)
    assert mdp.discount.dtype == jnp.float32


def test_float64_under_x64(x64):
    mdp = deepirl.grid_mdp(3, 4)
    assert mdp.discount.dtype == jnp.float64
    sol = deepirl.soft_value_iteration(mdp, jnp.zeros(12))
    assert sol.v.dtype == jnp.float64


@pytest.mark.parametrize(
    "height,width,determinism", [(1, 1, 0.7), (1, 5, 0.7), (4, 1, 0.3), (2, 2, 1.0), (5, 7, 0.7), (6, 3, 0.0)]
)
def test_grid_equals_dense_construction(height, width, determinism, x64):
    grid = deepirl.grid_mdp(height, width, determinism=determinism)
    reference = oracles.grid_dense(height, width, determinism)
    np.testing.assert_allclose(grid.to_dense(), reference, atol=1e-12)
    # The stencil operators equal the dense products, both directions.
    rng = np.random.default_rng(height * 100 + width)
    v = rng.normal(size=height * width)
    w = rng.normal(size=(height * width, 5))
    backup = np.stack(grid.backup(jnp.asarray(v)), axis=1)
    np.testing.assert_allclose(backup, np.einsum("sat,t->sa", reference, v), atol=1e-12)
    pushed = grid.push_state_action(jnp.asarray(w))
    np.testing.assert_allclose(pushed, np.einsum("sat,sa->t", reference, w), atol=1e-12)


def test_grid_action_order_and_indexing():
    assert GRID_ACTIONS == ("stay", "down", "right", "up", "left")
    grid = deepirl.grid_mdp(3, 4, determinism=1.0)
    table = grid.successor_table()
    s = 1 * 4 + 2  # row 1, col 2
    assert list(table[s]) == [s, 2 * 4 + 2, 1 * 4 + 3, 0 * 4 + 2, 1 * 4 + 1]
    corner = 0
    assert list(table[corner]) == [0, 4, 1, 0, 0]  # up and left are clamped


def test_sparse_tabular_grid_matches_stencil():
    grid = deepirl.grid_mdp(4, 5)
    tabular = grid.to_tabular()
    v = jnp.asarray(np.random.default_rng(1).normal(size=20), jnp.float32)
    np.testing.assert_allclose(np.stack(grid.backup(v), 1), np.stack(tabular.backup(v), 1), atol=1e-5)


@pytest.mark.parametrize("height, width", [(1, 1), (1, 5), (4, 5), (6, 3)])
def test_transitions_of_pairs_are_the_rows_of_the_table(height, width):
    grid = deepirl.grid_mdp(height, width, determinism=0.6)
    tabular = grid.to_tabular()
    states, actions = np.meshgrid(np.arange(grid.num_states), np.arange(grid.num_actions), indexing="ij")
    for mdp in (grid, tabular):
        successors, probs = jax.jit(lambda m, s, a: m.transitions(s, a))(mdp, jnp.asarray(states), jnp.asarray(actions))
        np.testing.assert_array_equal(successors, tabular.successors)
        np.testing.assert_array_equal(probs, tabular.probs)
    # Any batch shape: a [2, 3] block of pairs gives [2, 3, K].
    successors, probs = grid.transitions(jnp.zeros((2, 3), int), jnp.ones((2, 3), int))
    assert successors.shape == probs.shape == (2, 3, grid.num_actions)


def test_vmap_over_grids_of_one_shape():
    grids = jax.vmap(lambda d: deepirl.grid.GridMDP(3, 3, determinism=d))(jnp.array([0.5, 0.7, 1.0]))
    values = jax.vmap(lambda g: jnp.stack(g.backup(jnp.arange(9.0)), 1))(grids)
    assert values.shape == (3, 9, 5)


# --- validation ----------------------------------------------------------------------------------


def _valid_dense():
    p = np.zeros((3, 2, 3))
    p[:, :, 0] = 1.0
    return p


def test_rows_not_summing_to_one_name_the_pair():
    p = _valid_dense()
    p[2, 1, 0] = 0.9
    with pytest.raises(ValueError, match=r"\(s=2, a=1\) sums to 0.9"):
        deepirl.TabularMDP.from_dense(p, discount=0.9)


def test_negative_probability_named():
    p = _valid_dense()
    p[1, 0, 0], p[1, 0, 1] = 1.5, -0.5
    with pytest.raises(ValueError, match=r"s=1, a=0.*must be finite and >= 0"):
        deepirl.TabularMDP.from_dense(p, discount=0.9)


def test_successor_out_of_range_named():
    successors = np.zeros((2, 1, 1), np.int32)
    successors[1, 0, 0] = 5
    with pytest.raises(ValueError, match=r"successor of \(s=1, a=0\) is state 5"):
        deepirl.TabularMDP(successors, np.ones((2, 1, 1)), discount=0.5)


def test_wrong_dense_shape():
    with pytest.raises(ValueError, match=r"shape \[S, A, S\]"):
        deepirl.TabularMDP.from_dense(np.ones((3, 2, 4)) / 4, discount=0.9)


@pytest.mark.parametrize("discount", [-0.1, 1.0, 1.5, float("nan")])
def test_discount_outside_range(discount):
    with pytest.raises(ValueError, match="discount must lie in"):
        deepirl.TabularMDP.from_dense(_valid_dense(), discount=discount)
    with pytest.raises(ValueError, match="discount must lie in"):
        deepirl.grid_mdp(2, 2, discount=discount)


def test_discount_one_allowed_with_terminal_states():
    mdp = deepirl.TabularMDP.from_dense(_valid_dense(), discount=1.0, terminal=[True, False, False])
    assert float(mdp.discount) == 1.0


def test_bad_start_distribution():
    with pytest.raises(ValueError, match="start must sum to 1"):
        deepirl.grid_mdp(2, 2, start=[0.5, 0.5, 0.5, 0.0])
    with pytest.raises(ValueError, match="start is negative at state 1"):
        deepirl.grid_mdp(2, 2, start=[1.5, -0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"start must have shape \(4,\)"):
        deepirl.grid_mdp(2, 2, start=[1.0])


def test_bad_grid_arguments():
    with pytest.raises(ValueError, match="determinism must lie in"):
        deepirl.grid_mdp(3, 3, determinism=1.2)
    with pytest.raises(ValueError, match="at least 1 x 1"):
        deepirl.grid_mdp(0, 3)


def test_from_transitions_errors():
    with pytest.raises(ValueError, match=r"transition 0: s' = 7 is outside 0..2"):
        deepirl.TabularMDP.from_transitions([(0, 0, 7, 1.0)], num_states=3, num_actions=1, discount=0.9)
    with pytest.raises(ValueError, match=r"no transitions given for \(s=1, a=0\)"):
        deepirl.TabularMDP.from_transitions([(0, 0, 0, 1.0)], num_states=2, num_actions=1, discount=0.9)
