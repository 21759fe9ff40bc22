"""Cost networks of the navigation model (deepirl.navigation.network)."""

from __future__ import annotations

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.errors import InputError
from deepirl.navigation.network import (
    KINDS,
    ConvCost,
    LinearCost,
    MLPCost,
    build_cost_network,
    cost_network_from_spec,
    trainable,
)
from deepirl.navigation.network_inputs import channel_statistics, pad_map
from deepirl.penalties import weight_decay_penalty
from deepirl.saved import MODEL_FILE, load_model, read_model_info, save_model
from deepirl.storage import WEIGHTS_FILE

C = 3
HIDDEN = (8, 8)  # two 3×3 layers for the conv network: receptive field 5


def _network(kind: str, seed: int = 0, *, mean=None, std=None, hidden=HIDDEN):
    mean = np.zeros(C) if mean is None else mean
    std = np.ones(C) if std is None else std
    return build_cost_network(kind, C, hidden=hidden, mean=mean, std=std, key=jax.random.key(seed))


def _map(shape, seed=0):
    return np.random.default_rng(seed).normal(size=shape).astype(np.float32)


def _perturbed(network, seed=5):
    """``network`` with every trainable array changed, so nothing equals a fresh initialisation."""
    params, static = eqx.partition(network, trainable(network))
    leaves, treedef = jax.tree.flatten(params)
    keys = jax.random.split(jax.random.key(seed), len(leaves))
    leaves = [leaf + 0.1 * jax.random.normal(k, leaf.shape, leaf.dtype) for k, leaf in zip(keys, leaves)]
    return eqx.combine(jax.tree.unflatten(treedef, leaves), static)


@pytest.mark.parametrize("kind", KINDS)
def test_shapes_and_non_negative_costs_on_two_map_sizes(kind):
    network = _network(kind)
    assert isinstance(network, {"conv": ConvCost, "mlp": MLPCost, "linear": LinearCost}[kind])
    for shape in [(5, 6), (9, 8)]:  # the padded-batch test's two shapes: programs compiled once
        cost = network(_map(shape + (C,)))
        assert cost.shape == shape
        assert bool(jnp.all(cost >= 0)) and bool(jnp.all(jnp.isfinite(cost)))
    # A batch computes each map as it would alone (the conv network's batches: the padding test).
    batch = _map((2, 9, 8, C))
    costs = network(batch) if kind != "conv" else jnp.stack([network(batch[0]), network(batch[1])])
    assert costs.shape == (2, 9, 8)
    np.testing.assert_allclose(costs[1], network(batch[1]), rtol=1e-5, atol=1e-6)


def test_cost_is_softplus_and_can_reach_zero():
    # A large negative pre-activation gives a cost of (almost) 0, never below: softplus, nothing added.
    network = _network("linear")
    network = eqx.tree_at(lambda m: m.biases, network, (jnp.array([-50.0]),))
    cost = network(np.zeros((2, 2, C), np.float32))
    assert bool(jnp.all(cost >= 0)) and float(cost.max()) < 1e-20


