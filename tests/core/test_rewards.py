"""Reward models: shapes, identities, receptive field, determinism, gradients, scaler and penalty."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import deepirl

from deepirl.rewards import (
    ConvReward,
    FeatureScaler,
    LinearReward,
    MLPReward,
    StandardisedReward,
    trainable_filter,
)
from deepirl.penalties import input_relevance_penalty, weight_decay_penalty, weight_layer_count

DEPTH = 3
HEIGHT, WIDTH = 7, 9  # not square, so a swapped H/W would show


def _normal(seed: int, shape, dtype=None) -> jax.Array:
    """Standard normal test inputs drawn by NumPy: no compiled JAX sampler per shape (each costs half a
    second of compiling); the default float dtype unless ``dtype``."""
    return jnp.asarray(np.random.default_rng(seed).standard_normal(shape), dtype)


def _features(seed: int, shape=(HEIGHT, WIDTH, DEPTH)) -> jax.Array:
    return _normal(seed, shape)


def _per_state_models(seed: int = 0):
    k1, k2, k3 = jax.random.split(jax.random.key(seed), 3)
    return {
        "linear": LinearReward(DEPTH, key=k1),
        "mlp": MLPReward(DEPTH, hidden=(8, 6), key=k2),
        "standardised mlp": StandardisedReward(FeatureScaler.fit(_features(5)), MLPReward(DEPTH, hidden=(5,), key=k3)),
    }


def _all_models(seed: int = 0):
    conv = ConvReward(DEPTH, hidden=(4, 5, 4, 3), key=jax.random.key(seed + 1000))
    return {**_per_state_models(seed), "conv": conv}


# --- shapes and identities -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["linear", "mlp", "standardised mlp"])
def test_per_state_models_agree_on_map_and_state_layouts(name):
    model = _per_state_models()[name]
    feature_map = _features(1)
    reward_map = model(feature_map)
    rewards = model(feature_map.reshape(HEIGHT * WIDTH, DEPTH))
    assert reward_map.shape == (HEIGHT, WIDTH)
    assert rewards.shape == (HEIGHT * WIDTH,)
    np.testing.assert_allclose(reward_map.reshape(-1), rewards, rtol=1e-6, atol=1e-6)


def test_linear_reward_is_exactly_features_times_weights():
    model = LinearReward(DEPTH, key=jax.random.key(3))
    features = _features(2, (HEIGHT * WIDTH, DEPTH))
    np.testing.assert_array_equal(model(features), features @ model.weights)
    assert model.weights.shape == (DEPTH,)
    assert len(jax.tree.leaves(model)) == 1  # no bias


def test_mlp_matches_a_numpy_forward_pass():
    model = MLPReward(DEPTH, hidden=(8, 6), key=jax.random.key(4))
    # Non-zero biases, so a dropped or misplaced bias would show.
    model = eqx.tree_at(lambda m: m.biases, model, tuple(0.1 * jnp.arange(b.size, dtype=b.dtype) for b in model.biases))
    features = np.asarray(_features(2, (HEIGHT * WIDTH, DEPTH)), np.float64)
    w = [np.asarray(x, np.float64) for x in model.weights]
    b = [np.asarray(x, np.float64) for x in model.biases]
    h1 = np.maximum(features @ w[0] + b[0], 0)
    h2 = np.maximum(h1 @ w[1] + b[1], 0)
    expected = (h2 @ w[2] + b[2])[:, 0]
    np.testing.assert_allclose(model(features), expected, rtol=1e-5, atol=1e-5)


def test_default_architectures_follow_the_paper():
    mlp = MLPReward(4, key=jax.random.key(0))
    assert [w.shape for w in mlp.weights] == [(4, 64), (64, 64), (64, 1)]  # two hidden layers
    conv = ConvReward(4, key=jax.random.key(0))
    kernels = [w.shape[:2] if w.ndim == 4 else (1, 1) for w in conv.weights]
    assert kernels == [(3, 3), (3, 3), (1, 1), (1, 1), (1, 1)]  # five layers, 3×3 in the first two
    assert conv.receptive_field == 5


def test_conv_reward_keeps_the_map_size():
    model = _all_models()["conv"]
    assert model(_features(1)).shape == (HEIGHT, WIDTH)
    assert model(_features(1, (1, 2, DEPTH))).shape == (1, 2)


def test_conv_receptive_field_is_the_5x5_square(x64):
    model = ConvReward(DEPTH, hidden=(8, 8, 8, 8), key=jax.random.key(11))
    features = _features(3).astype(jnp.float64)
    cells = [(3, 4), (0, 0), (6, 7)]  # interior, corner, next to the border
    perturbed = jnp.stack([features.at[cell].add(jnp.array([2.0, -1.5, 1.0])) for cell in cells])
    # float64 rounding differences (~1e-16) stay far below the effect of the perturbation (~1e-1).
    changed = np.abs(np.asarray(jax.vmap(model)(perturbed) - model(features))) > 1e-10
    rows, cols = np.indices((HEIGHT, WIDTH))
    for cell, changed_by_cell in zip(cells, changed):
        within = np.maximum(np.abs(rows - cell[0]), np.abs(cols - cell[1])) <= 2  # two 3×3 layers
        np.testing.assert_array_equal(changed_by_cell, within, err_msg=f"perturbing cell {cell}")


@pytest.mark.parametrize("size, shape", [(1, (5, 7, 3)), (3, (6, 4, 3)), (3, (1, 2, 3)), (5, (7, 6, 2))])
def test_shifted_matmul_convolution_equals_lax_conv(x64, size, shape):
    """The CPU convolution (k² shifted matmuls) is XLA's same-padded convolution, values and gradients."""
    from deepirl.rewards.layers import _conv_same_by_shifts

    h = _normal(size, shape, jnp.float64)
    kernel = _normal(size + 1, (size, size, shape[-1], 4), jnp.float64)
    weights = _normal(size + 2, shape[:2] + (4,), jnp.float64)

    def lax_conv(h, kernel):
        return jax.lax.conv_general_dilated(h[None], kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))[0]

    # Compiled whole, as the trainer runs it (op by op, each of the k² shifts is a program of its own).
    np.testing.assert_allclose(np.asarray(jax.jit(_conv_same_by_shifts)(h, kernel)), np.asarray(jax.jit(lax_conv)(h, kernel)),
                               atol=1e-12)
    loss = lambda conv: lambda h, k: jnp.sum(jnp.tanh(conv(h, k)) * weights)  # noqa: E731
    ours = jax.jit(jax.grad(loss(_conv_same_by_shifts), argnums=(0, 1)))(h, kernel)
    theirs = jax.jit(jax.grad(loss(lax_conv), argnums=(0, 1)))(h, kernel)
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_dtype_follows_the_default_float():
    for model in _all_models().values():
        assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(model))
        assert model(_features(1)).dtype == jnp.float32
    with jax.enable_x64(True):
        model = MLPReward(DEPTH, hidden=(4,), key=jax.random.key(0))
        assert model.weights[0].dtype == jnp.float64
        assert model(np.ones((2, DEPTH))).dtype == jnp.float64


