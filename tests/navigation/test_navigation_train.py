"""Training the cost network on demonstrated paths: it recovers the town's known cost (issue's bar:
held-out NLL closes >= 80 % of the gap between the best constant cost and the true cost; Spearman >= 0.8
between learned and true cost on non-building cells), reproducibly, and batching changes nothing."""

from __future__ import annotations

import dataclasses
import math
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import spearmanr

from deepirl.errors import InputError, NotBetterThanConstantWarning
from deepirl.navigation.data import dataset_from_arrays
from deepirl.navigation.example import town_dataset
from deepirl.navigation.town import TownConfig
from deepirl.navigation.terrain import BUILDING, SLOPE_CHANNEL, SLOPE_COST, TERRAINS, TRUE_COST
from deepirl.navigation.batches import bucket_shape, prepare_maps
from deepirl.navigation.config import NavigationConfig
from deepirl.navigation.likelihood import ConstantCost, best_constant_cost, negative_log_likelihood
from deepirl.navigation.fit import fit_navigation


class TrueTownCost(eqx.Module):
    """The town's cost table as a cost model (what the paths were sampled from)."""

    table: jax.Array

    def __init__(self):
        self.table = jnp.asarray([TRUE_COST[name] for name in TERRAINS], jnp.float32)

    def __call__(self, features, valid=None):
        features = jnp.asarray(features)
        terrain = features[..., :len(TERRAINS)]
        slope = features[..., SLOPE_CHANNEL] * (1.0 - features[..., BUILDING])
        return terrain @ self.table + SLOPE_COST * slope


@pytest.fixture(scope="module")
def towns():
    return town_dataset(20, 8, seed=0, config=TownConfig(height=32, width=32))


@pytest.fixture(scope="module")
def fitted(towns):
    train, val = towns.dataset.split(0.25, seed=0)
    # The held-out NLL is best by epoch 4 and then wavers: a patience of 2 epochs ends the fit there.
    config = NavigationConfig(epochs=20, patience=2)
    return train, val, config, fit_navigation(train, val, config, progress=False)


@pytest.mark.slow
def test_the_learned_cost_recovers_the_towns_cost(towns, fitted):
    train, val, config, result = fitted
    val_maps = prepare_maps(val, config.bucket)
    learned = negative_log_likelihood(result.network, val_maps, config)[0]
    true = negative_log_likelihood(TrueTownCost(), val_maps, config)[0]
    constant = result.constant_val_nll
    assert true < learned < constant
    closed = (constant - learned) / (constant - true)
    assert closed >= 0.8, f"held-out NLL closes {closed:.2f} of the gap (constant {constant:.4f}, true {true:.4f})"
    for name in val.maps:
        town = towns.towns[name]
        cost = np.asarray(result.network(val.maps[name]))
        rank = spearmanr(cost[town.passable], town.cost[town.passable]).correlation
        assert rank >= 0.8, f"{name}: Spearman {rank:.3f}"
    # The returned network is the best held-out epoch's, and its NLL is what the history says.
    best = min(record["val_nll"] for record in result.history)
    assert result.history[result.best_epoch - 1]["val_nll"] == best
    np.testing.assert_allclose(learned, best, rtol=1e-5)


@pytest.mark.slow
def test_training_is_reproducible_and_stops_early(towns):
    train, val = towns.dataset.select_maps(list(towns.dataset.maps)[:6]).split(0.34, seed=1)
    config = NavigationConfig(epochs=3, seed=3)
    first, again = (fit_navigation(train, val, config, progress=False) for _ in range(2))
    assert [r["val_nll"] for r in first.history] == [r["val_nll"] for r in again.history]
    # The goals' solves side by side ("vmap") and one by one ("map") give the same fit: `first` ran
    # the backend's default mode, the other mode is fitted here.
    other_mode = {"map": "vmap", "vmap": "map"}[config.goal_solve_mode()]
    other_solves = fit_navigation(train, val, dataclasses.replace(config, goal_solves=other_mode), progress=False)
    np.testing.assert_allclose([r["val_nll"] for r in other_solves.history], [r["val_nll"] for r in first.history],
                               rtol=1e-4)
    other = fit_navigation(train, val, dataclasses.replace(config, seed=4), progress=False)
    assert other.history[0]["train_nll"] != first.history[0]["train_nll"]
    # Held-out paths that run straight across the towns' dearest rows, which the training paths avoid:
    # training makes their NLL worse, and patience stops the run. As many goals on each held-out map as
    # `val` has (so the held-out evaluation's compiled programs are `val`'s, the step is `first`'s).
    crossing = {}
    for name in val.maps:
        rows = np.argsort(-np.asarray(towns.towns[name].cost).mean(axis=1))
        goals = {tuple(int(v) for v in path.goal) for path in val.paths_on(name)}
        crossing |= {f"{name}-across{r}": (name, [(int(r), c) for c in range(32)]) for r in rows[:len(goals)]}
    against = dataset_from_arrays(val.maps, crossing, channels=val.channels)
    # The untrained network stays the best, and the fit says it returns no better than a constant cost.
    with pytest.warns(NotBetterThanConstantWarning, match="no trained epoch beat the untrained network"):
        wild = fit_navigation(train, against, dataclasses.replace(config, epochs=12, patience=2), progress=False)
    assert wild.stopped_early and len(wild.history) < 12
    assert len(wild.history) - wild.best_epoch == 2


