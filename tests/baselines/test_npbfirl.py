"""NPB-FIRL baseline (SPEC §8): priors against enumeration, the sampler against its prior, recovery, transfer, saving."""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl
from deepirl.baselines.npbfirl import (
    Chain,
    NPBFIRLConfig,
    composite_features,
    fit_npbfirl,
    ibp_log_prior,
    initial_sample,
    selector_log_prior,
)
from deepirl.cli import main
from deepirl.methods import fit_method
from deepirl.paper.recommended import study_configs
from deepirl.metrics import expected_value_difference, reward_correlation
from deepirl.saved import load_model, predict, save_model
from deepirl.sampling import expert_policy, sample_demonstrations
from deepirl.problem import Problem

SIZE = 8


def _conjunction_world(seed: int):
    """An 8×8 grid with 4 random binary features whose reward is 5 on ``f0 ∧ ¬f2``, 0 elsewhere."""
    features = (np.random.default_rng(seed).random((SIZE * SIZE, 4)) < 0.5).astype(np.float32)
    return features, 5.0 * features[:, 0] * (1.0 - features[:, 2])


@pytest.fixture(scope="module")
def conjunction_fit():
    mdp = deepirl.grid_mdp(SIZE, SIZE)
    features, reward = _conjunction_world(0)
    demos = sample_demonstrations(mdp, expert_policy(mdp, jnp.asarray(reward)), 64, 8, key=jax.random.key(0))
    config = NPBFIRLConfig(max_iterations=40, seed=0, progress=False)
    return mdp, features, reward, demos, config, fit_npbfirl(Problem(mdp, features, demos), config)


# --- priors ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("alpha", "beta"), [(1.0, 1.0), (1.7, 0.6)])
def test_ibp_log_prior_sums_to_the_poisson_law_of_k_over_equivalence_classes(alpha, beta):
    # A left-ordered equivalence class of Z [M, K] is a multiset of K non-zero columns. Under the IBP
    # the classes sum to 1 and K ~ Poisson(α Σ_n β / (β + n − 1)): enumerating every multiset of the
    # 2^M − 1 column patterns checks the formula and its K_h! normalisation for each K exactly.
    rows = 3
    patterns = [np.array(bits, bool) for bits in itertools.product([0, 1], repeat=rows) if any(bits)]
    rate = alpha * sum(beta / (beta + n - 1) for n in range(1, rows + 1))
    for k in range(7):
        total = sum(
            math.exp(ibp_log_prior(np.stack(columns, axis=1) if k else np.zeros((rows, 0), bool), alpha, beta))
            for columns in itertools.combinations_with_replacement(patterns, k)
        )
        assert total == pytest.approx(math.exp(-rate) * rate**k / math.factorial(k), rel=1e-12)


def test_ibp_log_prior_ignores_column_order_and_rejects_empty_columns():
    z = np.array([[1, 0, 1], [1, 1, 1], [0, 0, 1], [1, 0, 1]], bool)
    assert ibp_log_prior(z, 1.3, 0.8) == pytest.approx(ibp_log_prior(z[:, [2, 0, 1]], 1.3, 0.8), abs=1e-12)
    # two identical columns: the class holds half as many orderings as with distinct columns
    twin = np.array([[1, 1], [0, 0], [1, 1]], bool)
    apart = np.array([[1, 1], [0, 1], [1, 1]], bool)
    beta_log = lambda m, n: math.lgamma(m) + math.lgamma(n - m + 1.0) - math.lgamma(n + 1.0)  # noqa: E731
    rate = 1.0 + 1 / 2 + 1 / 3
    assert ibp_log_prior(twin, 1.0, 1.0) == pytest.approx(-math.log(2) - rate + 2 * beta_log(2, 3), abs=1e-12)
    assert ibp_log_prior(apart, 1.0, 1.0) == pytest.approx(-rate + beta_log(2, 3) + beta_log(3, 3), abs=1e-12)
    with pytest.raises(ValueError, match="column 1 of Z is empty"):
        ibp_log_prior(np.array([[1, 0], [1, 0]], bool), 1.0, 1.0)