def _first_weight(model) -> jax.Array:
    return model.weight_arrays()[0]


# --- keys, transformations -----------------------------------------------------------------------


def test_same_key_same_weights_other_key_other_weights():
    for name, model in _all_models(21).items():
        again = _all_models(21)[name]
        other = _all_models(22)[name]
        for a, b in zip(jax.tree.leaves(model), jax.tree.leaves(again)):
            np.testing.assert_array_equal(a, b)
        assert not np.array_equal(_first_weight(model), _first_weight(other))


def test_mlp_initialisation_has_he_and_lecun_scale():
    model = MLPReward(200, hidden=(300,), key=jax.random.key(0))
    hidden, output = model.weights
    np.testing.assert_allclose(hidden.std(), np.sqrt(2 / 200), rtol=0.05)
    np.testing.assert_allclose(output.std(), np.sqrt(1 / 300), rtol=0.15)
    assert all(not np.any(b) for b in model.biases)


@pytest.mark.parametrize("name", ["linear", "mlp", "standardised mlp", "conv"])
def test_jit_and_vmap_over_a_batch_of_maps(name):
    model = _all_models()[name]
    maps = _features(9, (4, HEIGHT, WIDTH, DEPTH))
    batched = eqx.filter_jit(lambda m, x: jax.vmap(m)(x))(model, maps)  # the model is an argument, traced once
    expected = jnp.stack([model(m) for m in maps])
    assert batched.shape == (4, HEIGHT, WIDTH)
    np.testing.assert_allclose(batched, expected, rtol=1e-5, atol=1e-5)


