"""The MaxEnt log-likelihood: value against the oracle, gradient against finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl

from .. import oracles
from ..conftest import random_cases, tabular_from_dense

TIGHT = 1e-13


def _random_demos(rng, num_states, num_actions, n=6, t=5, terminal=None):
    allowed = np.flatnonzero(~terminal) if terminal is not None else np.arange(num_states)
    states = rng.choice(allowed, size=(n, t))
    actions = rng.integers(num_actions, size=(n, t))
    return deepirl.Demonstrations.from_pairs(states, actions)  # unordered pairs: no moves to check


def _central_difference(f, x, h=1e-6):
    grad = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        grad[i] = (f(x + e) - f(x - e)) / (2 * h)
    return grad


@pytest.mark.parametrize("terminal", [False, True])
def test_gradient_matches_finite_differences(x64, terminal):
    worst = 0.0
    for count, (rng, p, discount, term) in enumerate(random_cases(terminal)):
        if count % 6:  # 10 MDPs: each finite difference costs 2S solves
            continue
        mdp = tabular_from_dense(p, discount, term)
        demos = _random_demos(rng, *p.shape[:2], terminal=term)
        reward = rng.normal(size=p.shape[0])
        loglik = lambda r: float(deepirl.maxent_log_likelihood(mdp, jnp.asarray(r), demos, tol=TIGHT, visitation_tol=TIGHT))
        grad = np.asarray(jax.grad(lambda r: deepirl.maxent_log_likelihood(mdp, r, demos, tol=TIGHT, visitation_tol=TIGHT))(jnp.asarray(reward)))
        numeric = _central_difference(loglik, reward)
        worst = max(worst, np.abs(grad - numeric).max() / np.abs(numeric).max())
    assert worst <= 1e-5


def test_value_matches_oracle_and_explicit_gradient_agrees(x64):
    for count, (rng, p, discount, term) in enumerate(random_cases()):
        if count % 3:
            continue
        mdp = tabular_from_dense(p, discount)
        demos = _random_demos(rng, *p.shape[:2])
        reward = rng.normal(size=p.shape[0])
        value = deepirl.maxent_log_likelihood(mdp, jnp.asarray(reward), demos, tol=TIGHT, visitation_tol=TIGHT)
        expected = oracles.log_likelihood(p, reward, discount, np.asarray(demos.states), np.asarray(demos.actions))
        np.testing.assert_allclose(value, expected, atol=1e-9)
        explicit = deepirl.maxent_gradient(mdp, jnp.asarray(reward), demos, tol=TIGHT, visitation_tol=TIGHT)
        via_grad = jax.grad(lambda r: deepirl.maxent_log_likelihood(mdp, r, demos, tol=TIGHT, visitation_tol=TIGHT))(jnp.asarray(reward))
        np.testing.assert_allclose(explicit.grad, via_grad, atol=1e-10)
        np.testing.assert_allclose(explicit.log_likelihood, expected, atol=1e-9)


def test_gradient_is_counts_minus_visitation_with_demo_init(x64):
    """∂L/∂r = μ_D - D with D = (I - γ P_πᵀ)⁻¹ (μ_D - γ Σ P(·|s_t, a_t)), written out densely."""
    rng = np.random.default_rng(5)
    grid = deepirl.grid_mdp(4, 4)
    p = oracles.grid_dense(4, 4, 0.7)
    demos = _random_demos(rng, 16, 5, n=4, t=8)
    reward = rng.normal(size=16)
    s, a = np.asarray(demos.states).ravel(), np.asarray(demos.actions).ravel()
    mu = np.bincount(s, minlength=16).astype(float)
    init = mu - 0.9 * p[s, a].sum(axis=0)
    _, _, log_pi = oracles.soft_value_iteration(p, reward, 0.9)
    d = oracles.state_visitation(p, np.exp(log_pi), init, 0.9)
    result = deepirl.maxent_gradient(grid, jnp.asarray(reward), demos, tol=TIGHT, visitation_tol=TIGHT)
    np.testing.assert_allclose(result.grad, mu - d, atol=1e-9)
    # Mass: Σ init = NT(1 - γ), so Σ D = NT and the gradient sums to zero.
    np.testing.assert_allclose(init.sum(), s.size * 0.1, rtol=1e-12)
    np.testing.assert_allclose(float(result.visitation.sum()), s.size, rtol=1e-9)
    np.testing.assert_allclose(float(result.grad.sum()), 0.0, atol=1e-8)


def test_masked_pairs_are_ignored(x64):
    grid = deepirl.grid_mdp(3, 3)
    reward = jnp.asarray(np.random.default_rng(0).normal(size=9))
    full = deepirl.Demonstrations([[0, 1, 2]], [[2, 2, 1]])
    padded = deepirl.Demonstrations.from_lengths([[0, 1, 2, 7, 8], [4, 0, 0, 0, 0]], [[2, 2, 1, 3, 3], [1, 0, 0, 0, 0]], [3, 1])
    extra = deepirl.Demonstrations([[4]], [[1]])
    total = deepirl.maxent_log_likelihood(grid, reward, full) + deepirl.maxent_log_likelihood(grid, reward, extra)
    np.testing.assert_allclose(deepirl.maxent_log_likelihood(grid, reward, padded), total, atol=1e-9)


def test_reward_model_trains_through_jax_grad():
    """Algorithm 1 lines 3-8 through jax.grad of the likelihood of a model's reward."""
    rng = np.random.default_rng(1)
    grid = deepirl.grid_mdp(5, 5)
    features = jnp.asarray(rng.normal(size=(25, 3)), jnp.float32)
    true_w = jnp.array([2.0, -1.0, 0.5])
    policy = deepirl.soft_value_iteration(grid, features @ true_w).policy
    # Demonstrations: the most likely action in every state, twice.
    demos = deepirl.Demonstrations.from_pairs(np.tile(np.arange(25), (2, 1)), np.tile(np.argmax(policy, 1), (2, 1)))
    loss = lambda w: -deepirl.maxent_log_likelihood(grid, features @ w, demos)
    w = jnp.zeros(3)
    first = float(loss(w))
    for _ in range(50):
        w = w - 0.02 * jax.grad(loss)(w)
    assert float(loss(w)) < first - 5.0
    assert float(jnp.dot(w, true_w)) > 0


