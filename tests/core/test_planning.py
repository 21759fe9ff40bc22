"""Solvers against dense NumPy oracles (60 random MDPs, float64), identities and Monte-Carlo checks."""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import deepirl

from .. import oracles
from ..conftest import random_cases, tabular_from_dense

TIGHT = 1e-12
ORACLE_ATOL = 1e-8


@pytest.mark.parametrize("terminal", [False, True])
def test_soft_value_iteration_matches_oracle(x64, terminal):
    worst = 0.0
    for rng, p, discount, term in random_cases(terminal):
        mdp = tabular_from_dense(p, discount, term)
        reward = rng.normal(scale=3.0, size=p.shape[0])
        sol = deepirl.soft_value_iteration(mdp, jnp.asarray(reward), tol=TIGHT)
        v, q, log_pi = oracles.soft_value_iteration(p, reward, discount, term)
        assert bool(sol.converged)
        worst = max(worst, np.abs(sol.v - v).max(), np.abs(sol.q - q).max(), np.abs(sol.log_policy - log_pi).max())
    assert worst <= ORACLE_ATOL


@pytest.mark.parametrize("terminal", [False, True])
def test_value_iteration_matches_oracle(x64, terminal):
    for rng, p, discount, term in random_cases(terminal):
        mdp = tabular_from_dense(p, discount, term)
        reward = rng.normal(size=p.shape[0])
        sol = deepirl.value_iteration(mdp, jnp.asarray(reward), tol=TIGHT)
        v, q = oracles.value_iteration(p, reward, discount, term)
        np.testing.assert_allclose(sol.v, v, atol=ORACLE_ATOL)
        np.testing.assert_allclose(sol.q, q, atol=ORACLE_ATOL)
        live = ~term
        np.testing.assert_array_equal(np.asarray(sol.actions)[live], np.argmax(q, axis=1)[live])


@pytest.mark.parametrize("terminal", [False, True])
def test_policy_evaluation_matches_oracle(x64, terminal):
    for rng, p, discount, term in random_cases(terminal):
        mdp = tabular_from_dense(p, discount, term)
        reward = rng.normal(size=p.shape[0])
        policy = rng.dirichlet(np.ones(p.shape[1]), size=p.shape[0])
        v = deepirl.planning.policy_evaluation(mdp, jnp.asarray(reward), jnp.asarray(policy), tol=TIGHT)
        np.testing.assert_allclose(v, oracles.policy_evaluation(p, reward, policy, discount, term), atol=ORACLE_ATOL)


@pytest.mark.parametrize("terminal", [False, True])
def test_state_visitation_matches_oracle(x64, terminal):
    for rng, p, discount, term in random_cases(terminal):
        mdp = tabular_from_dense(p, discount, term)
        policy = rng.dirichlet(np.ones(p.shape[1]), size=p.shape[0])
        init = rng.normal(size=p.shape[0])  # any vector, as the demonstration-derived term
        d = deepirl.state_visitation(mdp, jnp.asarray(policy), jnp.asarray(init), tol=TIGHT)
        assert bool(d.converged)
        np.testing.assert_allclose(d.d, oracles.state_visitation(p, policy, init, discount, term), atol=ORACLE_ATOL)


def test_grid_solvers_match_dense_oracle(x64):
    rng = np.random.default_rng(7)
    grid = deepirl.grid_mdp(5, 6)
    p = oracles.grid_dense(5, 6, 0.7)
    reward = rng.normal(size=30)
    sol = deepirl.soft_value_iteration(grid, jnp.asarray(reward), tol=TIGHT)
    np.testing.assert_allclose(sol.v, oracles.soft_value_iteration(p, reward, 0.9)[0], atol=ORACLE_ATOL)
    hard = deepirl.value_iteration(grid, jnp.asarray(reward), tol=TIGHT)
    np.testing.assert_allclose(hard.v, oracles.value_iteration(p, reward, 0.9)[0], atol=ORACLE_ATOL)
    d = deepirl.state_visitation(grid, sol.policy, grid.start, tol=TIGHT)
    np.testing.assert_allclose(d.d, oracles.state_visitation(p, np.asarray(sol.policy), np.asarray(grid.start), 0.9), atol=ORACLE_ATOL)


