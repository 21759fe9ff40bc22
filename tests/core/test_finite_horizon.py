"""Finite-horizon soft values, time-indexed occupancy and the MCE objective against plain references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

import deepirl
from deepirl import Demonstrations, InputError
from deepirl.mce import mce_gradient, mce_log_likelihood, mce_statistics
from deepirl.planning.finite_horizon import finite_horizon_occupancy, finite_horizon_soft_values

from ..conftest import random_dense_mdp, tabular_from_dense

pytestmark = pytest.mark.usefixtures("x64")


# --- plain NumPy references -----------------------------------------------------------------------


def reference_values(p, reward, horizon, discount, terminal):
    """Q_t = r + γ P V_{t+1}, V_t = logsumexp_a Q_t, V_H = 0; terminal states V = 0, π uniform."""
    num_states, num_actions, _ = p.shape
    v = np.zeros((horizon + 1, num_states))
    q = np.zeros((horizon, num_states, num_actions))
    for t in reversed(range(horizon)):
        q[t] = reward[:, None] + discount * p @ v[t + 1]
        q[t][terminal] = -np.log(num_actions)
        v[t] = np.where(terminal, 0.0, logsumexp(q[t], axis=1))
    log_pi = q - logsumexp(q, axis=2, keepdims=True)
    return v, q, log_pi


def reference_occupancy(p, policy, start, terminal):
    d = [np.where(terminal, 0.0, start)]
    for t in range(policy.shape[0]):
        moved = np.einsum("s,sa,sax->x", d[-1], policy[t], p)
        d.append(np.where(terminal, 0.0, moved))
    return np.stack(d)


def reference_log_likelihood(p, reward, horizon, discount, terminal, states, actions, mask):
    _, _, log_pi = reference_values(p, reward, horizon, discount, terminal)
    total = 0.0
    for i in range(states.shape[0]):
        for t in range(states.shape[1]):
            if mask[i, t]:
                total += log_pi[t, states[i, t], actions[i, t]]
    return total


def sample_paths(rng, p, policy, start, terminal, count, lengths=None):
    """Trajectories of a time-indexed policy; a path stops at a terminal state or at ``lengths[i]``."""
    horizon, num_states, num_actions = policy.shape
    states = np.zeros((count, horizon), np.int64)
    actions = np.zeros((count, horizon), np.int64)
    mask = np.zeros((count, horizon), bool)
    for i in range(count):
        s = rng.choice(num_states, p=start)
        for t in range(horizon if lengths is None else lengths[i]):
            if terminal[s]:
                break
            a = rng.choice(num_actions, p=policy[t, s])
            states[i, t], actions[i, t], mask[i, t] = s, a, True
            s = rng.choice(num_states, p=p[s, a])
    return states, actions, mask


def case(seed, num_states=7, num_actions=3, *, terminal=False, discount=None):
    rng = np.random.default_rng(seed)
    p, gamma, term = random_dense_mdp(rng, num_states, num_actions, terminal=terminal)
    start = rng.dirichlet(np.ones(num_states))
    start[term] = 0.0
    start /= start.sum()
    mdp = deepirl.TabularMDP(
        np.broadcast_to(np.arange(num_states), p.shape), p, discount=gamma, terminal=term, start=start
    )
    reward = rng.normal(size=num_states)
    return rng, p, (gamma if discount is None else discount), term, start, mdp, reward


# --- the solver and the occupancy -----------------------------------------------------------------


@pytest.mark.parametrize("terminal", [False, True])
@pytest.mark.parametrize("discount", [0.9, 1.0])
def test_soft_values_match_the_dense_reference(terminal, discount):
    for seed in range(4):
        _, p, gamma, term, _, mdp, reward = case(seed, terminal=terminal, discount=discount)
        solution = finite_horizon_soft_values(mdp, reward, 6, discount=gamma)
        v, q, log_pi = reference_values(p, reward, 6, gamma, term)
        np.testing.assert_allclose(solution.v, v[:-1], atol=1e-12)
        np.testing.assert_allclose(solution.q, q, atol=1e-12)
        np.testing.assert_allclose(solution.log_policy, log_pi, atol=1e-12)


def test_the_last_step_is_the_reward_and_its_policy_uniform():
    _, _, _, _, _, mdp, reward = case(0)
    solution = finite_horizon_soft_values(mdp, reward, 3)
    np.testing.assert_allclose(solution.q[-1], np.broadcast_to(reward[:, None], (7, 3)), atol=1e-14)
    np.testing.assert_allclose(solution.policy[-1], 1 / 3, atol=1e-14)


def test_a_long_horizon_approaches_the_discounted_solution():
    _, _, gamma, _, _, mdp, reward = case(1)
    finite = finite_horizon_soft_values(mdp, reward, 400)
    infinite = deepirl.soft_value_iteration(mdp, reward, tol=1e-12, max_iter=20_000)
    np.testing.assert_allclose(finite.v[0], infinite.v, atol=1e-9)
    np.testing.assert_allclose(finite.log_policy[0], infinite.log_policy, atol=1e-9)


@pytest.mark.parametrize("terminal", [False, True])
def test_occupancy_matches_the_reference_and_monte_carlo(terminal):
    rng, p, gamma, term, start, mdp, reward = case(2, terminal=terminal)
    policy = finite_horizon_soft_values(mdp, reward, 5).policy
    d, total = finite_horizon_occupancy(mdp, policy, discount=gamma)
    expected = reference_occupancy(p, np.asarray(policy), start, term)
    np.testing.assert_allclose(d, expected, atol=1e-13)
    np.testing.assert_allclose(total, (gamma ** np.arange(6)) @ expected, atol=1e-13)
    # Monte Carlo: where 4000 sampled processes are at each time.
    count = 4000
    states, _, mask = sample_paths(rng, p, np.asarray(policy), start, term, count)
    empirical = np.zeros((5, 7))
    for t in range(5):
        np.add.at(empirical[t], states[mask[:, t], t], 1.0 / count)
    np.testing.assert_allclose(empirical, expected[:5], atol=0.035)


def test_occupancy_of_a_stationary_start_keeps_its_mass_without_terminals():
    _, _, _, _, start, mdp, reward = case(3)
    policy = finite_horizon_soft_values(mdp, reward, 4).policy
    d, _ = finite_horizon_occupancy(mdp, policy)
    np.testing.assert_allclose(np.asarray(d).sum(axis=1), 1.0, atol=1e-13)


def test_bad_inputs_are_named():
    _, _, _, _, _, mdp, reward = case(0)
    with pytest.raises(InputError, match="horizon must be a positive integer"):
        finite_horizon_soft_values(mdp, reward, 0)
    with pytest.raises(InputError, match="discount must lie in"):
        finite_horizon_soft_values(mdp, reward, 3, discount=1.5)
    with pytest.raises(InputError, match=r"\[H, 7, 3\]"):
        finite_horizon_occupancy(mdp, np.full((7, 3), 1 / 3))
    bad = np.full((2, 7, 3), 1 / 3)
    bad[1, 4] = [0.5, 0.5, 0.5]
    with pytest.raises(InputError, match="state 4 at time 1 sums to 1.5"):
        finite_horizon_occupancy(mdp, bad)


# --- the objective --------------------------------------------------------------------------------


def demonstrations_of(rng, p, mdp, reward, start, term, horizon, count, lengths=None, gamma=None):
    policy = np.asarray(finite_horizon_soft_values(mdp, reward, horizon, discount=gamma).policy)
    states, actions, mask = sample_paths(rng, p, policy, start, term, count, lengths)
    return Demonstrations(states, actions, mask)


@pytest.mark.parametrize("discount", [0.8, 1.0])
@pytest.mark.parametrize("terminal", [False, True])
def test_the_demonstrations_form_is_the_log_likelihood_of_the_actions(discount, terminal):
    rng, p, gamma, term, start, mdp, reward = case(4, terminal=terminal, discount=discount)
    demos = demonstrations_of(rng, p, mdp, reward, start, term, 6, 12, lengths=rng.integers(1, 7, 12), gamma=gamma)
    other = rng.normal(size=7)
    value = mce_log_likelihood(mdp, other, demos, 6, discount=gamma, start="demonstrations")
    expected = reference_log_likelihood(
        p, other, 6, gamma, term, np.asarray(demos.states), np.asarray(demos.actions), np.asarray(demos.mask)
    )
    np.testing.assert_allclose(value, expected, rtol=1e-12)


def test_the_initial_form_is_the_log_likelihood_for_deterministic_moves_from_one_start():
    rng = np.random.default_rng(5)
    num_states, num_actions = 8, 3
    p = np.zeros((num_states, num_actions, num_states))
    p[np.arange(num_states)[:, None], np.arange(num_actions)[None, :], rng.integers(num_states, size=(num_states, num_actions))] = 1
    start = np.eye(num_states)[2]
    mdp = deepirl.TabularMDP.from_dense(p, discount=0.9, start=start)
    reward = rng.normal(size=num_states)
    demos = demonstrations_of(rng, p, mdp, reward, start, np.zeros(num_states, bool), 5, 9, gamma=1.0)
    other = rng.normal(size=num_states)
    initial = mce_log_likelihood(mdp, other, demos, 5, discount=1.0, start="initial")
    actions = mce_log_likelihood(mdp, other, demos, 5, discount=1.0, start="demonstrations")
    np.testing.assert_allclose(initial, actions, rtol=1e-12)


@pytest.mark.parametrize("start", ["initial", "demonstrations"])
@pytest.mark.parametrize("discount", [0.85, 1.0])
@pytest.mark.parametrize("terminal", [False, True])
def test_the_gradient_matches_finite_differences(start, discount, terminal):
    rng, p, gamma, term, start_dist, mdp, reward = case(6, terminal=terminal, discount=discount)
    horizon = 5
    lengths = None if start == "initial" and not terminal else rng.integers(1, horizon + 1, 10)
    demos = demonstrations_of(rng, p, mdp, reward, start_dist, term, horizon, 10, lengths, gamma=gamma)
    if start == "initial" and terminal:
        demos = _complete_only(mdp, demos, horizon)
    stats = mce_statistics(mdp, demos, horizon, discount=gamma, start=start)
    at = jnp.asarray(rng.normal(size=7))
    grad = jax.grad(lambda r: mce_log_likelihood(mdp, r, stats))(at)
    eps = 1e-6
    numeric = np.array([
        (mce_log_likelihood(mdp, at.at[s].add(eps), stats) - mce_log_likelihood(mdp, at.at[s].add(-eps), stats)) / (2 * eps)
        for s in range(7)
    ])
    np.testing.assert_allclose(grad, numeric, atol=1e-7)
    result = mce_gradient(mdp, at, stats)
    np.testing.assert_allclose(result.grad, grad, atol=1e-12)
    np.testing.assert_allclose(result.log_likelihood, mce_log_likelihood(mdp, at, stats), rtol=1e-13)


def _complete_only(mdp, demos, horizon):
    """The trajectories that cover the horizon or whose last move can enter a terminal state."""
    dense = mdp.to_dense()
    keep = []
    for i in range(demos.num_trajectories):
        length = int(np.asarray(demos.mask[i]).sum())
        if length == 0:
            continue
        s, a = int(demos.states[i, length - 1]), int(demos.actions[i, length - 1])
        if length == horizon or dense[s, a][np.asarray(mdp.terminal)].sum() > 0:
            keep.append(i)
    assert len(keep) >= 3
    return Demonstrations(demos.states[np.array(keep)], demos.actions[np.array(keep)], demos.mask[np.array(keep)])


def test_at_the_optimum_of_the_initial_form_the_occupancies_match():
    """Tabular rewards ascend the dual until the discounted occupancy from P_0 equals the demonstrations'.

    From one start state: otherwise the sampled first states differ from P_0 and no reward can move
    the occupancy at time 0 (the gap there is the sample's).
    """
    rng, p, gamma, term, _, _, reward = case(7)
    start = np.eye(7)[0]
    mdp = deepirl.TabularMDP.from_dense(p, discount=gamma, start=start)
    demos = demonstrations_of(rng, p, mdp, reward, start, term, 4, 200, gamma=gamma)
    stats = mce_statistics(mdp, demos, 4, start="initial")
    ascend = jax.jit(lambda r: jax.lax.fori_loop(0, 8000, lambda _, r: r + 0.5 * mce_gradient(mdp, r, stats).grad / 200, r))
    r = ascend(jnp.zeros(7))
    solution = finite_horizon_soft_values(mdp, r, 4)
    d, _ = finite_horizon_occupancy(mdp, solution.policy)
    model = (gamma ** np.arange(4)) @ np.asarray(d)[:4]
    np.testing.assert_allclose(model * 200, stats.target, atol=1e-5 * 200)


def test_a_grid_gives_the_same_objective_as_its_table():
    grid = deepirl.grid_mdp(4, 5, discount=0.9, determinism=0.7)
    table = grid.to_tabular()
    rng = np.random.default_rng(8)
    reward = rng.normal(size=20)
    uniform = np.full((4, 20, 5), 0.2)
    states, actions, mask = sample_paths(rng, table.to_dense(), uniform, np.asarray(grid.start), np.zeros(20, bool), 6)
    demos = Demonstrations(states, actions, mask)
    for start in ("initial", "demonstrations"):
        on_grid = mce_gradient(grid, reward, demos, 4, start=start)
        on_table = mce_gradient(table, reward, demos, 4, start=start)
        np.testing.assert_allclose(on_grid.log_likelihood, on_table.log_likelihood, rtol=1e-12)
        np.testing.assert_allclose(on_grid.grad, on_table.grad, atol=1e-12)


def test_bad_demonstrations_are_named():
    rng, p, gamma, term, start, mdp, reward = case(0)
    start = np.eye(7)[0]
    mdp0 = deepirl.TabularMDP.from_dense(p, discount=0.9, start=start)
    states = _feasible(p, 0, 3, 4)
    actions = np.zeros((3, 4), np.int64)
    with pytest.raises(InputError, match="trajectory 0 has 4 steps, more than the horizon of 3"):
        mce_statistics(mdp0, Demonstrations(states, actions), 3)
    gap = np.ones((3, 4), bool)
    gap[1, 1] = False
    with pytest.raises(InputError, match="trajectory 1 has a gap at step 1"):
        mce_statistics(mdp0, Demonstrations(states, actions, gap), 4)
    with pytest.raises(InputError, match="trajectory 0 starts in state 3, which the MDP's start distribution gives probability 0"):
        mce_statistics(mdp0, Demonstrations([[3]], [[0]]), 1, start="initial")
    short = np.ones((3, 4), bool)
    short[2, 2:] = False
    with pytest.raises(InputError, match="trajectory 2 has 2 steps, fewer than the horizon of 4"):
        mce_statistics(mdp0, Demonstrations(states, actions, short), 4, start="initial")
    with pytest.raises(InputError, match="start must be one of"):
        mce_statistics(mdp0, Demonstrations([[0]], [[0]]), 1, start="uniform")
    with pytest.raises(InputError, match="give the horizon"):
        mce_log_likelihood(mdp0, reward, Demonstrations([[0]], [[0]]))


def _feasible(p, first, count, length):
    """``count`` copies of the most likely state sequence under action 0 from ``first``."""
    states = [first]
    for _ in range(length - 1):
        states.append(int(np.argmax(p[states[-1], 0])))
    return np.tile(np.array(states), (count, 1))


# --- training on the finite horizon ----------------------------------------------------------------


def test_fit_with_a_horizon_ascends_the_finite_horizon_objective_to_its_optimum():
    from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig

    rng, p, gamma, term, start, mdp, reward = case(9)
    features = rng.normal(size=(7, 3))
    demos = demonstrations_of(rng, p, mdp, features @ np.array([1.0, -0.5, 0.3]), start, term, 6, 40, gamma=gamma)
    problem = deepirl.Problem(mdp, jnp.asarray(features), demos)
    for horizon_start in ("initial", "demonstrations"):
        config = TrainConfig(horizon=6, horizon_start=horizon_start, iterations=1500, patience=0)
        result = deepirl.fit(problem, ModelConfig(kind="linear", standardise=False),
                             OptimiserConfig(name="adam", learning_rate=0.05, weight_decay=0.0), config, progress=False)
        learned = np.asarray(result.model(jnp.asarray(features))).reshape(-1)
        value = mce_log_likelihood(mdp, learned, demos, 6, start=horizon_start)
        np.testing.assert_allclose(result.log_likelihood, value, rtol=1e-9)
        assert result.history["objective"][-1] > result.history["objective"][0]
        # The gradient in θ, Φᵀ ∂L/∂r, has all but vanished (from its size at θ = 0).
        at_zero = np.linalg.norm(features.T @ mce_gradient(mdp, np.zeros(7), demos, 6, start=horizon_start).grad)
        at_end = np.linalg.norm(features.T @ mce_gradient(mdp, learned, demos, 6, start=horizon_start).grad)
        assert at_end < 1e-3 * at_zero, (at_end, at_zero)
        assert set(result.history["sweeps"]) == {12}  # H backups and H pushes, exactly


def test_the_horizon_settings_are_checked():
    from deepirl.train import TrainConfig

    with pytest.raises(InputError, match="horizon"):
        TrainConfig(horizon=0)
    with pytest.raises(InputError, match="horizon_start must be one of initial, demonstrations"):
        TrainConfig(horizon=3, horizon_start="uniform")
    with pytest.raises(InputError, match=r"horizon_discount must lie in \[0, 1\]"):
        TrainConfig(horizon=3, horizon_discount=1.5)


def test_train_with_a_horizon_and_held_out_selection_on_the_command_line(tmp_path, capsys):
    import json

    from deepirl.cli import main

    args = ["train", "--env", "objectworld", "--seed", "1", "--size", "8", "--features", "continuous",
            "--demos", "9", "--iterations", "20", "--hidden", "4", "--horizon", "8", "--horizon-discount", "1",
            "--select", "weight_decay=100,0.001", "--folds", "3", "--out", str(tmp_path)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "horizon=8 horizon_discount=1" in err and "selected weight_decay=0.001" in err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["selected_configs"]["train"]["horizon"] == 8
    table = json.loads((tmp_path / "selection.json").read_text())["table"]
    assert all(np.isfinite(row["mean"]) for row in table)
    assert main(args[:-2] + ["--horizon", "4", "--out", str(tmp_path / "short")]) != 0
    assert "trajectory 0 has 8 steps, more than the horizon of 4" in capsys.readouterr().err
