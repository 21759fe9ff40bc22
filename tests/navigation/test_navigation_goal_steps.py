"""Training steps over goals drawn across maps: one map with many paths learns as many maps do, held-out
paths stand in for held-out maps when there are too few maps, and a fit that is not better than the
best constant cost says so (Python warning, CLI WARNING, metrics.json)."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.cli import main
from deepirl.errors import NotBetterThanConstantWarning
from deepirl.navigation.batches import goal_batch_arrays, goal_batches, map_slots, prepare_maps
from deepirl.navigation.data import HOLD_OUT_MAPS_FROM, dataset_from_arrays
from deepirl.navigation.datadir import write_dataset
from deepirl.navigation.example import town_dataset
from deepirl.navigation.town import TownConfig
from deepirl.navigation.config import NavigationConfig
from deepirl.navigation.likelihood import ConstantCost, negative_log_likelihood
from deepirl.navigation.fit import fit_navigation, make_optimiser


@pytest.fixture(scope="module")
def one_town():
    """One 32x32 town with 200 paths sampled from its known cost."""
    return town_dataset(1, 200, seed=5, config=TownConfig(height=32, width=32))


def test_one_map_with_many_paths_learns_with_default_settings(one_town):
    train, val, unit = one_town.dataset.hold_out(0.2, seed=0)
    assert unit == "paths" and len(val.paths) == 40 and len(train.paths) == 160
    assert set(train.maps) == set(val.maps) == {"town000"}
    with warnings.catch_warnings():
        warnings.simplefilter("error", NotBetterThanConstantWarning)
        result = fit_navigation(train, val, NavigationConfig(), progress=False)
    goals = sum(len(item.goals) for item in prepare_maps(train, 16))
    assert result.goals_per_step == 16 and result.steps_per_epoch == math.ceil(goals / 16)
    assert result.beats_constant and result.judged_on == "held-out"
    # The learned cost closes much of the gap to the cost the paths were drawn from.
    from .test_navigation_train import TrueTownCost

    val_maps = prepare_maps(val, 16)
    true = negative_log_likelihood(TrueTownCost(), val_maps, result.config)[0]
    closed = (result.constant_nll - result.returned_nll) / (result.constant_nll - true)
    assert closed > 0.5, f"closed {closed:.2f} of the gap (constant {result.constant_nll:.4f}, true {true:.4f})"
    # No first-step blow-up: no epoch's training NLL is far above the constant's.
    assert max(r["train_nll"] for r in result.history) < result.constant_train_nll + 0.1


def test_a_step_takes_goals_across_maps_and_an_epoch_passes_every_goal():
    rng = np.random.default_rng(0)
    maps = {name: rng.random((10, 10, 2)).astype(np.float32) for name in "abc"}
    paths = {f"{m}{k}": (m, [(k, 0), (k, 1), (k, 2)]) for m in "abc" for k in range(5)}
    paths["a-shared"] = ("a", [(1, 3), (0, 2)])  # ends where a0 ends: one goal, one solve
    prepared = prepare_maps(dataset_from_arrays(maps, paths), 16)
    batches = goal_batches(prepared, 4, np.random.default_rng(1))
    refs = [ref for batch in batches for ref in batch]
    assert sorted(refs) == sorted({(m, g) for m, item in enumerate(prepared) for g in range(len(item.goals))})
    assert len(refs) == 15 and sorted(len(b) for b in batches) == [3, 4, 4, 4]
    arrays = goal_batch_arrays(prepared, batches[0], 4, np.float32)
    distinct = len({m for m, _ in batches[0]})
    assert arrays["features"].shape[0] == map_slots(distinct) and arrays["active"].all()
    last = goal_batch_arrays(prepared, min(batches, key=len), 4, np.float32)
    assert last["active"].tolist() == [True, True, True, False] and last["left"][3].sum() == 0
    # Padding and batching change no likelihood: all batch sizes, either solve mode.
    cost = ConstantCost(jnp.asarray(3.0, jnp.float32))
    reference = negative_log_likelihood(cost, prepared, NavigationConfig(batch=1))
    for batch, solves in ((3, "map"), (4, "vmap"), (16, "map")):
        other = negative_log_likelihood(cost, prepared, NavigationConfig(batch=batch, goal_solves=solves))
        np.testing.assert_allclose(other[0], reference[0], rtol=1e-6)
        assert other[1] == reference[1] == 5 * 3 * 2 + 1


def test_map_slots_pad_to_powers_of_two_and_three_times_them():
    assert [map_slots(n) for n in range(1, 18)] == [1, 2, 4, 4, 6, 6, 8, 8, 12, 12, 12, 12, 16, 16, 16, 16, 24]
    for n in range(1, 200):  # holds them, wastes at most a third, and only the listed sizes
        slots = map_slots(n)
        assert n <= slots <= 1.5 * n - 0.5 or n == 1
        assert slots in {2 ** k for k in range(9)} | {3 * 2 ** k for k in range(1, 8)}


def test_hold_out_takes_maps_from_enough_maps_and_paths_below():
    rng = np.random.default_rng(2)
    names = [f"m{k}" for k in range(HOLD_OUT_MAPS_FROM)]
    maps = {name: rng.random((6, 6, 1)).astype(np.float32) for name in names + ["empty"]}
    paths = {f"{name}-{k}": (name, [(k, 0), (k, 1)]) for name in names for k in range(3)}
    data = dataset_from_arrays(maps, paths)
    train, val, unit = data.hold_out(0.2, seed=0)
    assert unit == "maps" and len(val.maps) == 1 and "empty" not in train.maps and "empty" not in val.maps
    assert not set(train.maps) & set(val.maps)
    few = data.select_maps(names[:HOLD_OUT_MAPS_FROM - 1])
    train, val, unit = few.hold_out(0.25, seed=0)
    assert unit == "paths" and len(val.paths) == 3 and len(train.paths) == 9
    assert {p.name for p in train.paths}.isdisjoint(p.name for p in val.paths)
    assert few.hold_out(0.25, seed=0)[1].paths == val.paths  # seeded
    assert few.hold_out(0.0)[2] == "none"


def test_the_warmup_rises_linearly_to_the_learning_rate():
    import optax

    optimiser = make_optimiser(NavigationConfig(optimiser="sgd", learning_rate=0.5), 4)
    params = {"w": jnp.zeros(())}
    state = optimiser.init(params)
    steps = []
    for _ in range(6):
        updates, state = optimiser.update({"w": jnp.ones(())}, state, params)
        steps.append(-float(updates["w"]))
    np.testing.assert_allclose(steps, [0.125, 0.25, 0.375, 0.5, 0.5, 0.5], rtol=1e-6)
    assert isinstance(make_optimiser(NavigationConfig(), 0), optax.GradientTransformation)


def test_a_fit_worse_than_the_constant_warns(one_town):
    """A network that starts far from the best constant cost (40, the constant about 1) and trains for
    one epoch (a few hundredths' change of its output at the default rate) is worse than it: said. The
    default-settings fit's data and settings otherwise, so its compiled step and evaluations serve."""
    train, val, _ = one_town.dataset.hold_out(0.2, seed=0)
    config = NavigationConfig(epochs=1, initial_cost=40.0)
    with pytest.warns(NotBetterThanConstantWarning, match="not better than the best constant cost on the held-out"):
        result = fit_navigation(train, val, config, progress=False)
    assert not result.beats_constant and result.returned_nll > result.constant_nll
    assert any("not better than the best constant" in problem for problem in result.problems)


def _write(directory: Path, dataset) -> Path:
    write_dataset(directory, dataset)
    return directory


def test_the_cli_says_warning_when_worse_than_the_constant(one_town, tmp_path, capsys):
    """Held-out paths that run straight across the town's buildings, which the training paths avoid:
    the learned cost predicts them worse than a constant cost, and train and evaluate say so."""
    # The training paths of the default-settings fit above (so its compiled step, the same warmup, serves
    # this run) and 16 held-out goals (the default goals per step: its held-out evaluation's program).
    data, _, _ = one_town.dataset.hold_out(0.2, seed=0)
    train = _write(tmp_path / "train", dataset_from_arrays(
        data.maps, {p.name: (p.map, p.cells) for p in data.paths}, channels=data.channels))
    town = one_town.towns["town000"]
    cost = np.asarray(town.cost)
    rows = np.argsort(-cost.mean(axis=1))[:8].tolist()  # the dearest rows, crossed leftwards
    cols = np.argsort(-cost.mean(axis=0))[:8].tolist()  # and columns, crossed downwards
    crossing = {f"across{r}": ("town000", [(r, c) for c in range(31, -1, -1)]) for r in rows}
    crossing |= {f"down{c}": ("town000", [(r, c) for r in range(32)]) for c in cols}
    assert len({cells[-1] for _, cells in crossing.values()}) == 16  # 16 goals
    val = _write(tmp_path / "val", dataset_from_arrays(data.maps, crossing, channels=data.channels))
    run = tmp_path / "run"
    assert main(["train", "--data", str(train), "--val", str(val), "--out", str(run), "--epochs", "3"]) == 0
    captured = capsys.readouterr()
    assert "WARNING: not better than the best constant cost on the held-out paths" in captured.out
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["beats_constant"] is False and metrics["held_out"] == "--val"
    assert metrics["returned_nll"] >= metrics["constant_nll"] and metrics["problems"]
    assert main(["evaluate", "--model", str(run / "model"), "--data", str(val), "--out", str(tmp_path / "s.json")]) == 0
    assert "WARNING: the learned cost is not better than the best constant cost" in capsys.readouterr().out
    assert json.loads((tmp_path / "s.json").read_text())["beats_constant"] is False


def test_capped_solves_are_counted_and_named_with_what_to_change():
    from deepirl.errors import NotConvergedWarning

    rng = np.random.default_rng(4)
    maps = {"a": rng.random((12, 12, 2)).astype(np.float32)}
    paths = {f"p{k}": ("a", [(k, 0), (k, 1), (k, 2), (k, 3)]) for k in range(6)}
    data = dataset_from_arrays(maps, paths)
    with pytest.warns(NotConvergedWarning, match=r"of \d+ goal-conditioned solves in .* stopped at max_iter = 3 .*raise --max-iter"):
        # Jacobi: fast sweeping reaches a 12x12 map's fixed point within its first cycle of four sweeps
        config = NavigationConfig(epochs=1, max_iter=3, model="linear", solver="jacobi")
        result = fit_navigation(data, None, config, progress=False)
    assert not result.converged and result.history[0]["capped"] == result.history[0]["solves"] == 6
    assert "max_iter = 3" in result.problems[0]