#: Grid shapes for the stencil push: single cells, rows and columns (an edge on both sides of the
#: same cell), and a few small rectangles.
GRID_SHAPES = [(1, 1), (1, 6), (5, 1), (4, 7)]


@pytest.mark.parametrize("terminal", [False, True])
def test_grid_visitation_matches_a_dense_reference_on_random_grids(x64, terminal):
    rng = np.random.default_rng(28)
    for height, width in GRID_SHAPES:
        num_states = height * width
        determinism, discount = float(rng.uniform(0.0, 1.0)), float(rng.uniform(0.5, 0.95))
        term = (rng.random(num_states) < 0.3) if terminal else np.zeros(num_states, bool)
        grid = deepirl.grid_mdp(height, width, determinism=determinism, discount=discount, terminal=term)
        p = oracles.grid_dense(height, width, determinism)
        # One push is the linear map P_wᵀ d for any non-negative weights, not only for rows summing to 1.
        weights, d = rng.random((num_states, 5)), rng.normal(size=num_states)
        expected = oracles.policy_matrix(p, weights).T @ d
        fast = grid.policy_push(jnp.asarray(weights))(jnp.asarray(d))
        general = deepirl.mdp.MDP.policy_push(grid, jnp.asarray(weights))(jnp.asarray(d))
        np.testing.assert_allclose(fast, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(general, expected, rtol=1e-12, atol=1e-12)
        # The whole solve, with terminal states absorbing the mass that reaches them.
        policy = rng.dirichlet(np.ones(5), size=num_states)
        init = rng.normal(size=num_states)
        result = deepirl.state_visitation(grid, jnp.asarray(policy), jnp.asarray(init), tol=TIGHT)
        assert bool(result.converged)
        np.testing.assert_allclose(
            result.d, oracles.state_visitation(p, policy, init, discount, term), atol=ORACLE_ATOL
        )


def test_grid_visitation_matches_the_general_path_above_the_anderson_limit():
    # 66 x 66 > ANDERSON_MAX_STATES: plain iteration, float32, the grid's stencils against its
    # successor lists (the general push every MDP kind has).
    side = 66
    assert side * side > deepirl.planning.fixed_point.ANDERSON_MAX_STATES
    rng = np.random.default_rng(3)
    term = rng.random(side * side) < 0.05
    grid = deepirl.grid_mdp(side, side, determinism=0.8, terminal=term)
    policy = deepirl.soft_value_iteration(grid, jnp.asarray(rng.normal(size=side * side), jnp.float32)).policy
    fast = deepirl.state_visitation(grid, policy, grid.start)
    general = deepirl.state_visitation(grid.to_tabular(), policy, grid.start)
    assert bool(fast.converged) and bool(general.converged)
    assert np.all(np.asarray(fast.d)[term] == 0.0)
    error = float(jnp.sum(jnp.abs(fast.d - general.d)) / jnp.sum(jnp.abs(general.d)))
    # Each is within tol γ / (1 - γ) of the exact mass, so they are within twice that of each other.
    assert error <= 2 * deepirl.planning.VISITATION_TOL * 0.9 / 0.1 + 1e-6


# --- identities ----------------------------------------------------------------------------------


def test_policy_rows_sum_to_one_and_zero_reward_is_uniform():
    grid = deepirl.grid_mdp(5, 5)  # the size of _grid below: its compiled solver serves both tests
    sol = deepirl.soft_value_iteration(grid, jnp.asarray(np.random.default_rng(0).normal(size=25), jnp.float32))
    np.testing.assert_allclose(sol.policy.sum(axis=1), 1.0, atol=1e-6)
    zero = deepirl.soft_value_iteration(grid, jnp.zeros(25))
    np.testing.assert_allclose(zero.policy, 0.2, atol=1e-6)


def test_visitation_mass_is_init_over_one_minus_discount(x64):
    for rng, p, discount, _ in random_cases():
        mdp = tabular_from_dense(p, discount)
        policy = rng.dirichlet(np.ones(p.shape[1]), size=p.shape[0])
        init = rng.dirichlet(np.ones(p.shape[0])) * 3.0
        d = deepirl.state_visitation(mdp, jnp.asarray(policy), jnp.asarray(init), tol=TIGHT).d
        np.testing.assert_allclose(d.sum(), 3.0 / (1 - discount), rtol=1e-10)


def test_value_iteration_ties_go_to_stay():
    grid = deepirl.grid_mdp(5, 5)  # _grid's size: one compiled value iteration
    sol = deepirl.value_iteration(grid, jnp.full(25, 2.0))
    assert np.all(np.asarray(sol.actions) == 0)


def test_warm_start_converges_to_same_values(x64):
    grid = deepirl.grid_mdp(8, 8)
    reward = jnp.asarray(np.random.default_rng(3).normal(size=64))
    cold = deepirl.soft_value_iteration(grid, reward, tol=TIGHT)
    warm = deepirl.soft_value_iteration(grid, reward + 1e-3, tol=TIGHT, init_v=cold.v)
    again = deepirl.soft_value_iteration(grid, reward + 1e-3, tol=TIGHT)
    np.testing.assert_allclose(warm.v, again.v, atol=1e-9)
    assert int(warm.iterations) < int(again.iterations)


def test_non_convergence_is_reported():
    grid = deepirl.grid_mdp(5, 5, discount=0.99)
    reward = jnp.asarray(np.random.default_rng(0).normal(size=25), jnp.float32)
    with pytest.warns(deepirl.NotConvergedWarning, match="did not converge within 3 sweeps"):
        sol = deepirl.soft_value_iteration(grid, reward, max_iter=3)
    assert not bool(sol.converged) and int(sol.iterations) == 3
    # Under jit no warning can be raised: the flag carries it.
    flag = jax.jit(lambda r: deepirl.soft_value_iteration(grid, r, max_iter=3).converged)(reward)
    assert not bool(flag)


def test_solvers_jit_and_vmap_over_rewards():
    grid = deepirl.grid_mdp(5, 5)  # _grid's size: the unbatched solves reuse its compiled solver
    rewards = jnp.asarray(np.random.default_rng(0).normal(size=(3, 25)), jnp.float32)
    batched = jax.vmap(lambda r: deepirl.soft_value_iteration(grid, r).v)(rewards)
    single = jnp.stack([deepirl.soft_value_iteration(grid, r).v for r in rewards])
    np.testing.assert_allclose(batched, single, atol=1e-4)


# --- Monte-Carlo check of the visitation -----------------------------------------------------------


def test_visitation_matches_monte_carlo_rollouts():
    """Σ_t γ^t P(s_t = s) from sampled rollouts equals D within sampling error."""
    rng = np.random.default_rng(11)
    # _grid's 5x5 size (below): its compiled float32 solve and visitation serve.
    grid = deepirl.grid_mdp(5, 5, discount=0.8)
    p = oracles.grid_dense(5, 5, 0.7)
    reward = rng.normal(size=25)
    policy = np.asarray(deepirl.soft_value_iteration(grid, jnp.asarray(reward, jnp.float32)).policy, np.float64)
    policy /= policy.sum(axis=1, keepdims=True)
    start = np.zeros(25)
    start[7] = 1.0
    d = np.asarray(deepirl.state_visitation(grid, jnp.asarray(policy, jnp.float32), jnp.asarray(start, jnp.float32), tol=1e-7).d)

    runs, horizon = 20000, 60  # 0.8^60 ~ 1.5e-6: truncation negligible
    states = np.full(runs, 7)
    counts = np.zeros((runs, 25))
    cum_pi = np.cumsum(policy, axis=1)
    cum_p = np.cumsum(p, axis=2)
    for t in range(horizon):
        np.add.at(counts, (np.arange(runs), states), 0.8**t)
        actions = np.minimum((rng.random(runs)[:, None] > cum_pi[states]).sum(axis=1), 4)
        states = np.minimum((rng.random(runs)[:, None] > cum_p[states, actions]).sum(axis=1), 24)
    estimate = counts.mean(axis=0)
    stderr = counts.std(axis=0) / np.sqrt(runs)
    assert np.all(np.abs(estimate - d) <= 5 * stderr + 1e-3), np.max(np.abs(estimate - d) / (stderr + 1e-9))
    np.testing.assert_allclose(d.sum(), 1 / (1 - 0.8), rtol=1e-5)


# --- extreme rewards -----------------------------------------------------------------------------

_grid = deepirl.grid_mdp(5, 5)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1e4, 1e4, allow_nan=False, width=32), min_size=25, max_size=25),
)
def test_no_nan_or_inf_for_large_rewards(values):
    reward = jnp.asarray(values, jnp.float32)
    sol = deepirl.soft_value_iteration(_grid, reward)
    assert bool(sol.converged)
    for x in (sol.v, sol.q, sol.log_policy, sol.policy):
        assert bool(jnp.all(jnp.isfinite(x)))
    np.testing.assert_allclose(sol.policy.sum(axis=1), 1.0, atol=1e-5)
    d = deepirl.state_visitation(_grid, sol.policy, _grid.start)
    assert bool(jnp.all(jnp.isfinite(d.d))) and bool(d.converged)
    hard = deepirl.value_iteration(_grid, reward)
    assert bool(jnp.all(jnp.isfinite(hard.v)))


