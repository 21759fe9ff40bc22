"""Saved models: bit-identical round trips, prediction on any map size, and clear errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.baselines import LinearMaxEntResult
from deepirl.errors import DeepIRLWarning, InputError
from deepirl.rewards import ConvReward, FeatureScaler, LinearReward, MLPReward, StandardisedReward
from deepirl.saved import (
    FORMAT_VERSION,
    check_features,
    feature_depth,
    load_model,
    predict,
    read_model_info,
    register_model_classes,
    save_model,
)
from deepirl.storage import atomic_write

DEPTH = 3


def _features(shape, seed=0):
    """Standard normal features in the default float dtype, drawn by NumPy (no compiled sampler per shape)."""
    return np.asarray(jnp.asarray(np.random.default_rng(seed).standard_normal(shape)))


def _scaler():
    # Non-trivial statistics, so a scaler restored as zeros/ones would change the predictions.
    return FeatureScaler(jnp.array([0.5, -1.0, 2.0]), jnp.array([2.0, 0.25, 1.5]))


def _maxent_result(constant_feature: bool):
    weights = jnp.array([0.3, -1.2, 0.7, 4.0][: DEPTH + constant_feature])
    return LinearMaxEntResult(
        weights=weights,
        iterations=jnp.asarray(17, jnp.int32),
        objective=jnp.asarray(12.5),
        gradient_norm=jnp.asarray(1e-3),
        converged=jnp.asarray(True),
        constant_feature=constant_feature,
        num_features=DEPTH,
    )


KEY = jax.random.key(7)
MODELS = {
    "linear": lambda: LinearReward(DEPTH, key=KEY),
    "mlp": lambda: MLPReward(DEPTH, (4, 5), key=KEY),
    "conv": lambda: ConvReward(DEPTH, (4, 4, 2), key=KEY),
    "conv-5x5-one-spatial": lambda: ConvReward(DEPTH, (4,), spatial_layers=1, kernel_size=5, key=KEY),
    "conv-no-spatial": lambda: ConvReward(DEPTH, (4,), spatial_layers=0, key=KEY),
    "standardised-linear": lambda: StandardisedReward(_scaler(), LinearReward(DEPTH, key=KEY)),
    "standardised-mlp": lambda: StandardisedReward(_scaler(), MLPReward(DEPTH, (6,), key=KEY)),
    "standardised-conv": lambda: StandardisedReward(_scaler(), ConvReward(DEPTH, (4, 4), key=KEY)),
    "log1p-standardised-mlp": lambda: StandardisedReward(
        FeatureScaler(jnp.array([0.5, -1.0, 2.0]), jnp.array([2.0, 0.25, 1.5]), "log1p"), MLPReward(DEPTH, (6,), key=KEY)
    ),
    "maxent-constant": lambda: _maxent_result(True),
    "maxent-no-constant": lambda: _maxent_result(False),
}


@pytest.mark.parametrize("name", MODELS)
def test_round_trip_is_bit_identical(tmp_path, name):
    model = MODELS[name]()
    save_model(model, tmp_path / "m", metadata={"note": name})
    loaded = load_model(tmp_path / "m")
    assert type(loaded) is type(model)
    assert jax.tree.structure(loaded) == jax.tree.structure(model)
    for saved_leaf, loaded_leaf in zip(jax.tree.leaves(model), jax.tree.leaves(loaded)):
        assert loaded_leaf.dtype == saved_leaf.dtype
        np.testing.assert_array_equal(np.asarray(loaded_leaf), np.asarray(saved_leaf))
    features = np.abs(_features((5, 6, DEPTH)))  # >= 0: in the domain of the log1p transform
    np.testing.assert_array_equal(predict(loaded, features), predict(model, features))
    assert read_model_info(tmp_path / "m")["metadata"] == {"note": name}
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["model.json", "weights.eqx"]


def test_round_trip_in_float64(tmp_path, x64):
    model = StandardisedReward(FeatureScaler.fit(_features((4, 4, DEPTH))), MLPReward(DEPTH, (4,), key=KEY))
    assert model.model.weights[0].dtype == jnp.float64
    save_model(model, tmp_path)
    loaded = load_model(tmp_path)
    assert loaded.model.weights[0].dtype == jnp.float64 and read_model_info(tmp_path)["dtype"] == "float64"
    features = _features((3, 3, DEPTH))
    np.testing.assert_array_equal(predict(loaded, features), predict(model, features))


def test_predict_any_size_and_layout(tmp_path):
    save_model(StandardisedReward(_scaler(), MLPReward(DEPTH, (4,), key=KEY)), tmp_path)
    model = load_model(tmp_path)
    big = _features((9, 7, DEPTH), seed=1)
    reward_map = predict(model, big)
    assert reward_map.shape == (9, 7)
    per_state = predict(model, big.reshape(63, DEPTH))
    assert per_state.shape == (63,)
    # A per-state model gives the same rewards for a map and its row-major flattening.
    np.testing.assert_allclose(per_state, reward_map.reshape(-1), rtol=1e-6)
    assert feature_depth(model) == DEPTH


def test_predict_rejects_wrong_depth_and_layout():
    with pytest.raises(ValueError, match=r"expects features \[H, W, 3\] or \[S, 3\], got shape \(4, 4, 5\)"):
        predict(MLPReward(DEPTH, (4,), key=KEY), _features((4, 4, 5)))
    with pytest.raises(ValueError, match="got shape \\(3,\\)"):
        predict(_maxent_result(True), np.ones(3))
    # A convolution has no meaning without the spatial layout.
    with pytest.raises(ValueError, match=r"ConvReward expects features \[H, W, 3\] \(a map\), got shape \(16, 3\)"):
        predict(ConvReward(DEPTH, (4,), key=KEY), _features((16, DEPTH)))
    # A depth mismatch names both depths.
    with pytest.raises(InputError, match="depth 5, the model's is 3"):
        predict(LinearReward(DEPTH, key=KEY), _features((6, 5)))


def test_missing_directory_and_files_name_the_path(tmp_path):
    missing = tmp_path / "nowhere"
    with pytest.raises(ValueError, match=f"no saved model at {missing}: not a directory"):
        load_model(missing)
    save_model(LinearReward(DEPTH, key=KEY), tmp_path / "m")
    (tmp_path / "m" / "weights.eqx").unlink()
    with pytest.raises(ValueError, match=f"{tmp_path / 'm' / 'weights.eqx'} is missing"):
        load_model(tmp_path / "m")
    (tmp_path / "m" / "model.json").unlink()
    with pytest.raises(ValueError, match=f"{tmp_path / 'm' / 'model.json'} is missing"):
        load_model(tmp_path / "m")


def _edit_description(directory, **changes):
    path = directory / "model.json"
    record = json.loads(path.read_text())
    record.update(changes)
    path.write_text(json.dumps(record))


def test_wrong_format_version_and_foreign_json(tmp_path):
    save_model(LinearReward(DEPTH, key=KEY), tmp_path)
    _edit_description(tmp_path, version=FORMAT_VERSION + 1)
    with pytest.raises(ValueError, match=f"{tmp_path / 'model.json'} has format version {FORMAT_VERSION + 1}"):
        load_model(tmp_path)
    (tmp_path / "model.json").write_text('{"something": "else"}')
    with pytest.raises(ValueError, match="is not a deepirl model description"):
        load_model(tmp_path)
    (tmp_path / "model.json").write_text("{not json")
    with pytest.raises(ValueError, match="is not valid JSON"):
        load_model(tmp_path)


def test_weights_of_another_save_are_refused(tmp_path):
    # The state an interrupted save can leave: new weights beside the old description.
    save_model(MLPReward(DEPTH, (4,), key=KEY), tmp_path / "a")
    save_model(MLPReward(DEPTH, (4,), key=jax.random.key(8)), tmp_path / "b")
    (tmp_path / "a" / "weights.eqx").write_bytes((tmp_path / "b" / "weights.eqx").read_bytes())
    with pytest.raises(ValueError, match="does not match .*model.json"):
        load_model(tmp_path / "a")


def test_shape_mismatch_between_description_and_weights(tmp_path):
    save_model(MLPReward(DEPTH, (4,), key=KEY), tmp_path)
    record = json.loads((tmp_path / "model.json").read_text())
    record["model"]["hidden"] = [5]
    (tmp_path / "model.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"does not fit .*model.json: .*shape from \(3, 5\) in `like` to \(3, 4\) on disk"):
        load_model(tmp_path)


def test_save_overwrites_and_leaves_no_temporary_files(tmp_path):
    save_model(LinearReward(DEPTH, key=KEY), tmp_path)
    second = MLPReward(DEPTH, (4,), key=KEY)
    save_model(second, tmp_path, metadata={"run": 2})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json", "weights.eqx"]
    assert isinstance(load_model(tmp_path), MLPReward)
    assert read_model_info(tmp_path)["model"] == {"class": "MLPReward", "in_features": DEPTH, "hidden": [4]}


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    path = tmp_path / "file.bin"
    path.write_bytes(b"old")

    def fail(file):
        file.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.bin"]


def test_atomic_write_uses_a_temporary_name_of_its_own_and_names_the_file_on_error(tmp_path, monkeypatch):
    from deepirl.storage import written_name

    seen = []

    def spy(file):
        seen.append(Path(file.name).name)
        file.write(b"new")

    atomic_write(tmp_path / "file.bin", spy)
    assert written_name(seen[0]) == "file.bin" and seen[0] != "file.bin.tmp"  # per process, not shared
    assert written_name("file.bin.tmp") == "file.bin" and written_name("file.bin") is None
    with pytest.raises(InputError, match=r"cannot write .*missing/file.bin"):
        atomic_write(tmp_path / "missing" / "file.bin", spy)


def test_unsupported_model_and_metadata_write_nothing(tmp_path):
    with pytest.raises(ValueError, match="cannot save a Linear"):
        save_model(eqx.nn.Linear(3, 1, key=KEY), tmp_path / "a")
    with pytest.raises(InputError, match="metadata is not JSON-serialisable"):
        save_model(LinearReward(DEPTH, key=KEY), tmp_path / "b", metadata={"bad": object()})
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="exists and is not a directory"):
        save_model(LinearReward(DEPTH, key=KEY), tmp_path / "file")


class _Doubled(eqx.Module):
    """A saveable class of no method: twice a linear reward."""

    inner: LinearReward

    def spec(self):
        return {"class": "_Doubled", "in_features": self.inner.in_features}

    @classmethod
    def from_spec(cls, spec, dtype):
        return cls(LinearReward(spec["in_features"], key=jax.random.key(0), dtype=dtype))


def test_registered_classes_are_saved_and_loaded_beside_the_methods_model_types(tmp_path, monkeypatch):
    import deepirl.saved

    # This test's registrations only: the pending modules too, or registering them here would be undone.
    monkeypatch.setattr(deepirl.saved, "_REGISTERED", dict(deepirl.saved._REGISTERED))
    monkeypatch.setattr(deepirl.saved, "_PENDING_MODULES", dict(deepirl.saved._PENDING_MODULES))
    model = _Doubled(LinearReward(DEPTH, key=KEY))
    with pytest.raises(InputError, match="cannot save a _Doubled; saved models are LinearReward, .*, ConvCost, MLPCost or LinearCost"):
        save_model(model, tmp_path / "m")
    register_model_classes(_Doubled)
    register_model_classes(_Doubled)  # again: nothing changes
    save_model(model, tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert type(loaded) is _Doubled and read_model_info(tmp_path / "m")["model"] == {"class": "_Doubled", "in_features": DEPTH}
    np.testing.assert_array_equal(np.asarray(loaded.inner.weights), np.asarray(model.inner.weights))
    with pytest.raises(InputError, match="model class Linear needs spec\\(\\) and from_spec"):
        register_model_classes(eqx.nn.Linear)
    clash = type("MLPReward", (_Doubled,), {})
    with pytest.raises(InputError, match="a saveable model class named MLPReward is already known \\(deepirl.rewards"):
        register_model_classes(clash)


# --- features that would predict a silent NaN, or not numbers at all ---------------------------------


@pytest.mark.parametrize(
    "shape, cell, message",
    [
        ((4, 5, DEPTH), (2, 3, 1), "features are not finite at row 2, col 3, channel 1 (nan)"),
        ((20, DEPTH), (7, 2), "features are not finite at state 7, channel 2 (nan)"),
    ],
)
def test_non_finite_features_name_their_first_cell(shape, cell, message):
    features = np.array(_features(shape))  # writable
    features[cell] = np.nan
    features[-1, ..., 0] = np.inf  # a later bad cell: only the first is named, the count says the rest
    with pytest.raises(InputError) as error:
        predict(MLPReward(DEPTH, (4,), key=KEY), features, name="F.npy")
    assert str(error.value).startswith("F.npy: ") and message in str(error.value)
    assert "cells in all" in str(error.value)


def test_integer_and_boolean_features_are_converted_with_a_warning():
    model = MLPReward(DEPTH, (4,), key=KEY)
    counts = np.arange(4 * 4 * DEPTH).reshape(4, 4, DEPTH) % 3
    with pytest.warns(DeepIRLWarning, match="int64 features converted to float32"):
        reward = predict(model, counts)
    np.testing.assert_array_equal(reward, predict(model, counts.astype(np.float32)))
    with pytest.warns(DeepIRLWarning, match="bool features converted"):
        assert check_features(model, counts > 0).dtype == np.float32


@pytest.mark.parametrize(
    "features, message",
    [
        (np.full((3, 3, DEPTH), "1"), "features must be real numbers, got dtype <U1"),
        (np.ones((3, 3, DEPTH), complex), "features must be real numbers, got dtype complex128"),
        (np.ones((3, 3, DEPTH), object), "features must be real numbers, got dtype object"),
        (np.ones((0, DEPTH)), "no states"),
        (np.full((2, 2, DEPTH), 1e39), "features overflow float32 at row 0, col 0, channel 0 (1e+39)"),
    ],
)
def test_features_that_are_not_real_finite_numbers_are_refused(features, message):
    with pytest.raises(InputError, match=re.escape(message)):
        predict(LinearReward(DEPTH, key=KEY), features)


def test_log1p_features_below_minus_one_are_refused_not_nan():
    model = StandardisedReward(FeatureScaler(jnp.zeros(DEPTH), jnp.ones(DEPTH), "log1p"), LinearReward(DEPTH, key=KEY))
    features = np.zeros((3, 3, DEPTH))
    features[1, 2, 0] = -2.0
    with pytest.raises(InputError, match=r"log1p feature transform needs features > -1, got row 1, col 2, channel 0 \(-2.0\)"):
        predict(model, features)


def test_a_non_finite_reward_from_finite_features_is_refused():
    # Weights that overflow on large (finite) inputs: the reward would be inf, and is refused instead.
    model = eqx.tree_at(lambda m: m.weights, LinearReward(DEPTH, key=KEY), jnp.full((DEPTH,), 1e30))
    features = np.ones((2, 3, DEPTH), np.float32)
    features[1, 1] = 1e20
    with pytest.raises(InputError, match=r"reward is not finite at row 1, col 1 \(inf\) although the features are finite"):
        predict(model, features)


# --- damaged model directories: one InputError naming the file ----------------------------------------


def test_binary_garbage_in_model_json(tmp_path):
    save_model(LinearReward(DEPTH, key=KEY), tmp_path)
    (tmp_path / "model.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match=f"{tmp_path / 'model.json'} is not a text file"):
        load_model(tmp_path)


def test_invalid_model_description_names_the_file(tmp_path):
    save_model(MLPReward(DEPTH, (4,), key=KEY), tmp_path)
    _edit_description(tmp_path, model={"class": "MLPReward", "in_features": DEPTH, "hidden": "ab"})
    with pytest.raises(InputError, match=f"{tmp_path / 'model.json'} has an invalid model description .*hidden"):
        load_model(tmp_path)
    _edit_description(tmp_path, model={"class": "MLPReward", "in_features": DEPTH, "hidden": [4]}, dtype="float99")
    with pytest.raises(InputError, match="invalid model description"):
        load_model(tmp_path)


def test_truncated_weights_and_a_missing_digest(tmp_path):
    save_model(MLPReward(DEPTH, (4,), key=KEY), tmp_path)
    weights = tmp_path / "weights.eqx"
    weights.write_bytes(weights.read_bytes()[:40])
    with pytest.raises(InputError, match=f"{weights} does not match .*truncated"):
        load_model(tmp_path)
    record = json.loads((tmp_path / "model.json").read_text())
    del record["weights_sha256"]
    (tmp_path / "model.json").write_text(json.dumps(record))
    with pytest.raises(InputError, match='has no "weights_sha256"'):
        load_model(tmp_path)