def test_padded_batch_gives_the_unpadded_costs_on_the_valid_region():
    network = _perturbed(_network("conv"))
    # the shapes of test_shapes_and_non_negative_costs_on_two_map_sizes (its programs are reused)
    small, other = _map((5, 6, C), 1), _map((9, 8, C), 2)
    padded, valid = pad_map(small, 9, 8)
    assert padded.shape == (9, 8, C) and valid.shape == (9, 8)
    assert int(valid.sum()) == 30 and bool(valid[:5, :6].all())
    np.testing.assert_array_equal(padded[8, 7], small[4, 5])  # bottom-right replicates the corner

    expected = network(small)
    batch = network(jnp.stack([padded, other]), jnp.stack([valid, jnp.ones((9, 8), bool)]))
    np.testing.assert_allclose(batch[0, :5, :6], expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(batch[1], network(other), rtol=1e-5, atol=1e-6)

    # The mask makes the padding's content irrelevant: garbage there changes nothing.
    garbage = padded.at[5:].set(100.0).at[:, 6:].set(-100.0)
    np.testing.assert_allclose(network(garbage, valid)[:5, :6], expected, rtol=1e-5, atol=1e-6)

    # Without the mask, edge replication of the input alone is not enough for two stacked 3×3
    # layers: the cells next to the padding differ (so the comparison above can fail) ...
    unmasked = network(padded)[:5, :6]
    assert float(jnp.abs(unmasked - expected)[-2:, :].max()) > 1e-3
    # ... but cells farther than the receptive radius from the padding agree.
    np.testing.assert_allclose(unmasked[:3, :4], expected[:3, :4], rtol=1e-5, atol=1e-6)
    # With a single 3×3 layer (receptive field 3) input replication at the bottom/right is exact.
    single = _perturbed(_network("conv", hidden=(8,)))
    np.testing.assert_allclose(single(padded)[:5, :6], single(small), rtol=1e-5, atol=1e-6)
    # Zero padding of the input is not, even with a single layer.
    zeros = jnp.pad(jnp.asarray(small), ((0, 4), (0, 2), (0, 0)))
    assert float(jnp.abs(single(zeros)[:5, :6] - single(small)).max()) > 1e-3


def test_a_batch_of_large_maps_gives_each_maps_own_costs():
    """Maps of 32x32 cells and more run one at a time on the CPU: the same costs as one-map calls,
    padded maps included."""
    from deepirl.navigation.network import ONE_MAP_AT_A_TIME_CELLS

    network = _perturbed(_network("conv"))
    small, whole = _map((20, 30, C), 3), _map((32, 32, C), 4)
    padded, valid = pad_map(small, 32, 32)
    assert 32 * 32 >= ONE_MAP_AT_A_TIME_CELLS
    features = jnp.stack([padded, whole])
    masks = jnp.stack([valid, jnp.ones((32, 32), bool)])
    costs = eqx.filter_jit(lambda f, v: network(f, v))
    batch = costs(features, masks)
    np.testing.assert_array_equal(batch[0, :20, :30], costs(padded, valid)[:20, :30])
    np.testing.assert_array_equal(batch[1], costs(whole, masks[1]))


def test_all_true_mask_equals_no_mask():
    network = _perturbed(_network("conv"))
    features = _map((6, 5, C), 3)
    np.testing.assert_allclose(network(features, np.ones((6, 5), bool)), network(features), rtol=1e-6, atol=1e-7)


def _zero_padded_conv_costs(network, features):
    """What ``network`` would compute with zero ('SAME') padding instead of edge replication."""
    h = (jnp.asarray(features)[None] - network.mean) / network.std
    for kernel, bias in zip(network.weights[:-1], network.biases[:-1]):
        h = jax.lax.conv_general_dilated(h, kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
        h = jax.nn.relu(h + bias)
    return jax.nn.softplus(h @ network.weights[-1] + network.biases[-1])[0, ..., 0]


def test_edge_padding_keeps_a_constant_map_constant():
    network = _perturbed(_network("conv"))
    constant = np.full((6, 7, C), 2.0, np.float32)  # standardised: 2, not the mean (0)
    cost = network(constant)
    assert float(jnp.ptp(cost)) < 1e-6
    # The reference really is the same network: equal in the interior, away from the border ...
    zero_padded = _zero_padded_conv_costs(network, constant)
    np.testing.assert_allclose(zero_padded[2:-2, 2:-2], cost[2:-2, 2:-2], rtol=1e-5, atol=1e-6)
    # ... but zero padding would invent a border: the constant map's costs would vary.
    assert float(jnp.ptp(zero_padded)) > 1e-3


def test_channel_statistics_over_valid_cells_only():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 5, C)), rng.normal(size=(3, 6, C))
    a[..., 2] = 7.0  # a constant channel: std 1, not 0
    b[..., 2] = 7.0
    padded_a, valid_a = pad_map(a, 6, 8)
    padded_a = np.asarray(padded_a).copy()
    padded_a[~np.asarray(valid_a)] = 1000.0  # must not count
    mean, std = channel_statistics([padded_a, b], [np.asarray(valid_a), None])
    cells = np.concatenate([a.reshape(-1, C), b.reshape(-1, C)])
    np.testing.assert_allclose(mean, cells.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(std[:2], cells.std(axis=0)[:2], rtol=1e-5)
    assert float(std[2]) == 1.0 and abs(float(mean[2]) - 7.0) < 1e-5
    # Unmasked, the padding would count (the masked statistics above are not these).
    unmasked_mean, _ = channel_statistics([padded_a, b])
    assert float(jnp.abs(unmasked_mean - mean).min()) > 1.0
    with pytest.raises(InputError, match="channels"):
        channel_statistics([a, a[..., :2]])
    with pytest.raises(InputError, match="no valid cell"):
        channel_statistics([a], [np.zeros((4, 5), bool)])
    # Accumulated map by map: maps of different sizes and offsets give the statistics of all their cells.
    many = [rng.normal(loc=10.0 * k, scale=1.0 + k, size=(2 + k, 3, C)) for k in range(6)]
    every = np.concatenate([m.reshape(-1, C) for m in many])
    mean, std = channel_statistics(many)
    np.testing.assert_allclose(mean, every.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(std, every.std(axis=0), rtol=1e-6)


def test_standardisation_is_applied_first():
    mean, std = np.array([1.0, -2.0, 3.0]), np.array([2.0, 0.5, 4.0])
    scaled = _network("mlp", mean=mean, std=std)
    plain = eqx.tree_at(lambda m: (m.mean, m.std), scaled, (jnp.zeros(C), jnp.ones(C)))
    features = _map((4, 4, C), 4)
    np.testing.assert_allclose(scaled(features), plain((features - mean) / std), rtol=1e-5, atol=1e-6)
    with pytest.raises(InputError, match="std must be positive"):
        _network("mlp", std=np.array([1.0, 0.0, 1.0]))


@pytest.mark.parametrize("kind", KINDS)
def test_save_load_round_trip(kind, tmp_path):
    """A cost network is a saved model like the reward models: model.json names its class."""
    network = _perturbed(_network(kind, mean=np.array([0.5, -1.0, 2.0]), std=np.array([1.5, 2.0, 0.5])))
    directory = save_model(network, tmp_path / "net", metadata={"trained_on": ["map a"], "steps": 3})
    assert sorted(p.name for p in directory.iterdir()) == [MODEL_FILE, WEIGHTS_FILE]  # no temporary left
    loaded = load_model(directory)
    assert type(loaded) is type(network) and loaded.spec() == network.spec()
    for saved_leaf, loaded_leaf in zip(jax.tree.leaves(network), jax.tree.leaves(loaded), strict=True):
        assert loaded_leaf.dtype == saved_leaf.dtype
        np.testing.assert_array_equal(np.asarray(loaded_leaf), np.asarray(saved_leaf))
    features = _map((5, 6, C), 6)
    np.testing.assert_array_equal(loaded(features), network(features))
    # A fresh network of the same structure computes something else: the weights were loaded.
    assert not np.allclose(cost_network_from_spec(network.spec())(features), network(features))
    info = read_model_info(directory)
    assert info["format"] == "deepirl-model" and info["model"] == network.spec()
    assert info["model"]["class"] == type(network).__name__ and info["dtype"] == "float32"
    assert info["metadata"] == {"trained_on": ["map a"], "steps": 3}


def test_corrupted_or_missing_files_name_the_file(tmp_path):
    directory = save_model(_network("conv"), tmp_path / "net")
    weights, spec = directory / WEIGHTS_FILE, directory / MODEL_FILE
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=WEIGHTS_FILE):
        load_model(directory)
    weights.unlink()
    with pytest.raises(InputError, match=WEIGHTS_FILE):
        load_model(directory)
    weights.write_bytes(data)
    load_model(directory)  # restored: loads again
    described = spec.read_text()
    spec.write_text(described.replace('"kind": "conv"', '"kind": "mlp"'))  # the class and the kind disagree
    with pytest.raises(InputError, match=f"{MODEL_FILE} has an invalid model description .*MLPCost, not a ConvCost"):
        load_model(directory)
    spec.write_text("{ not json")
    with pytest.raises(InputError, match=MODEL_FILE):
        load_model(directory)
    spec.unlink()
    with pytest.raises(InputError, match=MODEL_FILE):
        load_model(directory)
    with pytest.raises(InputError, match="JSON"):
        save_model(_network("linear"), tmp_path / "other", metadata={"bad": object()})


@pytest.mark.parametrize("kind", KINDS)
def test_spec_is_json_and_rebuilds_the_structure(kind):
    network = _network(kind, mean=np.array([0.25, 1.0, -3.0]), std=np.array([1.0, 2.0, 3.0]))
    spec = json.loads(json.dumps(network.spec()))
    assert spec["class"] == type(network).__name__ and spec["kind"] == kind and spec["channels"] == C
    assert spec["hidden"] == ([] if kind == "linear" else list(HIDDEN))
    np.testing.assert_allclose(spec["mean"], [0.25, 1.0, -3.0])
    rebuilt = type(network).from_spec(spec, jnp.float32)
    shapes = lambda m: [leaf.shape for leaf in jax.tree.leaves(m)]  # noqa: E731
    assert shapes(rebuilt) == shapes(network)
    np.testing.assert_array_equal(rebuilt.std, network.std)
    with pytest.raises(InputError, match="not a"):
        (LinearCost if kind != "linear" else MLPCost).from_spec(spec, jnp.float32)


@pytest.mark.parametrize("kind", KINDS)
def test_gradient_reaches_every_parameter_but_not_the_statistics(kind):
    network = _perturbed(_network(kind, mean=np.array([0.1, 0.2, 0.3]), std=np.array([1.0, 2.0, 1.0])))
    features = _map((5, 5, C), 7)
    params, static = eqx.partition(network, trainable(network))

    def total(p):
        return jnp.sum(eqx.combine(p, static)(features))

    grads = jax.grad(total)(params)
    for grad in jax.tree.leaves(grads):
        assert float(jnp.abs(grad).max()) > 0
    assert grads.mean is None and grads.std is None  # not trainable
    # Even differentiating w.r.t. everything, the statistics get no gradient (stop_gradient).
    full = eqx.filter_grad(lambda m: jnp.sum(m(features)))(network)
    assert float(jnp.abs(full.mean).max()) == 0 and float(jnp.abs(full.std).max()) == 0
    assert float(jnp.abs(full.weights[0]).max()) > 0


def test_weight_decay_counts_weights_only():
    network = _perturbed(_network("conv", mean=np.array([5.0, 5.0, 5.0])))
    expected = 0.5 * sum(float(jnp.sum(w**2)) for w in network.weights)
    assert abs(float(weight_decay_penalty(network)) - expected) < 1e-4 * expected
    # Biases and statistics do not count.
    moved = eqx.tree_at(lambda m: (m.biases, m.mean), network, (tuple(b + 3.0 for b in network.biases), jnp.ones(C)))
    assert float(weight_decay_penalty(moved)) == float(weight_decay_penalty(network))
    doubled = eqx.tree_at(lambda m: m.weights, network, tuple(2 * w for w in network.weights))
    assert abs(float(weight_decay_penalty(doubled)) - 4 * expected) < 1e-4 * expected


def test_input_checks():
    network = _network("conv")
    with pytest.raises(InputError, match=r"expects 3 feature channels, got features with 4 channels"):
        network(_map((4, 4, 4)))
    with pytest.raises(InputError, match="not finite"):
        network(np.full((4, 4, C), np.nan, np.float32))
    with pytest.raises(InputError, match=r"\[H, W, 3\]"):
        network(_map((4, C)))
    with pytest.raises(InputError, match="valid"):
        network(_map((4, 4, C)), np.ones((4, 5), bool))
    not_top_left = np.zeros((4, 4), bool)
    not_top_left[1:, 1:] = True
    with pytest.raises(InputError, match="top-left"):
        network(_map((4, 4, C)), not_top_left)
    with pytest.raises(InputError, match="smaller"):
        pad_map(_map((4, 4, C)), 3, 5)
    with pytest.raises(InputError, match="unknown cost network kind"):
        build_cost_network("cnn", C, mean=np.zeros(C), std=np.ones(C), key=jax.random.key(0))
    with pytest.raises(InputError, match="one value per channel"):
        build_cost_network("mlp", C, mean=np.zeros(2), std=np.ones(C), key=jax.random.key(0))


def test_jit_and_dtype():
    network = _perturbed(_network("conv"))
    features, valid = pad_map(_map((5, 4, C), 8), 6, 6)
    jitted = eqx.filter_jit(lambda m, f, v: m(f, v))
    np.testing.assert_allclose(jitted(network, features, valid), network(features, valid), rtol=1e-5, atol=1e-6)
    assert network.weights[0].dtype == jnp.float32 and network.mean.dtype == jnp.float32


def test_dtype_follows_float_dtype_under_x64(x64):
    network = _network("linear")
    assert network.weights[0].dtype == jnp.float64 and network.mean.dtype == jnp.float64
    assert network(_map((3, 3, C))).dtype == jnp.float64
    assert cost_network_from_spec(network.spec(), jnp.float32).weights[0].dtype == jnp.float32