# --- bad input -----------------------------------------------------------------------------------


def test_reward_errors():
    grid = deepirl.grid_mdp(2, 3)
    with pytest.raises(ValueError, match=r"reward must have shape \(6,\)"):
        deepirl.soft_value_iteration(grid, jnp.zeros(5))
    with pytest.raises(ValueError, match="reward is nan at state 2"):
        deepirl.soft_value_iteration(grid, jnp.array([0, 0, jnp.nan, 0, 0, 0.0]))
    with pytest.raises(ValueError, match="reward is inf at state 0"):
        deepirl.value_iteration(grid, jnp.array([jnp.inf, 0, 0, 0, 0, 0.0]))


def test_policy_errors():
    grid = deepirl.grid_mdp(2, 2)
    with pytest.raises(ValueError, match=r"policy must have shape \(4, 5\)"):
        deepirl.state_visitation(grid, jnp.ones((4, 4)) / 4, grid.start)
    bad = np.full((4, 5), 0.2)
    bad[3, 0] = 0.5
    with pytest.raises(ValueError, match="policy row of state 3 sums to"):
        deepirl.state_visitation(grid, jnp.asarray(bad), grid.start)
    with pytest.raises(ValueError, match=r"init must have shape \(4,\)"):
        deepirl.state_visitation(grid, jnp.full((4, 5), 0.2), jnp.ones(3))