def test_selector_log_prior_is_the_beta_bernoulli_marginal():
    size, a, b = 6, 1.5, 4.0
    vectors = [np.array(bits, bool) for bits in itertools.product([0, 1], repeat=size)]
    assert sum(math.exp(selector_log_prior(t, a, b)) for t in vectors) == pytest.approx(1.0, abs=1e-12)
    # P(T = 0) = E[(1 − ρ)^M] = B(a, b + M) / B(a, b)
    expected = math.lgamma(b + size) + math.lgamma(a + b) - math.lgamma(a + b + size) - math.lgamma(b)
    assert selector_log_prior(np.zeros(size, bool), a, b) == pytest.approx(expected, abs=1e-12)


def _batch_mean(values, batches=20):
    """Mean and its batch-means standard error (the chain's draws are correlated)."""
    means = np.asarray(values, np.float64)[: len(values) // batches * batches].reshape(batches, -1).mean(axis=1)
    return float(means.mean()), float(means.std(ddof=1) / math.sqrt(batches))


def test_prior_only_sampling_matches_the_prior_moments():
    """With a flat likelihood every move targets the prior: T's, K's, Z's, w's and A's moments must match it."""
    size = 6
    config = NPBFIRLConfig(alpha=1.5, beta=0.7, a=2.0, b=3.0, sigma=1.3, proposal_std=1.0)
    rng = np.random.default_rng(3)
    atoms = (np.random.default_rng(4).random((5, size)) < 0.5).astype(float)
    chain = Chain(atoms, config, rng, lambda reward, warm: (0.0, None, True))
    chain.start(initial_sample(size, config, rng), None)
    draws = {"T": [], "K": [], "ones": [], "w2": [], "A": []}
    for _ in range(1600):
        chain.sweep()
        s = chain.sample
        draws["T"].append(s.selected.sum())
        draws["K"].append(s.num_composites)
        draws["ones"].append(s.z.sum())
        draws["w2"].append(np.sum(s.weights**2))
        draws["A"].append(np.sum(s.polarity))
    rate = config.alpha * sum(config.beta / (config.beta + n - 1) for n in range(1, size + 1))
    expected = {
        "T": size * config.a / (config.a + config.b),  # Beta-Bernoulli; the reference's flip would give 2.0
        "K": rate,  # K ~ Poisson(α Σ β / (β + n − 1))
        "ones": size * config.alpha,  # each row holds Poisson(α) ones
        "w2": rate * config.sigma**2,  # E[Σ w²] = E[K] σ²
        "A": rate * size / 2,  # E[Σ A] = E[K] M / 2
    }
    for name, values in draws.items():
        mean, error = _batch_mean(values)
        assert abs(mean - expected[name]) < 4 * error + 0.02 * expected[name], (name, mean, error, expected[name])


# --- features ----------------------------------------------------------------------------------------


def test_composite_features_are_conjunctions_of_literals_in_numpy_and_jax():
    atoms = np.array([[1, 0, 1], [1, 1, 1], [0, 0, 1], [0, 1, 1]], float)  # last column: the constant
    literals = np.array([[1, 0, 0], [1, 1, 0], [0, 0, 0]], bool)  # k0 = a0 ∧ ¬a1, k1 = a1, k2 empty
    polarity = np.array([[1, 0, 0], [0, 1, 0], [1, 1, 1]], bool)
    expected = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0], [0, 1, 0]], float)
    np.testing.assert_array_equal(composite_features(atoms, literals, polarity), expected)
    np.testing.assert_array_equal(
        composite_features(jnp.asarray(atoms), jnp.asarray(literals), jnp.asarray(polarity)), expected
    )


# --- the fit -----------------------------------------------------------------------------------------