def test_grid_and_tabular_give_the_same_gradient():
    rng = np.random.default_rng(2)
    grid = deepirl.grid_mdp(8, 8)  # the world and demonstration sizes of the warm-start test: one compiled solve
    demos = _random_demos(rng, 64, 5, n=8, t=8)
    reward = jnp.asarray(rng.normal(size=64), jnp.float32)
    a = deepirl.maxent_gradient(grid, reward, demos)
    b = deepirl.maxent_gradient(grid.to_tabular(), reward, demos)
    np.testing.assert_allclose(a.grad, b.grad, atol=2e-3)


def test_warm_start_state_is_returned_and_reused():
    rng = np.random.default_rng(3)
    grid = deepirl.grid_mdp(8, 8)
    demos = _random_demos(rng, 64, 5, n=8, t=8)
    reward = jnp.asarray(rng.normal(size=64), jnp.float32)
    cold = deepirl.maxent_gradient(grid, reward, demos)
    warm = deepirl.maxent_gradient(grid, reward + 1e-3, demos, init_v=cold.v, init_d=cold.visitation)
    assert int(warm.value_sweeps) < int(cold.value_sweeps)
    assert int(warm.visitation_sweeps) < int(cold.visitation_sweeps)
    np.testing.assert_allclose(warm.grad, deepirl.maxent_gradient(grid, reward + 1e-3, demos).grad, atol=5e-3)


# --- bad demonstrations --------------------------------------------------------------------------


def test_demonstration_errors_name_the_problem():
    grid = deepirl.grid_mdp(2, 2)
    reward = jnp.zeros(4)
    with pytest.raises(ValueError, match=r"trajectory 1, step 0: state 9 is outside 0..3"):
        deepirl.maxent_log_likelihood(grid, reward, deepirl.Demonstrations([[0, 1], [9, 0]], [[0, 0], [0, 0]]))
    with pytest.raises(ValueError, match=r"trajectory 0, step 1: action 5 is outside 0..4"):
        deepirl.maxent_gradient(grid, reward, deepirl.Demonstrations([[0, 1]], [[0, 5]]))
    with pytest.raises(ValueError, match=r"trajectory 0, step 0: state -1 is negative"):
        deepirl.Demonstrations([[-1, 1]], [[0, 0]])
    with pytest.raises(ValueError, match="actions must have the shape of states"):
        deepirl.Demonstrations([[0, 1]], [[0, 1, 2]])
    with pytest.raises(ValueError, match=r"states must have shape \[N, T\]"):
        deepirl.Demonstrations([0, 1], [0, 1])
    with pytest.raises(ValueError, match="states must be integers"):
        deepirl.Demonstrations([[0.5]], [[0]])
    with pytest.raises(ValueError, match="demonstrations are empty"):
        deepirl.maxent_log_likelihood(grid, reward, deepirl.Demonstrations(np.zeros((0, 8), int), np.zeros((0, 8), int)))
    with pytest.raises(ValueError, match="no trajectories given"):
        deepirl.Demonstrations.from_trajectories([])
    with pytest.raises(ValueError, match="trajectory 0 has 2 states but 1 actions"):
        deepirl.Demonstrations.from_trajectories([([0, 1], [0])])
    terminal_grid = deepirl.grid_mdp(2, 2, terminal=[False, False, False, True])
    with pytest.raises(ValueError, match=r"trajectory 0, step 1: state 3 is terminal"):
        deepirl.maxent_log_likelihood(terminal_grid, reward, deepirl.Demonstrations([[0, 3]], [[0, 0]]))
    with pytest.raises(ValueError, match="reward is nan at state 1"):
        deepirl.maxent_log_likelihood(grid, jnp.array([0.0, jnp.nan, 0, 0]), deepirl.Demonstrations([[0]], [[0]]))


def test_counts():
    demos = deepirl.Demonstrations.from_trajectories([([0, 1, 1], [2, 0, 0]), ([3], [4])])
    counts = demos.state_action_counts(4, 5)
    assert float(counts[1, 0]) == 2 and float(counts[0, 2]) == 1 and float(counts[3, 4]) == 1
    assert float(counts.sum()) == 4 == int(demos.num_pairs)
    np.testing.assert_array_equal(demos.state_counts(4), [1, 2, 0, 1])
