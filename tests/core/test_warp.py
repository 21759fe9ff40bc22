"""InputWarp: learned soft steps per feature in front of a reward network."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

import deepirl
from deepirl.penalties import input_relevance_penalty, weight_decay_penalty, weight_layer_count
from deepirl.paper.protocol import sample_expert_demonstrations
from deepirl.rewards import LinearReward, MLPReward, StandardisedReward, trainable_filter
from deepirl.sampling import demonstration_key
from deepirl.saved import load_model, predict, save_model
from deepirl.problem import Problem
from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig, fit
from deepirl.warp import MIN_STEP_WIDTH, InputWarp

DEPTH, STEPS = 3, 4


def _warp(key: int = 0, dtype=None) -> InputWarp:
    inner = MLPReward(DEPTH * (STEPS + 1), (6, 5), key=jax.random.key(key), dtype=dtype)
    warp = InputWarp(DEPTH, STEPS, inner, dtype=dtype)
    # Move the centres and widths off their shared start, so a mix-up between features would show.
    centres = warp.centres + jax.random.normal(jax.random.key(key + 1), warp.centres.shape, warp.centres.dtype) * 0.3
    widths = warp.log_widths + jax.random.normal(jax.random.key(key + 2), warp.log_widths.shape, warp.centres.dtype) * 0.2
    return eqx.tree_at(lambda w: (w.centres, w.log_widths), warp, (centres, widths))


def test_warped_inputs_are_each_feature_then_its_steps():
    warp = _warp()
    z = jax.random.normal(jax.random.key(5), (7, 2, DEPTH))
    out = np.asarray(warp.warped(z))
    assert out.shape == (7, 2, DEPTH * (STEPS + 1))
    width = MIN_STEP_WIDTH + np.exp(np.asarray(warp.log_widths))
    for j in range(DEPTH):
        block = out[..., j * (STEPS + 1) : (j + 1) * (STEPS + 1)]
        np.testing.assert_allclose(block[..., 0], np.asarray(z[..., j]), rtol=1e-6)
        expected = 1 / (1 + np.exp(-(np.asarray(z[..., j])[..., None] - np.asarray(warp.centres[j])) / width[j]))
        np.testing.assert_allclose(block[..., 1:], expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(warp(z), warp.model(warp.warped(z)), rtol=1e-6)


def test_steps_start_at_normal_quantiles_and_the_inner_model_must_fit():
    warp = InputWarp(DEPTH, STEPS, LinearReward(DEPTH * (STEPS + 1), key=jax.random.key(0)))
    quantiles = norm.ppf((np.arange(STEPS) + 0.5) / STEPS)
    for j in range(DEPTH):
        np.testing.assert_allclose(warp.centres[j], quantiles, rtol=1e-5)
    with pytest.raises(ValueError, match="feeds 15 inputs, but the inner MLPReward expects 3"):
        InputWarp(DEPTH, STEPS, MLPReward(DEPTH, (4,), key=jax.random.key(0)))
    with pytest.raises(ValueError, match="steps >= 1"):
        InputWarp(DEPTH, 0, MLPReward(DEPTH, (4,), key=jax.random.key(0)))
    with pytest.raises(ValueError, match="feature depth D = 3"):
        warp.warped(jnp.zeros((4, 2)))


def test_the_steps_are_trained_but_not_decayed():
    warp = _warp()
    assert weight_layer_count(warp) == 3
    assert float(weight_decay_penalty(warp)) == float(weight_decay_penalty(warp.model))
    grads = jax.grad(weight_decay_penalty)(warp)
    assert not np.any(np.asarray(grads.centres)) and not np.any(np.asarray(grads.log_widths))
    params, _ = eqx.partition(warp, trainable_filter(warp))
    assert params.centres is not None and params.log_widths is not None
    # The input-relevance prior: one group per warped input (a feature or one of its steps).
    rows = np.asarray(warp.model.weights[0])
    expected = np.sum(np.sqrt(np.sum(rows**2, axis=1) + 1e-12) - 1e-6)
    np.testing.assert_allclose(input_relevance_penalty(warp), expected, rtol=1e-5)


def test_reward_gradient_in_the_steps_matches_finite_differences(x64):
    warp = _warp(dtype=jnp.float64)
    z = jax.random.normal(jax.random.key(9), (11, DEPTH), jnp.float64)
    weights = jax.random.normal(jax.random.key(10), (11,), jnp.float64)

    def objective(centres, log_widths):
        return jnp.sum(weights * eqx.tree_at(lambda w: (w.centres, w.log_widths), warp, (centres, log_widths))(z))

    grad_c, grad_w = jax.grad(objective, argnums=(0, 1))(warp.centres, warp.log_widths)
    h = 1e-6
    for index in [(0, 0), (1, 2), (2, 3)]:
        e = jnp.zeros_like(warp.centres).at[index].set(h)
        fd_c = (objective(warp.centres + e, warp.log_widths) - objective(warp.centres - e, warp.log_widths)) / (2 * h)
        fd_w = (objective(warp.centres, warp.log_widths + e) - objective(warp.centres, warp.log_widths - e)) / (2 * h)
        np.testing.assert_allclose(grad_c[index], fd_c, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(grad_w[index], fd_w, rtol=1e-6, atol=1e-9)


def test_model_config_builds_it_and_refuses_what_it_cannot_go_with():
    features = jax.random.uniform(jax.random.key(0), (5, 6, DEPTH)) * 4
    model = ModelConfig(hidden=(8, 8), feature_transform="log1p", input_warp=STEPS).build(features, key=jax.random.key(1))
    assert isinstance(model, StandardisedReward) and isinstance(model.model, InputWarp)
    assert model.model.steps == STEPS and model.model.model.in_features == DEPTH * (STEPS + 1)
    assert model(features).shape == (5, 6)
    linear = ModelConfig(kind="linear", input_warp=2).build(features, key=jax.random.key(1))
    assert linear.model.model.in_features == DEPTH * 3
    with pytest.raises(ValueError, match="input_warp applies to standardised features of kind 'mlp' or 'linear', not kind 'conv'"):
        ModelConfig(kind="conv", input_warp=2)
    with pytest.raises(ValueError, match="with standardise=False"):
        ModelConfig(standardise=False, input_warp=2)
    with pytest.raises(ValueError, match="input_warp must"):
        ModelConfig(input_warp=-1)


def test_a_warped_model_saves_and_loads(tmp_path):
    features = jax.random.uniform(jax.random.key(0), (5, 6, DEPTH)) * 4
    model = ModelConfig(hidden=(8,), input_warp=STEPS).build(features, key=jax.random.key(1))
    model = eqx.tree_at(lambda m: m.model.centres, model, model.model.centres + 0.25)
    save_model(model, tmp_path / "model")
    loaded = load_model(tmp_path / "model")
    assert isinstance(loaded.model, InputWarp)
    np.testing.assert_array_equal(predict(loaded, np.asarray(features)), np.asarray(model(features)))


def test_a_fit_moves_the_steps_and_raises_the_objective():
    world = deepirl.make("objectworld", seed=0, size=8, placement=0.1)
    demos = sample_expert_demonstrations(world, 16, key=demonstration_key(0))
    problem = Problem(world.mdp, world.features("continuous"), demos)
    result = fit(problem, ModelConfig(hidden=(8, 8), feature_transform="log1p", input_warp=2),
                 OptimiserConfig(learning_rate=0.3, weight_decay=3e-3, layer_decay=(1, 1, 0.1)),
                 TrainConfig(iterations=60), progress=False)
    start = ModelConfig(hidden=(8, 8), feature_transform="log1p", input_warp=2).build(problem.features, key=jax.random.key(0))
    assert float(jnp.max(jnp.abs(result.model.model.centres - start.model.centres))) > 1e-3
    assert result.history["objective"][-1] > result.history["objective"][0]