# --- goal-conditioned variant (Algorithms 2 and 3) -------------------------------------------------


def test_goal_value_iteration_matches_path_enumeration(x64):
    """On a deterministic 1 x 4 corridor, V(s) = log Σ over paths to the goal of exp(Σ rewards)."""
    grid = deepirl.grid_mdp(1, 4, determinism=1.0)
    reward = jnp.array([-1.0, -2.0, -0.5, 0.0])
    goal = 3
    horizon = 6
    sol = deepirl.planning.goal_soft_value_iteration(grid, reward, goal, horizon=horizon)

    # Brute force over action sequences: V_h(s) = log Σ_a exp(r(s) + V_{h-1}(succ(s, a))).
    succ = grid.successor_table()
    v = np.full(4, -np.inf)
    v[goal] = 0.0
    for _ in range(horizon):
        v = np.logaddexp.reduce(np.asarray(reward)[:, None] + v[succ], axis=1)
        v[goal] = 0.0
    np.testing.assert_allclose(sol.v[:goal], v[:goal], atol=1e-10)
    np.testing.assert_allclose(jnp.exp(sol.log_policy).sum(axis=1), 1.0, atol=1e-10)


def test_goal_value_iteration_with_noise_from_minus_infinity_keeps_minus_infinity(x64):
    # With 30 % noise no action sequence reaches the goal with certainty: V stays -inf, π uniform.
    sol = deepirl.planning.goal_soft_value_iteration(deepirl.grid_mdp(3, 3), -jnp.ones(9), 8, horizon=20)
    assert np.all(np.isneginf(np.asarray(sol.v)[:8])) and float(sol.v[8]) == 0.0
    np.testing.assert_allclose(sol.policy, 0.2, atol=1e-12)


