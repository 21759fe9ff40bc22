"""Metrics (SPEC §5) against dense float64 oracles and identities; the transfer protocol (SPEC §2.6)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import deepirl
from deepirl.paper.benchmarks import ObjectworldConfig, make
from deepirl.metrics import (
    RewardScores,
    expected_value_difference,
    held_out_log_likelihood,
    misprediction_rate,
    optimal_policy,
    policy_value,
    reward_correlation,
    score_reward,
)
from deepirl.paper.protocol import evaluate_transfer, run_seed, transfer_seeds, transfer_worlds
from deepirl.sampling import sample_demonstrations

from .. import oracles

GRID = (4, 5)
DISCOUNT = 0.9


@pytest.fixture(scope="module")
def small_grid():
    mdp = deepirl.grid_mdp(*GRID, determinism=0.7, discount=DISCOUNT)
    return mdp, oracles.grid_dense(*GRID, 0.7)


def oracle_evd(dense, true_reward, learned_reward, model):
    """SPEC §5.1 in float64: optimal policies of each reward, evaluated exactly under the true one."""

    def policy(reward):
        if model == "soft":
            return np.exp(oracles.soft_value_iteration(dense, reward, DISCOUNT)[2])
        q = oracles.value_iteration(dense, reward, DISCOUNT)[1]
        return np.eye(dense.shape[1])[np.argmax(q, axis=1)]

    def value(pi):
        return oracles.policy_evaluation(dense, true_reward, pi, DISCOUNT).mean()

    return value(policy(true_reward)) - value(policy(learned_reward))


@pytest.mark.parametrize("model", ["standard", "soft"])
@pytest.mark.parametrize("seed", range(4))
def test_evd_matches_the_dense_oracle(small_grid, model, seed):
    mdp, dense = small_grid
    rng = np.random.default_rng(seed)
    true_reward, learned_reward = rng.normal(size=(2, 20)) * 3.0
    evd = expected_value_difference(mdp, true_reward, learned_reward, model=model)
    assert float(evd) == pytest.approx(oracle_evd(dense, true_reward, learned_reward, model), abs=1e-3)


@pytest.mark.parametrize("name", ["objectworld", "binaryworld"])
def test_evd_of_the_true_reward_is_zero(name):
    world = make(name, seed=0)
    for model in ("standard", "soft"):
        assert float(expected_value_difference(world.mdp, world.true_reward, world.reward_map, model=model)) == 0.0
        assert float(misprediction_rate(world.mdp, world.true_reward, world.true_reward, model=model)) == pytest.approx(0.0, abs=1e-7)


def test_evd_is_exact_on_a_full_size_world():
    """Float32 EVD on 32x32 against a float64 linear solve of the same two greedy policies."""
    world = make("objectworld", seed=1)
    learned = world.true_reward + jax.random.normal(jax.random.key(0), (1024,)) * 4.0
    dense = world.mdp.to_dense()
    true = np.asarray(world.true_reward, np.float64)
    values = [
        oracles.policy_evaluation(dense, true, np.asarray(optimal_policy(world.mdp, r), np.float64), DISCOUNT).mean()
        for r in (world.true_reward, learned)
    ]
    evd = float(expected_value_difference(world.mdp, world.true_reward, learned))
    assert evd > 1.0
    assert evd == pytest.approx(values[0] - values[1], abs=1e-3)


# SPEC §2.4 / §3.2 sanity figures. A constant reward ties every action, so its greedy policy is
# "stay"; the stay policy's transition matrix is symmetric, so from a uniform start its occupancy
# stays uniform and its mean value is exactly mean(r) / (1 - γ).
@pytest.mark.parametrize("name, low, high", [("objectworld", 30.0, 45.0), ("binaryworld", 26.0, 31.0)])
def test_evd_of_a_constant_reward_is_the_published_scale(name, low, high):
    evds = []
    for seed in range(4):
        world = make(name, seed=seed)
        constant = jnp.full((1024,), 0.5)
        stay = optimal_policy(world.mdp, constant)
        np.testing.assert_array_equal(np.asarray(stay)[:, 0], 1.0)
        optimum = policy_value(world.mdp, world.true_reward, optimal_policy(world.mdp, world.true_reward))
        evd = float(expected_value_difference(world.mdp, world.true_reward, constant))
        assert evd == pytest.approx(float(optimum) - float(world.true_reward.mean()) / (1 - DISCOUNT), abs=1e-3)
        assert float(expected_value_difference(world.mdp, world.true_reward, constant, model="soft")) > 0.5 * evd
        evds.append(evd)
    assert low <= min(evds) and max(evds) <= high, evds


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_standard_evd_is_never_negative(seed):
    world = make("objectworld", seed=0, size=8)
    learned = jax.random.normal(jax.random.key(seed), (64,)) * 5.0
    assert float(expected_value_difference(world.mdp, world.true_reward, learned)) >= -1e-4


def test_evd_ignores_shift_and_positive_scale_of_the_learned_reward(small_grid):
    mdp, _ = small_grid
    rng = np.random.default_rng(11)
    true_reward, learned = rng.normal(size=(2, 20))
    evd = float(expected_value_difference(mdp, true_reward, learned))
    assert float(expected_value_difference(mdp, true_reward, 3.0 * learned + 7.0)) == pytest.approx(evd, abs=1e-4)
    assert float(reward_correlation(true_reward, 3.0 * learned + 7.0)) == pytest.approx(float(reward_correlation(true_reward, learned)), abs=1e-6)


def test_misprediction(small_grid):
    mdp, dense = small_grid
    rng = np.random.default_rng(3)
    true_reward, learned = rng.normal(size=(2, 20))
    greedy_true = np.argmax(oracles.value_iteration(dense, true_reward, DISCOUNT)[1], axis=1)
    assert float(misprediction_rate(mdp, true_reward, np.zeros(20))) == pytest.approx(np.mean(greedy_true != 0))
    greedy_learned = np.argmax(oracles.value_iteration(dense, learned, DISCOUNT)[1], axis=1)
    assert float(misprediction_rate(mdp, true_reward, learned)) == pytest.approx(np.mean(greedy_true != greedy_learned))
    soft_true = np.exp(oracles.soft_value_iteration(dense, true_reward, DISCOUNT)[2])
    soft_learned = np.exp(oracles.soft_value_iteration(dense, learned, DISCOUNT)[2])
    expected = np.mean((1 - (soft_true * soft_learned).sum(1)) - (1 - (soft_true**2).sum(1)))
    assert float(misprediction_rate(mdp, true_reward, learned, model="soft")) == pytest.approx(expected, abs=1e-5)


def test_reward_correlation():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(2, 50))
    assert float(reward_correlation(x, y)) == pytest.approx(np.corrcoef(x, y)[0, 1], abs=1e-6)
    assert float(reward_correlation(x, -2 * x + 1)) == pytest.approx(-1.0, abs=1e-6)
    assert float(reward_correlation(x.reshape(5, 10), x)) == pytest.approx(1.0, abs=1e-6)
    assert np.isnan(float(reward_correlation(x, np.ones(50))))
    with pytest.raises(ValueError, match="same number of states"):
        reward_correlation(x, y[:49])


def test_held_out_log_likelihood_is_the_maxent_objective(small_grid):
    mdp, dense = small_grid
    rng = np.random.default_rng(5)
    reward = rng.normal(size=20)
    demos = sample_demonstrations(mdp, jnp.full((20, 5), 0.2), 6, key=jax.random.key(1))
    states, actions = np.asarray(demos.states).ravel(), np.asarray(demos.actions).ravel()
    expected = oracles.log_likelihood(dense, reward, DISCOUNT, states, actions)
    total = float(held_out_log_likelihood(mdp, reward, demos))
    assert total == pytest.approx(expected, rel=1e-4)
    assert total == pytest.approx(float(deepirl.maxent_log_likelihood(mdp, reward, demos)), rel=1e-5)
    assert float(held_out_log_likelihood(mdp, reward, demos, mean=True)) == pytest.approx(expected / 48, rel=1e-4)


def test_score_reward_agrees_with_the_single_metrics(small_grid):
    mdp, _ = small_grid
    rng = np.random.default_rng(8)
    true_reward, learned = rng.normal(size=(2, 20))
    scores = score_reward(mdp, true_reward, learned.reshape(GRID))
    assert isinstance(scores, RewardScores)
    for model, evd, miss in (("standard", scores.evd, scores.misprediction), ("soft", scores.evd_soft, scores.misprediction_soft)):
        assert float(evd) == pytest.approx(float(expected_value_difference(mdp, true_reward, learned, model=model)), abs=1e-6)
        assert float(miss) == pytest.approx(float(misprediction_rate(mdp, true_reward, learned, model=model)), abs=1e-6)
    assert scores.as_dict()["correlation"] == pytest.approx(float(reward_correlation(true_reward, learned)), abs=1e-6)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda mdp: expected_value_difference(mdp, np.zeros(20), np.zeros(19)), r"learned_reward must have shape \(20,\) or \(4, 5\)"),
        (lambda mdp: expected_value_difference(mdp, np.zeros((5, 4)), np.zeros(20)), "true_reward must have shape"),
        (lambda mdp: expected_value_difference(mdp, np.zeros(20), np.zeros(20), model="linear"), "unknown test model 'linear'"),
        (lambda mdp: expected_value_difference(mdp, np.zeros(20), np.full(20, np.nan)), "rewards must be finite"),
    ],
)
def test_metrics_reject_bad_input(small_grid, call, message):
    with pytest.raises(ValueError, match=message):
        call(small_grid[0])


# --- transfer (SPEC §2.6) -------------------------------------------------------------------------


def test_protocol_seeds():
    assert [run_seed(r) for r in range(1, 9)] == list(range(8))
    assert transfer_seeds(1) == (1001, 1002, 1003, 1004)
    assert transfer_seeds(8, base_seed=10) == (8011, 8012, 8013, 8014)
    every = [s for r in range(1, 9) for s in transfer_seeds(r)]
    assert len(set(every)) == 32 and not set(every) & set(range(8))
    for bad in (lambda: run_seed(0), lambda: transfer_seeds(1, count=0), lambda: transfer_seeds(True)):
        with pytest.raises(ValueError):
            bad()


def true_reward_from_discrete(features, colours=2):
    """The SPEC §2.4 tree read off the thermometer: "d(outer 1) < 3" and "d(outer 2) < 2" columns."""
    near_first = features[..., (3 - 1) * 2 * colours + 0] > 0.5
    near_second = features[..., (2 - 1) * 2 * colours + 1] > 0.5
    return jnp.where(near_first, jnp.where(near_second, 5.0, -10.0), 0.0)


def test_transfer_scores_a_reward_model_on_new_worlds_from_features_alone():
    config = ObjectworldConfig(size=16)
    seen = []

    def oracle_model(features):
        assert features.shape == (16, 16, 15 * 4)  # the default (discrete) features, nothing else
        seen.append(features)
        return true_reward_from_discrete(features)

    scores = evaluate_transfer(oracle_model, config, run=2)
    assert len(scores) == 4 and len(seen) == 4
    for score in scores:
        assert float(score.evd) == 0.0 and float(score.evd_soft) == 0.0
        assert float(score.correlation) == pytest.approx(1.0, abs=1e-6)
    worlds = transfer_worlds(config, run=2)
    for world, features, seed in zip(worlds, seen, transfer_seeds(2)):
        assert eqx.tree_equal(world, make("objectworld", seed=seed, size=16))
        np.testing.assert_array_equal(features, world.features())
    constant = evaluate_transfer(lambda f: jnp.zeros(f.shape[:2]), config, run=2)
    assert all(float(s.evd) > 1.0 for s in constant)
    distance_model = evaluate_transfer(lambda f: -f[..., 0], config, run=2, feature_kind="continuous")
    assert all(np.isfinite(float(s.evd)) for s in distance_model)


def test_protocol_summary_uses_the_published_standard_errors():
    from deepirl.metrics import protocol_summary

    training = [1.0, 2.0, 3.0, 6.0]
    transfer = [1.0, 3.0, 3.0, 5.0]
    summary = protocol_summary(training, transfer)
    assert summary["training_mean"] == 3.0 and summary["transfer_mean"] == 3.0
    np.testing.assert_allclose(summary["training_se"], np.std(training, ddof=1) / 2.0)
    np.testing.assert_allclose(summary["transfer_se"], np.sqrt(2.0) / 2.0)  # population std over pairs
    with pytest.raises(ValueError, match="at least 2 runs"):
        protocol_summary([1.0], [1.0])
