"""Linear MaxEnt IRL baseline (SPEC §6): objective gradient, recovery, prior, seeding, transfer, errors."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.baselines import LinearMaxEntConfig, LinearMaxEntResult, fit_linear_maxent, linear_maxent_objective
from deepirl.metrics import reward_correlation
from deepirl.sampling import expert_policy, sample_demonstrations
from deepirl.problem import Problem


def _problem(size: int, depth: int, true_weights, num_demos: int, seed: int):
    """A grid, random features ``[H, W, D]``, the reward ``F w*`` and its soft expert's demonstrations."""
    mdp = deepirl.grid_mdp(size, size, determinism=0.7, discount=0.9)
    rng = np.random.default_rng(seed)
    features = jnp.asarray(rng.uniform(size=(size, size, depth)), deepirl.mdp.float_dtype())
    true_reward = features.reshape(-1, depth) @ jnp.asarray(true_weights, features.dtype)
    policy = expert_policy(mdp, true_reward)
    demos = sample_demonstrations(mdp, policy, num_demos, key=jax.random.key(seed))
    return mdp, features, true_reward, demos


@pytest.fixture(scope="module")
def small():
    return _problem(5, 3, [2.0, -3.0, 1.0], 40, seed=1)


def test_objective_gradient_matches_central_differences():
    with jax.enable_x64(True):
        mdp, features, _, demos = _problem(4, 3, [1.0, -2.0, 0.5], 20, seed=2)
        # Away from 0 so |w| is differentiable at every probe of the L1 prior.
        weights = jnp.asarray([0.7, -1.3, 0.4, 0.9])
        kwargs = dict(l1=0.5, constant_feature=True, solver_tolerance=1e-12)
        objective = linear_maxent_objective(mdp, features, demos, weights, **kwargs)
        assert objective.grad.dtype == jnp.float64
        h = 1e-5
        numeric = np.empty(weights.shape[0])
        for k in range(weights.shape[0]):
            e = jnp.zeros_like(weights).at[k].set(h)
            up = linear_maxent_objective(mdp, features, demos, weights + e, **kwargs).value
            down = linear_maxent_objective(mdp, features, demos, weights - e, **kwargs).value
            numeric[k] = (up - down) / (2 * h)
        np.testing.assert_allclose(np.asarray(objective.grad), numeric, rtol=1e-6, atol=1e-7)
        # The constant column cannot change a discounted policy: only the prior's sign(w) is left.
        np.testing.assert_allclose(float(objective.grad[-1]), 0.5, atol=1e-8)


def test_objective_is_negative_log_likelihood_plus_prior(small):
    mdp, features, _, demos = small
    weights = jnp.asarray([0.3, -0.2, 0.5, 0.1])
    objective = linear_maxent_objective(mdp, features, demos, weights, l1=2.0)
    reward = features.reshape(-1, 3) @ weights[:3] + weights[3]
    log_likelihood = deepirl.maxent_log_likelihood(mdp, reward, demos)
    np.testing.assert_allclose(float(objective.value), float(-log_likelihood + 2.0 * 1.1), rtol=1e-5)


def test_recovers_a_linear_reward_from_many_demonstrations():
    mdp, features, true_reward, demos = _problem(8, 4, [2.0, -3.0, 1.0, 0.5], 512, seed=3)
    result = fit_linear_maxent(Problem(mdp, features, demos))
    learned = result.reward(features)
    assert learned.shape == (8, 8)
    assert float(reward_correlation(true_reward, learned)) > 0.9
    assert bool(result.converged)
    assert 1 <= int(result.iterations) <= 500
    # The fit lowers the objective well below its value at the seeded initial weights.
    start = deepirl.baselines.linear_maxent.initial_weights(5, 0, features.dtype)
    assert float(result.objective) < float(linear_maxent_objective(mdp, features, demos, start).value) - 1.0


def test_l1_prior_shrinks_the_weights(small):
    mdp, features, _, demos = small
    plain = fit_linear_maxent(Problem(mdp, features, demos), LinearMaxEntConfig(l1=0.0))
    sparse = fit_linear_maxent(Problem(mdp, features, demos), LinearMaxEntConfig(l1=20.0))
    assert float(jnp.sum(jnp.abs(sparse.weights))) < 0.5 * float(jnp.sum(jnp.abs(plain.weights)))