def test_goal_value_iteration_converges_from_zero(x64):
    grid = deepirl.grid_mdp(4, 4)
    # Undiscounted soft values are finite only if each step costs more than log(5) (the entropy).
    reward = -3.0 * jnp.ones(16)
    sol = deepirl.planning.goal_soft_value_iteration(grid, reward, 15, tol=1e-10, init_value=0.0)
    assert bool(sol.converged) and float(sol.v[15]) == 0.0
    assert bool(jnp.all(jnp.isfinite(sol.log_policy)))
    # The goal-conditioned values solve the soft Bellman equation with γ = 1 and an absorbing goal.
    p = oracles.grid_dense(4, 4, 0.7)
    q = np.asarray(reward)[:, None] + np.einsum("sat,t->sa", p, np.asarray(sol.v))
    from scipy.special import logsumexp

    np.testing.assert_allclose(np.asarray(sol.v)[:15], logsumexp(q, axis=1)[:15], atol=1e-8)


def test_goal_policy_propagation_matches_dense_recursion(x64):
    grid = deepirl.grid_mdp(3, 3)
    p = oracles.grid_dense(3, 3, 0.7)
    policy = np.random.default_rng(2).dirichlet(np.ones(5), size=9)
    mu = deepirl.planning.goal_policy_propagation(grid, jnp.asarray(policy), 0, 8, horizon=5)
    e = np.zeros(9)
    e[0] = 1.0
    total = np.zeros(9)
    for _ in range(5):
        e[8] = 0.0
        total += e
        e = np.einsum("s,sa,sat->t", e, policy, p)
    np.testing.assert_allclose(mu, total, atol=1e-12)
    assert float(mu[8]) == 0.0


def test_accelerated_and_plain_iteration_reach_the_same_fixed_point(x64):
    """Anderson acceleration changes the path, not the answer, and needs fewer sweeps."""
    from deepirl.planning.common import soft_sweep
    from deepirl.planning.fixed_point import anderson_fixed_point, iterate_fixed_point

    grid = deepirl.grid_mdp(12, 12)
    reward = jnp.asarray(np.random.default_rng(4).normal(scale=3.0, size=144))
    step = lambda v: soft_sweep(grid, reward, v, grid.discount, grid.terminal)  # noqa: E731
    plain, plain_sweeps, plain_ok = iterate_fixed_point(step, jnp.zeros(144), 1e-11, 10_000)
    fast, fast_sweeps, fast_ok = anderson_fixed_point(step, jnp.zeros(144), 1e-11, 10_000)
    assert bool(plain_ok) and bool(fast_ok)
    np.testing.assert_allclose(fast, plain, atol=1e-9)
    assert int(fast_sweeps) < 0.6 * int(plain_sweeps)


# --- exact hard policy iteration -------------------------------------------------------------------


@pytest.mark.parametrize("terminal", [False, True])
def test_policy_iteration_matches_dense_oracle(x64, terminal):
    for rng, p, discount, term in random_cases(terminal):
        mdp = tabular_from_dense(p, discount, term)
        reward = rng.normal(size=p.shape[0])
        sol = deepirl.planning.policy_iteration(mdp, jnp.asarray(reward), tol=TIGHT)
        v, q = oracles.policy_iteration(p, reward, discount, term)
        assert bool(sol.converged)
        np.testing.assert_allclose(sol.v, v, atol=ORACLE_ATOL)
        np.testing.assert_allclose(sol.q, q, atol=ORACLE_ATOL)
        live = ~term
        np.testing.assert_array_equal(np.asarray(sol.actions)[live], np.argmax(q, axis=1)[live])
        # Any warm start reaches the same optimum; from the optimal policy one evaluation suffices.
        start = rng.integers(p.shape[1], size=p.shape[0])
        warm = deepirl.planning.policy_iteration(mdp, jnp.asarray(reward), init_policy=jnp.asarray(start), tol=TIGHT)
        np.testing.assert_allclose(warm.q, q, atol=ORACLE_ATOL)
        again = deepirl.planning.policy_iteration(mdp, jnp.asarray(reward), init_policy=sol.actions, init_v=sol.v, tol=TIGHT)
        assert int(again.iterations) == 1


