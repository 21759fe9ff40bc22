"""Saved cost networks: one format and one loader with the reward models (deepirl.saved), and the
directories of an older deepirl, whose cost networks had a format of their own (spec.json)."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
import pytest

import deepirl
from deepirl.errors import InputError
from deepirl.navigation.network import KINDS, build_cost_network
from deepirl.rewards import LinearReward
from deepirl.saved import load_model, predict, read_model_info, save_model

from .test_navigation_network import HIDDEN

#: ``spec.json`` + ``weights.eqx`` written by deepirl 78976eb (the last with the cost networks' own
#: format) with :func:`_fixture_network` and :data:`FIXTURE_METADATA`: ``save_cost_network(network,
#: DIR, metadata=FIXTURE_METADATA)``.
FIXTURE = Path(__file__).resolve().parent.parent / "fixtures" / "cost_network_v1"
FIXTURE_METADATA = {"kind": "navigation", "channels": ["a", "b"], "navigation": {}, "constant_cost": 1.5, "cell": None}


def _fixture_network():
    return build_cost_network("mlp", 2, hidden=(3,), mean=np.array([0.5, -1.0]), std=np.array([2.0, 0.5]), key=jax.random.key(3))


def _network(kind: str, seed: int = 0):
    """The cost-network tests' widths (three channels, HIDDEN), so their weight initialisations and
    their 5x6 forward passes are compiled once for both files."""
    return build_cost_network(kind, 3, hidden=HIDDEN, mean=np.array([0.5, -1.0, 2.0]), std=np.array([1.5, 2.0, 0.5]),
                              key=jax.random.key(seed))


def write_old_format(network, directory: Path, metadata: dict) -> Path:
    """``directory`` as the old ``save_cost_network`` wrote it, byte for byte: the weights, then
    ``spec.json`` (format deepirl-navigation-cost, version 1) with the network's description of then
    (no ``"class"``) under ``"network"``."""
    directory.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, network)
    weights = buffer.getvalue()
    description = {key: value for key, value in network.spec().items() if key != "class"}
    record = {"format": "deepirl-navigation-cost", "version": 1, "network": description, "dtype": str(network.dtype),
              "metadata": metadata, "weights_sha256": hashlib.sha256(weights).hexdigest()}
    (directory / "weights.eqx").write_bytes(weights)
    (directory / "spec.json").write_text(json.dumps(record, indent=2) + "\n")
    return directory


def _assert_identical(loaded, network):
    assert type(loaded) is type(network) and loaded.spec() == network.spec()
    for saved_leaf, loaded_leaf in zip(jax.tree.leaves(network), jax.tree.leaves(loaded), strict=True):
        assert loaded_leaf.dtype == saved_leaf.dtype
        np.testing.assert_array_equal(np.asarray(loaded_leaf), np.asarray(saved_leaf))


def test_the_old_format_written_here_is_the_old_codes_to_the_byte(tmp_path):
    written = write_old_format(_fixture_network(), tmp_path / "old", FIXTURE_METADATA)
    for name in ("spec.json", "weights.eqx"):
        assert (written / name).read_bytes() == (FIXTURE / name).read_bytes(), name
    _assert_identical(load_model(FIXTURE), _fixture_network())


@pytest.mark.parametrize("kind", KINDS)
def test_a_cost_network_of_the_old_format_loads_bit_identically(kind, tmp_path):
    network = _network(kind, seed=3)
    directory = write_old_format(network, tmp_path / "old", {"channels": ["a", "b", "c"], "steps": 3})
    loaded = deepirl.load_model(directory)
    _assert_identical(loaded, network)
    features = np.random.default_rng(0).normal(size=(5, 6, 3)).astype(np.float32)
    np.testing.assert_array_equal(loaded(features), network(features))
    info = read_model_info(directory)
    assert info["format"] == "deepirl-navigation-cost" and info["version"] == 1 and "network" not in info
    assert info["model"] == network.spec() and info["model"]["class"] == type(network).__name__
    assert info["dtype"] == "float32" and info["metadata"] == {"channels": ["a", "b", "c"], "steps": 3}
    assert sorted(p.name for p in directory.iterdir()) == ["spec.json", "weights.eqx"]  # reading changes nothing


def test_a_damaged_old_directory_is_refused_naming_the_file(tmp_path):
    directory = write_old_format(_network("conv"), tmp_path / "old", {})
    spec, weights = directory / "spec.json", directory / "weights.eqx"
    record = json.loads(spec.read_text())
    spec.write_text(json.dumps({**record, "network": {**record["network"], "kind": "round"}}))
    for read in (load_model, read_model_info):
        with pytest.raises(InputError, match=rf"{spec} has an invalid cost network description \(unknown cost network kind "
                                             r"'round'; kinds: conv, mlp, linear\)"):
            read(directory)
    spec.write_text(json.dumps({**record, "version": 2}))
    with pytest.raises(InputError, match=rf"{spec} has format version 2; this deepirl reads version 1"):
        load_model(directory)
    spec.write_text(json.dumps(record))
    weights.write_bytes(weights.read_bytes()[:-4])
    with pytest.raises(InputError, match=rf"{weights} does not match {spec}"):
        load_model(directory)
    spec.write_text("{ not json")
    with pytest.raises(InputError, match=rf"{spec} is not valid JSON"):
        load_model(directory)


def test_saving_over_an_old_directory_replaces_its_spec_json(tmp_path):
    directory = write_old_format(_network("linear"), tmp_path / "old", {})
    network = _network("mlp", seed=4)
    save_model(network, directory, metadata={"new": True})
    assert sorted(p.name for p in directory.iterdir()) == ["model.json", "weights.eqx"]
    _assert_identical(load_model(directory), network)
    # A spec.json that is no deepirl cost network's is not deepirl's to remove.
    (directory / "spec.json").write_text('{"mine": 1}\n')
    save_model(network, directory)
    assert (directory / "spec.json").read_text() == '{"mine": 1}\n'
    _assert_identical(load_model(directory), network)  # model.json is read, not the other file


def test_the_current_format_names_the_cost_networks_class(tmp_path):
    network = _network("conv", seed=5)
    deepirl.save_model(network, tmp_path / "m", metadata={"kind": "navigation"})
    record = json.loads((tmp_path / "m" / "model.json").read_text())
    assert record["format"] == "deepirl-model" and record["version"] == 1
    assert record["model"]["class"] == "ConvCost" and record["model"]["kind"] == "conv"
    _assert_identical(deepirl.load_model(tmp_path / "m"), network)


def test_predict_applies_reward_models_and_says_so_for_a_cost_network():
    with pytest.raises(InputError, match="map.npy: predict applies a reward model; a LinearCost is applied by calling it"):
        predict(_network("linear"), np.ones((4, 4, 3)), name="map.npy")
    assert predict(LinearReward(3, key=jax.random.key(0)), np.ones((4, 4, 3))).shape == (4, 4)


def test_import_deepirl_leaves_the_own_data_package_until_a_cost_network_is_loaded():
    """The cost networks are registered by name: ``import deepirl`` does not import deepirl.navigation,
    and the first load in a fresh interpreter imports it and gives the saved network."""
    code = (
        "import sys, deepirl\n"
        "before = 'deepirl.navigation' in sys.modules\n"
        f"network = deepirl.load_model({str(FIXTURE)!r})\n"
        "print(before, type(network).__module__, type(network).__name__)\n"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert completed.stdout.split() == ["False", "deepirl.navigation.network", "MLPCost"]