# --- gradients -----------------------------------------------------------------------------------


def test_mlp_parameter_gradient_matches_central_differences(x64):
    model = MLPReward(DEPTH, hidden=(4, 3), key=jax.random.key(5))
    model = eqx.tree_at(lambda m: m.biases, model, tuple(0.05 * jnp.ones_like(b) for b in model.biases))
    features = _features(6, (10, DEPTH)).astype(jnp.float64)
    params, static = eqx.partition(model, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(params)

    @jax.jit  # called 2·(number of parameters) times by the finite differences
    def objective(flat_params):
        rewards = eqx.combine(unravel(flat_params), static)(features)
        return jnp.sum(jnp.sin(rewards))  # not linear in the rewards, so the chain rule is exercised

    grad = jax.grad(objective)(flat)
    h = 1e-6
    numeric = np.array([(objective(flat + h * e) - objective(flat - h * e)) / (2 * h) for e in np.eye(flat.size)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("shape", [(2500, DEPTH), (50, 41, DEPTH), (3, 1000, DEPTH)])
def test_mlp_in_blocks_equals_the_whole_map_in_value_and_gradient(x64, monkeypatch, shape):
    """Large maps run through the MLP in checkpointed blocks of states; padding must not leak."""
    import deepirl.rewards.layers as rewards

    model = MLPReward(DEPTH, hidden=(6, 5), key=jax.random.key(7))
    model = eqx.tree_at(lambda m: m.biases, model, tuple(0.1 * jnp.ones_like(b) for b in model.biases))
    features = _features(8, shape).astype(jnp.float64)
    weights = _normal(9, shape[:-1], jnp.float64)

    def value_and_grad(block):
        monkeypatch.setattr(rewards, "CPU_STATE_BLOCK", block)
        # A new function each time, so it is traced (and reads the block size) afresh.
        return eqx.filter_jit(eqx.filter_value_and_grad(lambda m: jnp.sum(jnp.sin(m(features)) * weights)))(model)

    (whole, whole_grad), (blocked, blocked_grad) = value_and_grad(0), value_and_grad(512)
    np.testing.assert_allclose(blocked, whole, rtol=1e-12)
    for a, b in zip(jax.tree.leaves(blocked_grad), jax.tree.leaves(whole_grad)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    monkeypatch.setattr(rewards, "CPU_STATE_BLOCK", 512)
    assert model(features).shape == shape[:-1]
    np.testing.assert_allclose(model(features), eqx.filter_jit(lambda m, x: m(x))(model, features), rtol=1e-12)


def test_scaler_statistics_get_zero_gradient():
    model = _per_state_models()["standardised mlp"]
    params, static = eqx.partition(model, eqx.is_inexact_array)
    grads = jax.grad(lambda p: jnp.sum(eqx.combine(p, static)(_features(1)) ** 2))(params)
    np.testing.assert_array_equal(grads.scaler.mean, 0.0)
    np.testing.assert_array_equal(grads.scaler.std, 0.0)
    assert float(jnp.abs(grads.model.weights[0]).max()) > 0  # the network itself does learn


def test_trainable_filter_excludes_only_the_scaler():
    model = _per_state_models()["standardised mlp"]
    trainable, frozen = eqx.partition(model, trainable_filter(model))
    assert trainable.scaler.mean is None and trainable.scaler.std is None
    assert frozen.scaler.mean is model.scaler.mean
    assert all(w is not None for w in trainable.model.weights + trainable.model.biases)


# --- the scaler ----------------------------------------------------------------------------------


def test_scaler_fit_standardises_over_states():
    features = _features(8) * jnp.array([1.0, 5.0, 0.2]) + jnp.array([3.0, -2.0, 0.0])
    scaler = FeatureScaler.fit(features)
    np.testing.assert_allclose(scaler.mean, features.reshape(-1, DEPTH).mean(0), rtol=1e-6)
    standardised = scaler(features).reshape(-1, DEPTH)
    np.testing.assert_allclose(standardised.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(standardised.std(0), 1.0, rtol=1e-5)
    stacked = FeatureScaler.fit(jnp.stack([features, features]))  # a batch of maps: same statistics
    np.testing.assert_allclose(stacked.std, scaler.std, rtol=1e-6)
    model = MLPReward(DEPTH, hidden=(8, 6), key=jax.random.key(0))
    np.testing.assert_array_equal(StandardisedReward(scaler, model)(features), model(scaler(features)))


def test_log1p_scaler_standardises_the_transformed_features():
    distances = jnp.abs(_features(8)) * 10.0
    scaler = FeatureScaler.fit(distances, transform="log1p")
    assert scaler.transform == "log1p"
    logs = np.log1p(np.asarray(distances)).reshape(-1, DEPTH)
    np.testing.assert_allclose(scaler.mean, logs.mean(0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(scaler(distances)).reshape(-1, DEPTH), (logs - logs.mean(0)) / logs.std(0), rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match=r"needs features > -1, got -1.5 at index \(0, 2, 1\)"):
        FeatureScaler.fit(distances.at[0, 2, 1].set(-1.5), transform="log1p")
    with pytest.raises(ValueError, match="unknown feature transform 'exp'"):
        FeatureScaler(jnp.zeros(DEPTH), jnp.ones(DEPTH), "exp")


def test_scaler_only_centres_a_constant_feature():
    features = _features(8).at[..., 1].set(0.7)
    scaler = FeatureScaler.fit(features)
    assert float(scaler.std[1]) == 1.0
    standardised = scaler(features)
    assert np.all(np.isfinite(standardised))
    np.testing.assert_allclose(standardised[..., 1], 0.0, atol=1e-6)


# --- weight decay --------------------------------------------------------------------------------


def test_weight_decay_counts_weights_only():
    model = MLPReward(DEPTH, hidden=(8, 6), key=jax.random.key(2))
    expected = 0.5 * sum(float(jnp.sum(w**2)) for w in model.weights)
    np.testing.assert_allclose(weight_decay_penalty(model), expected, rtol=1e-6)
    with_biases = eqx.tree_at(lambda m: m.biases, model, tuple(jnp.full_like(b, 3.0) for b in model.biases))
    assert float(weight_decay_penalty(with_biases)) == float(weight_decay_penalty(model))
    scaled = StandardisedReward(FeatureScaler(jnp.full(DEPTH, 10.0), jnp.full(DEPTH, 10.0)), model)
    assert float(weight_decay_penalty(scaled)) == float(weight_decay_penalty(model))
    linear = LinearReward(DEPTH, key=jax.random.key(2))
    np.testing.assert_allclose(weight_decay_penalty(linear), 0.5 * float(jnp.sum(linear.weights**2)), rtol=1e-6)
    conv = _all_models()["conv"]
    np.testing.assert_allclose(weight_decay_penalty(conv), 0.5 * sum(float(jnp.sum(w**2)) for w in conv.weights), rtol=1e-6)


def test_layer_scales_weight_each_layer_of_the_decay():
    model = MLPReward(DEPTH, hidden=(8, 6), key=jax.random.key(2))
    scales = jnp.array([0.0, 2.0, 0.5])
    expected = 0.5 * sum(float(s) * float(jnp.sum(w**2)) for s, w in zip(scales, model.weights))
    np.testing.assert_allclose(weight_decay_penalty(model, scales), expected, rtol=1e-6)
    np.testing.assert_allclose(weight_decay_penalty(model, jnp.ones(3)), weight_decay_penalty(model), rtol=1e-7)
    grads = jax.grad(lambda m: weight_decay_penalty(m, scales))(model)
    for s, g, w in zip(scales, grads.weights, model.weights):
        np.testing.assert_allclose(g, s * w, rtol=1e-6)
    assert weight_layer_count(model) == 3 and weight_layer_count(_all_models()["conv"]) == len(_all_models()["conv"].weights)
    with pytest.raises(ValueError, match="layer_scales has shape \\(2,\\), but MLPReward has 3 weight arrays"):
        weight_decay_penalty(model, jnp.ones(2))


def test_weight_decay_gradient_is_the_weights():
    model = _all_models()["conv"]
    grads = jax.grad(weight_decay_penalty)(model)
    for g, w in zip(grads.weights, model.weights):
        np.testing.assert_allclose(g, w, rtol=1e-6)
    assert all(not np.any(g) for g in grads.biases)


@pytest.mark.parametrize("name", ["linear", "mlp", "standardised mlp", "conv"])
def test_input_relevance_penalty_is_the_sum_of_the_first_layers_input_row_norms(name):
    model = _all_models()[name]
    first = np.asarray(model.weight_arrays()[0], np.float64)
    axis = 0 if first.ndim == 1 else first.ndim - 2
    rows = np.moveaxis(first, axis, 0).reshape(DEPTH, -1)
    expected = np.sum(np.sqrt(np.sum(rows**2, axis=1)))
    np.testing.assert_allclose(float(input_relevance_penalty(model)), expected, rtol=1e-5)
    # Deeper layers and biases do not count.
    grads = jax.grad(input_relevance_penalty)(model)
    assert np.any(grads.weight_arrays()[0])
    assert all(not np.any(g) for g in grads.weight_arrays()[1:])


def test_input_relevance_penalty_gradient_matches_finite_differences(x64):
    model = MLPReward(DEPTH, hidden=(5,), key=jax.random.key(4), dtype=jnp.float64)
    # One input row exactly zero: the smoothed norm is differentiable there, with gradient zero.
    model = eqx.tree_at(lambda m: m.weights[0], model, model.weights[0].at[1].set(0.0))
    grad = np.asarray(jax.grad(input_relevance_penalty)(model).weights[0])
    w0 = np.asarray(model.weights[0])
    numeric = np.zeros_like(w0)
    h = 1e-6
    for idx in np.ndindex(w0.shape):
        if idx[0] == 1:
            continue  # at the kink's smoothed bottom the central difference is 0 as well, but of order h/ε
        plus = eqx.tree_at(lambda m: m.weights[0], model, jnp.asarray(w0).at[idx].add(h))
        minus = eqx.tree_at(lambda m: m.weights[0], model, jnp.asarray(w0).at[idx].add(-h))
        numeric[idx] = (float(input_relevance_penalty(plus)) - float(input_relevance_penalty(minus))) / (2 * h)
    np.testing.assert_allclose(grad[[0, 2]], numeric[[0, 2]], rtol=1e-6, atol=1e-8)
    np.testing.assert_array_equal(grad[1], 0.0)
    # Each row's gradient is its unit direction: a constant pull, unlike weight decay's w.
    np.testing.assert_allclose(np.linalg.norm(grad[[0, 2]], axis=1), 1.0, rtol=1e-6)


# --- errors --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["linear", "mlp", "standardised mlp", "conv"])
def test_wrong_depth_names_expected_and_got(name):
    model = _all_models()[name]
    with pytest.raises(ValueError, match=rf"D = {DEPTH}.*got.*{DEPTH + 1}"):
        model(jnp.ones((HEIGHT, WIDTH, DEPTH + 1)))


@pytest.mark.parametrize("name", ["linear", "mlp"])
@pytest.mark.parametrize("shape", [(DEPTH,), (2, HEIGHT, WIDTH, DEPTH)])
def test_per_state_models_refuse_other_ranks(name, shape):
    with pytest.raises(ValueError, match=r"\[S, D\] or \[H, W, D\]"):
        _per_state_models()[name](jnp.ones(shape))


def test_conv_reward_refuses_per_state_features():
    with pytest.raises(ValueError, match=r"ConvReward expects features \[H, W, D\].*got shape \(63, 3\)"):
        _all_models()["conv"](jnp.ones((HEIGHT * WIDTH, DEPTH)))


def test_bad_configurations_are_refused():
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="hidden must be positive"):
        MLPReward(DEPTH, hidden=(8, 0), key=key)
    with pytest.raises(ValueError, match="hidden must be positive"):
        MLPReward(DEPTH, hidden=(8, 2.5), key=key)
    with pytest.raises(ValueError, match="in_features must be positive"):
        LinearReward(0, key=key)
    with pytest.raises(ValueError, match="kernel_size must be a positive odd"):
        ConvReward(DEPTH, kernel_size=2, key=key)
    with pytest.raises(ValueError, match=r"spatial_layers must be an integer in \[0, 5\]"):
        ConvReward(DEPTH, spatial_layers=6, key=key)
    with pytest.raises(ValueError, match="std must be positive"):
        FeatureScaler(jnp.zeros(DEPTH), jnp.zeros(DEPTH))
    with pytest.raises(ValueError, match=r"scaler has depth D = 2 but the model expects D = 3"):
        StandardisedReward(FeatureScaler(jnp.zeros(2), jnp.ones(2)), MLPReward(DEPTH, key=key))


@pytest.mark.parametrize("spatial_layers", [1, 2])
def test_outside_border_reads_the_map_as_if_surrounded_by_empty_cells(x64, spatial_layers):
    features = _features(3) + 2.0  # far from zero, so "empty" and "mean" cells differ
    scaler = FeatureScaler.fit(features)
    kwargs = dict(spatial_layers=spatial_layers, key=jax.random.key(1), dtype=jnp.float64)
    outside = StandardisedReward(scaler, ConvReward(DEPTH, (4, 5), border="outside", **kwargs))
    zeros = StandardisedReward(scaler, ConvReward(DEPTH, (4, 5), **kwargs))
    # The same network on the map embedded in a larger world of empty cells (raw value 0), away from its edge.
    margin = 4
    embedded = jnp.pad(features, ((margin, margin), (margin, margin), (0, 0)))
    reference = zeros(embedded)[margin:-margin, margin:-margin]
    np.testing.assert_allclose(outside(features), reference, atol=1e-12)
    # Zero padding after standardising reads the border as the mean cell instead: it differs there.
    assert float(jnp.max(jnp.abs(zeros(features) - reference))) > 1e-3
    pad = spatial_layers  # 3×3 kernels: one cell per spatial layer
    np.testing.assert_allclose(zeros(features)[pad:-pad, pad:-pad], reference[pad:-pad, pad:-pad], atol=1e-12)


def test_conv_border_survives_its_spec_and_is_checked():
    from deepirl.saved import model_from_spec

    model = ConvReward(DEPTH, (4,), spatial_layers=1, border="outside", key=jax.random.key(0))
    assert model.spec()["border"] == "outside"
    assert model_from_spec(model.spec(), jnp.float32).border == "outside"
    assert "border" not in ConvReward(DEPTH, (4,), key=jax.random.key(0)).spec()  # older specs read as zeros
    with pytest.raises(ValueError, match="border must be one of zeros, outside"):
        ConvReward(DEPTH, (4,), border="reflect", key=jax.random.key(0))
    with pytest.raises(ValueError, match="apply to kind .conv. only"):
        deepirl.ModelConfig(kind="mlp", border="outside")
    config = deepirl.ModelConfig(kind="conv", hidden=(8, 8), spatial_layers=1, border="outside")
    built = config.build(_features(0), key=jax.random.key(0))
    assert built.model.border == "outside" and built.model.receptive_field == 3


@pytest.mark.parametrize("border", ["zeros", "outside"])
def test_a_symmetric_conv_reward_turns_with_its_map(x64, border):
    features = _features(6) + 1.0
    network = ConvReward(DEPTH, (4, 5), border=border, symmetric=True, key=jax.random.key(2), dtype=jnp.float64)
    model = StandardisedReward(FeatureScaler.fit(features), network)
    reward = model(features)
    assert reward.shape == (HEIGHT, WIDTH)
    for turns in range(4):
        for mirror in (False, True):
            turned = jnp.rot90(features, turns, axes=(0, 1))
            turned = turned[:, ::-1] if mirror else turned
            expected = jnp.rot90(reward, turns)
            expected = expected[:, ::-1] if mirror else expected
            np.testing.assert_allclose(model(turned), expected, atol=1e-12)
    # The same weights untied are not invariant; tied, they are the plain network on symmetrised kernels.
    plain = StandardisedReward(model.scaler, ConvReward(DEPTH, (4, 5), border=border, key=jax.random.key(2), dtype=jnp.float64))
    assert float(jnp.max(jnp.abs(plain(jnp.rot90(features, 1, axes=(0, 1))) - jnp.rot90(plain(features))))) > 1e-3
    from deepirl.rewards import symmetric_kernel

    tied = eqx.tree_at(lambda m: m.model.weights, plain, network.layer_weights())
    np.testing.assert_allclose(reward, tied(features), atol=1e-12)
    kernel = symmetric_kernel(network.weights[0])
    np.testing.assert_allclose(kernel[0, 0], kernel[2, 2], atol=1e-12)  # corners alike
    np.testing.assert_allclose(kernel[0, 1], kernel[1, 2], atol=1e-12)  # sides alike
    from deepirl.saved import model_from_spec

    assert model_from_spec(network.spec(), jnp.float64).symmetric and "symmetric" not in plain.model.spec()