def test_recovers_a_single_conjunction_reward(conjunction_fit):
    mdp, features, reward, _, config, result = conjunction_fit
    learned = result(features)
    assert learned.shape == (SIZE * SIZE,)
    assert float(reward_correlation(reward, learned)) > 0.95
    assert float(expected_value_difference(mdp, jnp.asarray(reward), learned)) < 0.1
    assert result.num_samples == config.max_iterations - config.burn_in
    assert bool(result.converged) and int(result.iterations) == 40 and int(result.evaluations) > 40
    assert result.log_posterior.shape == (41,) and np.isfinite(float(result.objective))
    assert float(result.objective) == pytest.approx(float(result.log_posterior[-1]))
    # the chain's log-likelihood climbs from its prior draw
    assert float(result.log_likelihood[-1]) > float(result.log_likelihood[0]) + 50


def test_transfer_rebuilds_the_composites_on_new_features(conjunction_fit):
    _, _, _, _, _, result = conjunction_fit
    features, reward = _conjunction_world(11)
    learned = result(features)
    assert float(reward_correlation(reward, learned)) > 0.95
    np.testing.assert_allclose(result(features.reshape(SIZE, SIZE, 4)), np.asarray(learned).reshape(SIZE, SIZE), rtol=1e-6)
    # a larger world works as well: the model is per state
    big = (np.random.default_rng(5).random((20 * 20, 4)) < 0.5).astype(np.float32)
    assert float(reward_correlation(5.0 * big[:, 0] * (1 - big[:, 2]), result(big))) > 0.95
    with pytest.raises(ValueError, match="expects feature depth D = 4, got depth 5"):
        result(np.zeros((10, 5)))
    half = np.zeros((10, 4))
    half[3, 2] = 0.5
    with pytest.raises(ValueError, match="feature 2 of state 3 is 0.5"):
        result(half)


def test_map_estimate_is_one_kept_sample(conjunction_fit):
    mdp, features, reward, demos, config, mean = conjunction_fit
    result = fit_npbfirl(Problem(mdp, features, demos), dataclasses.replace(config, estimate="map"))
    kept = np.asarray(mean.log_posterior)[config.burn_in + 1 :]
    assert result.num_samples == 1 and float(result.objective) == pytest.approx(float(kept.max()))
    assert float(reward_correlation(reward, result(features))) > 0.95


def test_same_seed_same_chain_and_another_seed_another(conjunction_fit):
    mdp, features, _, demos, config, result = conjunction_fit
    short = dataclasses.replace(config, max_iterations=6)
    first, again = (fit_npbfirl(Problem(mdp, features, demos), short) for _ in range(2))
    for a, b in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(a, b)
    other = fit_npbfirl(Problem(mdp, features, demos), dataclasses.replace(short, seed=1))
    assert not np.array_equal(other.log_posterior, first.log_posterior)
    # the first six sweeps of the long chain are this chain's
    np.testing.assert_array_equal(result.log_posterior[:7], first.log_posterior)


def test_warm_up_sweeps_under_the_empirical_policy_seed_the_chain(conjunction_fit):
    mdp, features, reward, demos, config, _ = conjunction_fit
    result = fit_npbfirl(Problem(mdp, features, demos), dataclasses.replace(config, max_iterations=4, max_pre_iters=3))
    cold = fit_npbfirl(Problem(mdp, features, demos), dataclasses.replace(config, max_iterations=4, max_pre_iters=0))
    assert bool(result.converged) and np.all(np.isfinite(result.log_posterior))
    # The warm-up moved the chain's starting point: without it the chain starts elsewhere.
    assert float(result.log_posterior[0]) != float(cold.log_posterior[0])


def test_fits_a_tabular_mdp_like_its_grid(conjunction_fit):
    mdp, features, reward, demos, config, _ = conjunction_fit
    short = dataclasses.replace(config, max_iterations=3)
    tabular = fit_npbfirl(Problem(mdp.to_tabular(), features, demos), short)
    grid = fit_npbfirl(Problem(mdp, features, demos), short)
    # the same chain: stencil and gather backups agree to rounding, far below any acceptance margin
    np.testing.assert_allclose(tabular.log_posterior, grid.log_posterior, rtol=1e-5)
    np.testing.assert_array_equal(tabular.num_composites, grid.num_composites)