def test_same_seed_same_fit_and_seed_sets_the_start(small):
    mdp, features, _, demos = small
    config = LinearMaxEntConfig(max_iterations=5)
    first = fit_linear_maxent(Problem(mdp, features, demos), config)
    again = fit_linear_maxent(Problem(mdp, features, demos), config)
    other = fit_linear_maxent(Problem(mdp, features, demos), dataclasses.replace(config, seed=1))
    np.testing.assert_array_equal(np.asarray(first.weights), np.asarray(again.weights))
    assert float(first.objective) == float(again.objective)
    assert not np.array_equal(np.asarray(first.weights), np.asarray(other.weights))


def test_iteration_limit_and_no_constant_column(small):
    mdp, features, _, demos = small
    result = fit_linear_maxent(Problem(mdp, features, demos), LinearMaxEntConfig(max_iterations=2, constant_feature=False))
    assert int(result.iterations) == 2
    assert not bool(result.converged)
    assert result.weights.shape == (3,)
    np.testing.assert_allclose(
        np.asarray(result.reward(features)), np.asarray(features @ result.weights), rtol=1e-6, atol=1e-6
    )


def test_predicts_on_worlds_of_other_sizes(small):
    mdp, features, _, demos = small
    result = fit_linear_maxent(Problem(mdp, features, demos), LinearMaxEntConfig(max_iterations=20))
    new = jnp.asarray(np.random.default_rng(7).uniform(size=(3, 7, 3)), features.dtype)
    expected = new @ result.weights[:3] + result.weights[3]
    np.testing.assert_allclose(np.asarray(result(new)), np.asarray(expected), rtol=1e-6, atol=1e-6)
    assert result.reward(new.reshape(21, 3)).shape == (21,)
    # A fit on a flat [S, D] matrix is the same fit.
    flat = fit_linear_maxent(Problem(mdp, features.reshape(25, 3), demos), LinearMaxEntConfig(max_iterations=20))
    np.testing.assert_allclose(np.asarray(flat.weights), np.asarray(result.weights), rtol=1e-6)


def test_bad_inputs_raise_clear_errors(small):
    mdp, features, _, demos = small
    result = fit_linear_maxent(Problem(mdp, features, demos), LinearMaxEntConfig(max_iterations=1))
    assert isinstance(result, LinearMaxEntResult)
    with pytest.raises(ValueError, match="depth D = 3, got depth 4"):
        result.reward(jnp.ones((5, 5, 4)))
    with pytest.raises(ValueError, match=r"\[S, D\] or \[H, W, D\]"):
        result.reward(jnp.ones((5,)))
    with pytest.raises(ValueError, match="a map of 4 x 5 cells but the grid is 5 x 5"):
        fit_linear_maxent(Problem(mdp, jnp.ones((4, 5, 3)), demos))
    with pytest.raises(ValueError, match="features describe 24 states but the MDP has 25"):
        fit_linear_maxent(Problem(mdp, jnp.ones((24, 3)), demos))
    with pytest.raises(ValueError, match="features are nan at state 2, channel 1"):
        fit_linear_maxent(Problem(mdp, jnp.ones((25, 3)).at[2, 1].set(jnp.nan), demos))
    with pytest.raises(ValueError, match=r"D >= 1, got shape \(25, 0\)"):
        fit_linear_maxent(Problem(mdp, jnp.ones((25, 0)), demos))
    with pytest.raises(ValueError, match="state 30 is outside 0..24"):
        fit_linear_maxent(Problem(mdp, features, deepirl.Demonstrations([[30]], [[0]])))
    with pytest.raises(ValueError, match="config must be of type LinearMaxEntConfig"):
        fit_linear_maxent(Problem(mdp, features, demos), {"l1": 1.0})
    with pytest.raises(ValueError, match=r"weights must have shape \(4,\)"):
        linear_maxent_objective(mdp, features, demos, jnp.ones(3))


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("l1", -1.0, "l1 must lie in"),
        ("constant_feature", 1, "constant_feature must be True or False"),
        ("max_iterations", 0, "max_iterations must be at least 1"),
        ("tolerance", 0.0, "tolerance must lie in"),
        ("memory_size", 2.5, "memory_size must be an integer"),
        ("solver_tolerance", float("nan"), "solver_tolerance must be a finite number"),
        ("seed", -1, "seed must be at least 0"),
    ],
)
def test_config_validation(field, value, message):
    with pytest.raises(ValueError, match=message):
        LinearMaxEntConfig(**{field: value})
