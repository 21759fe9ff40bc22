"""Demonstration sampling (SPEC §2.5): starts, actions and moves follow their distributions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.paper.benchmarks import make
from deepirl.sampling import (
    DEFAULT_LENGTH,
    demonstration_key,
    expert_policy,
    sample_demonstrations,
)
from deepirl.paper.protocol import sample_expert_demonstrations

from .. import oracles


def random_policy(rng, num_states, num_actions):
    """Random, but no action rarer than half of uniform, so every (s, a) is sampled often."""
    p = rng.gamma(1.0, size=(num_states, num_actions))
    return 0.5 * p / p.sum(axis=1, keepdims=True) + 0.5 / num_actions


def within(observed, expected, total, sigmas=5.0):
    """Multinomial counts agree with probabilities ``expected`` within ``sigmas`` binomial std devs."""
    expected = np.asarray(expected) * total
    spread = np.sqrt(np.maximum(expected * (1 - expected / total), 1.0))
    return np.all(np.abs(np.asarray(observed) - expected) <= sigmas * spread)


def test_shapes_counts_and_reproducibility():
    mdp = deepirl.grid_mdp(4, 4)
    policy = jnp.full((16, 5), 0.2)
    demos = sample_demonstrations(mdp, policy, 6, key=jax.random.key(0))
    assert isinstance(demos, deepirl.Demonstrations)
    assert demos.states.shape == demos.actions.shape == (6, DEFAULT_LENGTH) == (6, 8)
    assert bool(demos.mask.all())
    demos.validate(mdp)
    assert float(demos.state_counts(16).sum()) == 48.0
    np.testing.assert_array_equal(demos.state_action_counts(16, 5).sum(axis=1), demos.state_counts(16))
    again = sample_demonstrations(mdp, policy, 6, key=jax.random.key(0))
    other = sample_demonstrations(mdp, policy, 6, key=jax.random.key(1))
    np.testing.assert_array_equal(demos.states, again.states)
    np.testing.assert_array_equal(demos.actions, again.actions)
    assert not np.array_equal(demos.states, other.states)


def test_starts_are_uniform_and_a_given_start_is_honoured():
    mdp = deepirl.grid_mdp(3, 3)
    policy = jnp.full((9, 5), 0.2)
    starts = np.asarray(sample_demonstrations(mdp, policy, 4000, 1, key=jax.random.key(2)).states[:, 0])
    assert within(np.bincount(starts, minlength=9), np.full(9, 1 / 9), 4000)
    start = np.zeros(9)
    start[[2, 7]] = [0.25, 0.75]
    starts = np.asarray(sample_demonstrations(mdp, policy, 4000, 1, key=jax.random.key(3), start=start).states[:, 0])
    assert set(np.unique(starts)) == {2, 7}
    assert within(np.bincount(starts, minlength=9)[[2, 7]], [0.25, 0.75], 4000)


def test_large_maps_draw_starts_by_inverse_cdf_from_the_same_distribution():
    from deepirl.sampling import GUMBEL_MAX_DRAWS, _draw_starts, _inverse_cdf_draws

    start = np.zeros(12)
    start[[0, 3, 4, 10]] = [0.1, 0.2, 0.3, 0.4]  # the last state has probability 0
    draws = np.asarray(jax.jit(_inverse_cdf_draws, static_argnums=2)(jax.random.key(4), jnp.asarray(start), 8000))
    assert set(np.unique(draws)) == {0, 3, 4, 10}
    assert within(np.bincount(draws, minlength=12)[[0, 3, 4, 10]], [0.1, 0.2, 0.3, 0.4], 8000)
    # A million-state map with 64 trajectories takes this path; small worlds keep Gumbel-max draws.
    assert 64 * 1024 * 1024 > GUMBEL_MAX_DRAWS >= 256 * 64 * 64
    uniform = jnp.full(1024 * 1024, 1.0 / (1024 * 1024))
    big = np.asarray(_draw_starts(jax.random.key(5), uniform, 64))
    assert big.shape == (64,) and big.min() >= 0 and big.max() < 1024 * 1024 and len(set(big)) > 60


@pytest.mark.parametrize("kind", ["grid", "tabular"])
def test_actions_follow_the_policy_and_moves_the_transitions(kind):
    rng = np.random.default_rng(7)
    if kind == "grid":
        mdp = deepirl.grid_mdp(3, 3, determinism=0.7)
        dense = oracles.grid_dense(3, 3, 0.7)
    else:
        dense = rng.dirichlet(np.ones(9) * 0.5, size=(9, 3))
        mdp = deepirl.TabularMDP.from_dense(dense, discount=0.9)
    policy = random_policy(rng, 9, mdp.num_actions)
    demos = sample_demonstrations(mdp, policy, 3000, 6, key=jax.random.key(4))
    states, actions = np.asarray(demos.states), np.asarray(demos.actions)
    for s in range(9):  # intended actions ~ π(·|s)
        taken = actions[states == s]
        assert within(np.bincount(taken, minlength=mdp.num_actions), policy[s], taken.size)
    here, action, there = states[:, :-1].ravel(), actions[:, :-1].ravel(), states[:, 1:].ravel()
    for s in range(9):  # next states ~ P(·|s, a)
        for a in range(mdp.num_actions):
            moved = there[(here == s) & (action == a)]
            assert moved.size > 100
            assert within(np.bincount(moved, minlength=9), dense[s, a], moved.size)


def test_trajectories_stop_at_terminal_states():
    # A chain 0 -> 1 -> 2 (terminal) under the only action.
    dense = np.zeros((3, 1, 3))
    dense[0, 0, 1] = dense[1, 0, 2] = dense[2, 0, 2] = 1.0
    mdp = deepirl.TabularMDP.from_dense(dense, discount=0.9, terminal=[False, False, True], start=[1.0, 0, 0])
    demos = sample_demonstrations(mdp, jnp.ones((3, 1)), 2, 4, key=jax.random.key(0))
    np.testing.assert_array_equal(demos.states[:, :2], [[0, 1], [0, 1]])
    np.testing.assert_array_equal(demos.mask, [[True, True, False, False]] * 2)
    demos.validate(mdp)


def test_sampling_vmaps_over_keys():
    mdp = deepirl.grid_mdp(4, 4)
    policy = jnp.asarray(random_policy(np.random.default_rng(0), 16, 5))
    keys = jax.random.split(jax.random.key(9), 3)
    batched = jax.vmap(lambda k: sample_demonstrations(mdp, policy, 6, key=k).states)(keys)
    for i in range(3):
        np.testing.assert_array_equal(batched[i], sample_demonstrations(mdp, policy, 6, key=keys[i]).states)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(num_trajectories=0), "num_trajectories must be a positive integer"),
        (dict(length=2.5), "length must be a positive integer"),
        (dict(policy=jnp.full((16, 4), 0.25)), r"policy must have shape \(16, 5\)"),
        (dict(policy=jnp.full((16, 5), 0.3)), "sums to"),
        (dict(key=0), "pass seed=0"),
        (dict(start=jnp.ones(15) / 15), r"start must have shape \(16,\)"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, message):
    args = dict(policy=jnp.full((16, 5), 0.2), num_trajectories=2, length=3, key=jax.random.key(0)) | kwargs
    with pytest.raises(ValueError, match=message):
        sample_demonstrations(deepirl.grid_mdp(4, 4), args.pop("policy"), args.pop("num_trajectories"), args.pop("length"), **args)


def test_expert_policies():
    world = make("objectworld", seed=1, size=8)
    soft = expert_policy(world.mdp, world.true_reward)
    np.testing.assert_allclose(soft, deepirl.soft_value_iteration(world.mdp, world.true_reward).policy)
    noisy = np.asarray(expert_policy(world.mdp, world.true_reward, expert="noisy_greedy"))
    greedy = np.asarray(deepirl.value_iteration(world.mdp, world.true_reward).actions)
    np.testing.assert_allclose(noisy.sum(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(noisy[np.arange(64), greedy], 0.7 + 0.3 / 5, rtol=1e-6)
    assert np.allclose(np.sort(noisy, axis=1)[:, :4], 0.3 / 5)
    with pytest.raises(ValueError, match="unknown expert 'optimal'"):
        expert_policy(world.mdp, world.true_reward, expert="optimal")
    with pytest.raises(ValueError, match="random_action_prob must lie in"):
        expert_policy(world.mdp, world.true_reward, expert="noisy_greedy", random_action_prob=1.5)


def test_expert_demonstrations_of_a_world_prefer_rewarding_states():
    world = make("objectworld", seed=0)
    demos = sample_expert_demonstrations(world, 64, key=jax.random.key(5))
    assert demos.states.shape == (64, 8)
    demos.validate(world.mdp)
    reward = np.asarray(world.true_reward)
    visited = reward[np.asarray(demos.states)[:, 1:]].mean()  # after the uniform start
    assert visited > reward.mean() + 1.0  # the soft expert leaves the -10 regions


def test_a_key_names_the_same_demonstrations_in_x64_mode():
    mdp = deepirl.grid_mdp(4, 4)
    policy = np.full((16, 5), 0.2)
    demos = sample_demonstrations(mdp, policy, 6, key=jax.random.key(3))
    with jax.enable_x64(True):
        wide = sample_demonstrations(deepirl.grid_mdp(4, 4), policy, 6, key=jax.random.key(3))
    np.testing.assert_array_equal(demos.states, wide.states)
    np.testing.assert_array_equal(demos.actions, wide.actions)


def test_demonstration_key_is_a_separate_stream_of_the_seed():
    key = demonstration_key(4)
    assert jax.random.key_data(key).tolist() == jax.random.key_data(demonstration_key(4)).tolist()
    assert jax.random.key_data(key).tolist() != jax.random.key_data(jax.random.key(4)).tolist()
    assert jax.random.key_data(key).tolist() != jax.random.key_data(demonstration_key(5)).tolist()
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        demonstration_key(-1)