def test_save_and_load_give_identical_predictions(conjunction_fit, tmp_path):
    _, features, _, _, _, result = conjunction_fit
    save_model(result, tmp_path / "model", metadata={"algo": "npbfirl"})
    loaded = load_model(tmp_path / "model")
    assert isinstance(loaded, deepirl.baselines.NPBFIRLResult) and loaded.estimate == "mean"
    np.testing.assert_array_equal(predict(loaded, features), predict(result, features))
    np.testing.assert_array_equal(loaded.log_posterior, result.log_posterior)


def test_bad_inputs_raise_value_errors_naming_the_problem(conjunction_fit):
    mdp, features, _, demos, config, _ = conjunction_fit
    with pytest.raises(ValueError, match=r"NPB-FIRL needs binary features \(0 or 1\): feature 1 of state 2 is 3"):
        fit_npbfirl(Problem(mdp, np.where(np.arange(features.size).reshape(features.shape) == 9, 3.0, features), demos), config)
    with pytest.raises(ValueError, match="features describe 10 states but the MDP has"):
        fit_npbfirl(Problem(mdp, features[:10], demos), config)
    with pytest.raises(ValueError, match="config must be of type NPBFIRLConfig"):
        fit_npbfirl(Problem(mdp, features, demos), deepirl.baselines.GPIRLConfig())
    for field, value, message in (("eta", 0.0, "eta must lie in"), ("estimate", "median", "estimate must be one of"),
                                  ("max_iterations", 0, "max_iterations must be at least 1"),
                                  ("b", -1.0, "b must lie in"), ("max_pre_iters", -1, "max_pre_iters must be at least 0")):
        with pytest.raises(ValueError, match=message):
            NPBFIRLConfig(**{field: value})


# --- the registry and the command line ----------------------------------------------------------------


def test_registry_and_command_line(tmp_path, capsys):
    with pytest.raises(ValueError, match="npbfirl needs binary features"):
        study_configs("npbfirl", "continuous", 8)
    configs = study_configs("npbfirl", "discrete", 8, seed=3)
    assert configs == {"npbfirl": NPBFIRLConfig(seed=3)}
    world = deepirl.make("binaryworld", seed=0, size=6)
    # 4 demonstrations of length 8, as the command line's --demos 4 below: one compiled sampler for both.
    demos = sample_demonstrations(world.mdp, expert_policy(world.mdp, world.true_reward), 4, 8, key=jax.random.key(1))
    configs = {"npbfirl": dataclasses.replace(configs["npbfirl"], max_iterations=3)}
    problem = deepirl.Problem(world.mdp, world.features("neighbourhood"), demos)
    model, summary = fit_method("npbfirl", problem, configs, progress=False)
    assert isinstance(model, deepirl.baselines.NPBFIRLResult) and summary.iterations == 3 and summary.converged
    assert not summary.stopped_early and summary.unconverged_iterations is None
    out = tmp_path / "run"
    common = ["train", "--env", "binaryworld", "--size", "6", "--seed", "0", "--algo", "npbfirl", "--demos", "4"]
    assert main(common + ["--features", "neighbourhood", "--iterations", "3", "--out", str(out)]) == 0
    np.save(tmp_path / "f.npy", np.asarray(world.features("neighbourhood")))
    assert main(["predict", "--model", str(out / "model"), "--features", str(tmp_path / "f.npy"),
                 "--out", str(tmp_path / "r.npy")]) == 0
    assert np.load(tmp_path / "r.npy").shape == (6, 6)
    capsys.readouterr()
    assert main(["train", "--env", "objectworld", "--size", "6", "--seed", "0", "--algo", "npbfirl", "--demos", "4",
                 "--features", "continuous", "--out", str(tmp_path / "bad")]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "npbfirl needs binary features" in error