def test_batching_padding_and_goal_sharing_change_nothing():
    """The NLL of paths is the same whether maps are padded into a bigger bucket, batched with other
    maps, or their paths share a goal's solve; and it equals the sum over single paths."""
    rng = np.random.default_rng(0)
    maps = {"a": rng.random((7, 9, 2)).astype(np.float32), "b": rng.random((5, 6, 2)).astype(np.float32)}
    paths = {
        "p": ("a", [(0, 0), (1, 1), (2, 2), (3, 3)]),
        "q": ("a", [(6, 0), (5, 1), (4, 2), (3, 3)]),  # the same goal as p: one solve
        "r": ("a", [(0, 8), (1, 7)]),
        "s": ("b", [(4, 5), (3, 4), (2, 3), (1, 2), (0, 1)]),
    }
    dataset = dataset_from_arrays(maps, paths)
    cost = ConstantCost(jnp.asarray(3.0, jnp.float32))
    base = NavigationConfig(bucket=1, batch=1)
    reference, moves, converged = negative_log_likelihood(cost, prepare_maps(dataset, 1), base)
    assert moves == 3 + 3 + 1 + 4 and converged
    # Bucket 16, 3 and 4 goals a step: a's two goals and b's in one step on two map slots (4: one goal slot
    # padded), test_navigation_goal_steps' programs of 3 and 4 goals on two 16x16 maps in either mode.
    for bucket, batch, solves in ((16, 1, "map"), (16, 4, "vmap"), (16, 3, "map"), (4, 3, "vmap")):
        config = dataclasses.replace(base, bucket=bucket, batch=batch, goal_solves=solves)
        nll, _, _ = negative_log_likelihood(cost, prepare_maps(dataset, bucket), config)
        np.testing.assert_allclose(nll, reference, rtol=1e-5)
    singles = 0.0
    for name, (map_name, cells) in paths.items():
        one = dataset_from_arrays({map_name: maps[map_name]}, {name: (map_name, cells)})
        singles += negative_log_likelihood(cost, prepare_maps(one, 1), base)[0] * (len(cells) - 1)
    np.testing.assert_allclose(reference, singles / moves, rtol=1e-5)


def test_best_constant_cost_is_the_minimum():
    rng = np.random.default_rng(1)
    maps = {"a": rng.random((8, 8, 1)).astype(np.float32)}
    dataset = dataset_from_arrays(maps, {"p": ("a", [(0, 0), (1, 1), (2, 2), (2, 3), (3, 4), (4, 4)])})
    # Padded into the 16x16 bucket of one goal a step: the padding test's program at config.tol serves.
    config = NavigationConfig(bucket=16, batch=1)
    prepared = prepare_maps(dataset, 16)
    cost, nll = best_constant_cost(prepared, config)
    for other in (cost * 0.8, cost * 1.25):
        assert negative_log_likelihood(ConstantCost(jnp.asarray(other, jnp.float32)), prepared, config)[0] > nll - 1e-6
    assert math.isfinite(cost) and cost > 0
    # With discount 1 a constant cost below the moves' entropy has no finite likelihood (the solve
    # diverges): the search treats it as infinitely bad instead of failing.
    undiscounted = dataclasses.replace(config, discount=1.0)
    cost_one, nll_one = best_constant_cost(prepared, undiscounted)
    assert cost_one > math.log(8) and math.isfinite(nll_one)


def test_the_constant_search_samples_whole_maps_up_to_its_paths_or_moves():
    from deepirl.navigation.likelihood import _search_sample

    rng = np.random.default_rng(3)
    maps = {name: rng.random((12, 12, 1)).astype(np.float32) for name in "abcdef"}
    # map a: 3 short paths of 2 moves; the others: one path of 11 moves each
    paths = {f"a{k}": ("a", [(k, 0), (k, 1), (k, 2)]) for k in range(3)}
    paths |= {f"{m}": (m, [(0, col) for col in range(12)]) for m in "bcdef"}
    prepared = prepare_maps(dataset_from_arrays(maps, paths), 16)
    everything = _search_sample(prepared, 128, 4096, seed=0)
    assert len(everything) == 6
    for max_paths, max_moves in ((2, 4096), (128, 20), (128, 1)):
        sample = _search_sample(prepared, max_paths, max_moves, seed=0)
        held = [sum(goal.paths for goal in item.goals) for item in sample]
        moves = [sum(goal.moves for goal in item.goals) for item in sample]
        assert sample == everything[:len(sample)]  # the same seeded order, cut where a bound is reached
        assert sum(held) >= max_paths or sum(moves) >= max_moves
        assert sum(held[:-1]) < max_paths and sum(moves[:-1]) < max_moves