def test_policy_iteration_matches_value_iteration_on_grids(x64):
    # Two random rewards on the 5x6 grid of test_grid_solvers_match_dense_oracle (its compiled value
    # iteration serves; one compiled policy iteration).
    for height, width, seed in ((5, 6, 0), (5, 6, 1)):
        grid = deepirl.grid_mdp(height, width, determinism=0.7, discount=0.9)
        reward = jnp.asarray(np.random.default_rng(seed).normal(scale=3.0, size=height * width))
        pi = deepirl.planning.policy_iteration(grid, reward, tol=TIGHT)
        vi = deepirl.value_iteration(grid, reward, tol=TIGHT)
        assert bool(pi.converged) and 1 < int(pi.iterations) < 20
        np.testing.assert_allclose(pi.v, vi.v, atol=ORACLE_ATOL)
        np.testing.assert_allclose(pi.q, vi.q, atol=ORACLE_ATOL)
        np.testing.assert_array_equal(pi.actions, vi.actions)
        np.testing.assert_allclose(pi.v, oracles.value_iteration(oracles.grid_dense(height, width, 0.7), np.asarray(reward), 0.9)[0], atol=ORACLE_ATOL)


def test_policy_iteration_float32_grid_ties_and_warm_start():
    grid = deepirl.grid_mdp(32, 32)
    # Constant reward: every action ties, the greedy policy is "stay" everywhere.
    flat = deepirl.planning.policy_iteration(grid, jnp.full(1024, 2.0, jnp.float32))
    assert np.all(np.asarray(flat.actions) == 0) and bool(flat.converged)
    np.testing.assert_allclose(flat.v, 20.0, rtol=1e-5)
    rng = np.random.default_rng(5)
    reward = jnp.asarray(5.0 * (rng.random(1024) < 0.1) - 10.0 * (rng.random(1024) < 0.2), jnp.float32)
    cold = deepirl.planning.policy_iteration(grid, reward)
    vi = deepirl.value_iteration(grid, reward, tol=1e-6)
    np.testing.assert_allclose(cold.v, vi.v, atol=1e-3)
    nearby = reward.at[500:505].add(2.0)
    warm = deepirl.planning.policy_iteration(grid, nearby, init_policy=cold.actions, init_v=cold.v)
    fresh = deepirl.planning.policy_iteration(grid, nearby)
    np.testing.assert_allclose(warm.q, fresh.q, atol=1e-3)
    assert int(warm.iterations) < int(fresh.iterations)


def test_policy_iteration_reports_non_convergence_and_rejects_bad_policies():
    grid = deepirl.grid_mdp(6, 6)
    reward = jnp.asarray(np.random.default_rng(0).normal(size=36), jnp.float32)
    with pytest.warns(deepirl.NotConvergedWarning, match="policy iteration"):
        sol = deepirl.planning.policy_iteration(grid, reward, max_policy_iter=1)
    assert not bool(sol.converged) and int(sol.iterations) == 1
    with pytest.raises(ValueError, match=r"init_policy must be integer actions of shape \(36,\)"):
        deepirl.planning.policy_iteration(grid, reward, init_policy=jnp.zeros(35, jnp.int32))
    with pytest.raises(ValueError, match="init_policy has action 5 at state 3, outside 0..4"):
        deepirl.planning.policy_iteration(grid, reward, init_policy=jnp.zeros(36, jnp.int32).at[3].set(5))
    with pytest.raises(ValueError, match="init_policy must be integer actions"):
        deepirl.planning.policy_iteration(grid, reward, init_policy=jnp.zeros(36))
    with pytest.raises(ValueError, match="max_policy_iter must be at least 1"):
        deepirl.planning.policy_iteration(grid, reward, max_policy_iter=0)