def test_bad_settings_and_data_are_refused():
    with pytest.raises(InputError, match="model must be one of conv, mlp, linear"):
        NavigationConfig(model="resnet")
    with pytest.raises(InputError, match="connectivity must be 4 or 8"):
        NavigationConfig(connectivity=6)
    with pytest.raises(InputError, match="discount"):
        NavigationConfig(discount=1.5)
    with pytest.raises(InputError, match="optax optimiser"):
        NavigationConfig(optimiser="nonsense")
    maps = {"a": np.zeros((4, 4, 1), np.float32)}
    four = dataset_from_arrays(maps, {"p": ("a", [(0, 0), (0, 1)])}, connectivity=4)
    with pytest.raises(InputError, match="4-connectivity, the config asks for 8"):
        fit_navigation(four, None, NavigationConfig())


def test_an_interrupted_fit_resumes_to_the_same_result(towns, tmp_path):
    # The reproducibility fit's maps and settings (two steps an epoch), so the two share their programs.
    train, val = towns.dataset.select_maps(list(towns.dataset.maps)[:6]).split(0.34, seed=1)
    config = NavigationConfig(epochs=4, seed=3)
    whole = fit_navigation(train, val, config, progress=False)
    assert whole.steps_per_epoch >= 2  # the resumed epochs shuffle and batch their goals again
    directory = tmp_path / "checkpoint"
    fit_navigation(train, val, dataclasses.replace(config, epochs=2), progress=False, checkpoint_dir=directory)
    resumed = fit_navigation(train, val, config, progress=False, checkpoint_dir=directory)
    assert [r["val_nll"] for r in resumed.history] == [r["val_nll"] for r in whole.history]
    assert resumed.best_epoch == whole.best_epoch
    features = next(iter(val.maps.values()))
    np.testing.assert_array_equal(np.asarray(resumed.network(features)), np.asarray(whole.network(features)))
    # Another fit's checkpoint is refused, not overwritten.
    with pytest.raises(InputError, match="checkpoint of another run"):
        fit_navigation(train, val, dataclasses.replace(config, learning_rate=0.02), progress=False, checkpoint_dir=directory)


def test_maps_of_different_sizes_share_buckets_and_train_together():
    rng = np.random.default_rng(3)
    # A wide and a tall map padded into one 32x32 bucket, a small one into 16x16; six channels, 16 goals a
    # step and the default network: the 32x32 step, the constant search's and the evaluation's programs
    # are the reproducibility fit's (2 map slots, 16 goals, 32x32, 6 channels, warmup of 10 steps).
    sizes = {"b": (20, 30), "c": (25, 18), "d": (9, 9)}
    maps = {name: rng.random((*shape, 6)).astype(np.float32) for name, shape in sizes.items()}
    paths = {f"{name}{k}": (name, [(k, 0), (k + 1, 1), (k + 2, 2), (k + 3, 3)]) for name in sizes for k in range(3)}
    dataset = dataset_from_arrays(maps, paths)
    prepared = prepare_maps(dataset, 16)
    assert {item.name: item.valid.shape for item in prepared} == {"b": (32, 32), "c": (32, 32), "d": (16, 16)}
    for item in prepared:  # the padding is outside the map: never valid
        assert item.valid.sum() == np.prod(sizes[item.name])
    # Height and width are rounded up each on its own (the maps above all pad to square buckets).
    assert bucket_shape(9, 20, 16) == (16, 32) and bucket_shape(33, 15, 16) == (48, 16) and bucket_shape(16, 16, 16) == (16, 16)
    # One step per bucket shape (16 goals a step hold every goal of a bucket): b and c train in one step.
    with warnings.catch_warnings():  # straight paths any cost explains: not better than a constant, not the point
        warnings.simplefilter("ignore", NotBetterThanConstantWarning)
        result = fit_navigation(dataset, None, NavigationConfig(epochs=2, bucket=16, batch=16), progress=False)
    assert result.steps_per_epoch == 2 and result.warmup_steps == 10
    assert len(result.history) == 2 and all(math.isfinite(r["train_nll"]) for r in result.history)
    for name, features in maps.items():  # the network works on each map at its own size
        assert result.network(features).shape == sizes[name]
