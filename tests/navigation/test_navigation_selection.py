"""Choosing the navigation settings by K-fold held-out NLL per move (deepirl.navigation.fit_selection) and
``deepirl train --data --select FIELD=V1,V2 --folds K``: folds of whole maps or of paths, a score fold
that never reaches the fit or its early stopping, the least mean chosen, a resumable record, and the
command line."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import types
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from deepirl.cli import main
from deepirl.cli.own_data import DATA_RUN_FILES
from deepirl.errors import InputError
from deepirl.navigation import fit as fit_module
from deepirl.navigation.data import dataset_from_arrays
from deepirl.navigation.fit_selection import navigation_candidates, navigation_folds, select_navigation
from deepirl.navigation.config import NavigationConfig
from deepirl.navigation.likelihood import ConstantCost
from deepirl.saved import read_model_info

SIZE = 12
QUICK = NavigationConfig(epochs=1, hidden=(4,), patience=0, batch=4)  # 4 goals a step: few compiled shapes


def walk(rng: np.random.Generator, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """A path from start to goal, each move one of the 8 neighbours that brings it closer (chosen at random)."""
    cells = [start]
    r, c = start
    while (r, c) != goal:
        dr, dc = int(np.sign(goal[0] - r)), int(np.sign(goal[1] - c))
        options = [(dr, dc)] + ([(dr, 0)] if dr and dc else []) + ([(0, dc)] if dr and dc else [])
        step = options[rng.integers(len(options))]
        r, c = r + step[0], c + step[1]
        cells.append((r, c))
    return cells


def random_paths(rng: np.random.Generator, count: int) -> list[list[tuple[int, int]]]:
    paths = []
    while len(paths) < count:
        start, goal = tuple(rng.integers(SIZE, size=2)), tuple(rng.integers(SIZE, size=2))
        if max(abs(start[0] - goal[0]), abs(start[1] - goal[1])) >= 4:
            paths.append(walk(rng, (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))))
    return paths


def tiny_dataset(maps: int, paths_per_map: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    features = {f"m{i}": rng.random((SIZE, SIZE, 2)).astype(np.float32) for i in range(maps)}
    paths = {f"m{i}p{j}": (f"m{i}", cells) for i in range(maps)
             for j, cells in enumerate(random_paths(rng, paths_per_map))}
    return dataset_from_arrays(features, paths)


def names(dataset) -> set[str]:
    return {path.name for path in dataset.paths}


class FakeFit:
    """fit_navigation's stand-in: records the data each fit sees and returns a constant cost chosen by
    the candidate's learning rate, so scores are known and no network is trained."""

    def __init__(self, costs: dict[float, float], stop_after: int | None = None):
        self.costs, self.stop_after, self.calls = costs, stop_after, []

    def __call__(self, train, validation=None, config=None, *, progress=None, checkpoint_dir=None, devices=None):
        if self.stop_after is not None and len(self.calls) >= self.stop_after:
            raise KeyboardInterrupt
        self.calls.append((names(train), set() if validation is None else names(validation), config))
        cost = self.costs[config.learning_rate]
        network = ConstantCost(jnp.asarray(cost, jnp.float32))
        return types.SimpleNamespace(network=network, converged=True, best_epoch=1, history=[{}], constant_cost=3.0)


# --- folds ------------------------------------------------------------------------------------------------


def test_folds_are_whole_maps_when_there_are_enough_maps():
    data = tiny_dataset(5, 2)
    fold_by, splits = navigation_folds(data, 2, seed=0)
    assert fold_by == "maps" and len(splits) == 2
    held_maps = [set(held.maps) for _, held in splits]
    assert held_maps[0].isdisjoint(held_maps[1]) and held_maps[0] | held_maps[1] == set(data.maps)
    for train, held in splits:
        assert set(train.maps).isdisjoint(held.maps)  # a map's paths are all in one fold
        assert names(train) | names(held) == names(data) and names(train).isdisjoint(names(held))
    assert [set(h.maps) for _, h in navigation_folds(data, 2, seed=0)[1]] == held_maps  # seeded
    assert sorted(len(h) for h in held_maps) == [2, 3]


def test_folds_are_paths_when_maps_are_fewer_than_folds():
    data = tiny_dataset(2, 3)
    fold_by, splits = navigation_folds(data, 3, seed=1)
    assert fold_by == "paths"
    held = [names(h) for _, h in splits]
    assert all(len(h) == 2 for h in held) and set().union(*held) == names(data)
    for (train, held_out), h in zip(splits, held):
        assert names(train) == names(data) - h and set(held_out.maps) == {p.map for p in held_out.paths}
    with pytest.raises(InputError, match="4 folds need at least 4 paths"):
        navigation_folds(tiny_dataset(1, 3), 4)


# --- the selection (fits faked: the scores are known) -------------------------------------------------------


def test_the_score_fold_never_reaches_the_fit_or_its_early_stopping(monkeypatch):
    """Real fits (one candidate, 2 folds of one epoch), each recording the paths it is given."""
    data = tiny_dataset(4, 2)
    real, seen = fit_module.fit_navigation, []

    def recording(train, validation=None, config=None, **options):
        seen.append((names(train), set() if validation is None else names(validation)))
        return real(train, validation, config, **options)

    monkeypatch.setattr(fit_module, "fit_navigation", recording)
    result = select_navigation(data, dataclasses.replace(QUICK, model="linear"), {"lr": [0.01]}, folds=2, seed=0)
    _, splits = navigation_folds(data, 2, seed=0)
    assert len(seen) == 2 and result.fold_by == "maps"
    for (fitted, early_stopping), (train, held) in zip(seen, splits):
        assert early_stopping and fitted.isdisjoint(early_stopping)  # a hold-out of the training folds
        assert fitted | early_stopping == names(train) and (fitted | early_stopping).isdisjoint(names(held))
    row = result.table[0]
    assert row["fold_moves"] == [sum(p.num_moves for p in held.paths) for _, held in splits]
    assert all(0 < nll < math.inf for nll in row["fold_nll"] + row["constant_fold_nll"]) and row["best_epochs"] == [1, 1]

    fake = FakeFit({0.01: 3.0})
    monkeypatch.setattr(fit_module, "fit_navigation", fake)
    select_navigation(data, QUICK, {"lr": [0.01]}, folds=2, val_fraction=0)
    assert len(fake.calls) == 2 and all(not stopping for _, stopping, _ in fake.calls)  # the config's epochs
    select_navigation(tiny_dataset(1, 4), QUICK, {"lr": [0.01]}, folds=2)  # one map: folds and hold-outs of paths
    for (fitted, stopping, _) in fake.calls[2:]:
        assert stopping and fitted.isdisjoint(stopping) and len(fitted | stopping) == 2


def test_the_least_mean_is_chosen_and_the_table_is_recorded(monkeypatch):
    data = tiny_dataset(4, 2)
    monkeypatch.setattr(fit_module, "fit_navigation", FakeFit({0.01: 40.0, 0.02: 3.0, 0.03: 0.2, 0.04: 3.0}))
    lines = []
    result = select_navigation(data, QUICK, {"lr": [0.01, 0.02, 0.03, 0.04], "weight_decay": [0.0]}, folds=2,
                               progress=lines.append)
    means = [row["mean"] for row in result.table]
    assert result.best == {"learning_rate": 0.02, "weight_decay": 0.0} and result.config.learning_rate == 0.02
    assert means[1] == min(means) and means[1] == means[3]  # a tie: the first wins
    for row in result.table:
        weights = np.asarray(row["fold_moves"], float)
        assert sum(row["fold_moves"]) == sum(p.num_moves for p in data.paths)
        assert row["mean"] == pytest.approx(np.dot(weights, row["fold_nll"]) / weights.sum())
        assert row["stderr"] >= 0 and len(row["constant_fold_nll"]) == 2
    assert result.table[1]["constant_fold_nll"] == result.table[1]["fold_nll"]  # the fake's constant is 3.0 too
    assert len(lines) == 8 and "learning_rate=0.02 weight_decay=0.0, fold 2/2: held-out NLL/move" in lines[3]
    recorded = result.as_dict()
    assert recorded["fold_by"] == "maps" and recorded["best"] == {"learning_rate": 0.02, "weight_decay": 0.0}


def test_a_selection_resumes_from_its_record_and_refuses_another(monkeypatch, tmp_path):
    data = tiny_dataset(4, 2)
    record = tmp_path / "selection.json"
    grid = {"lr": [0.01, 0.1]}
    monkeypatch.setattr(fit_module, "fit_navigation", FakeFit({0.01: 3.0, 0.1: 5.0}, stop_after=3))
    with pytest.raises(KeyboardInterrupt):  # interrupted during the fourth cell
        select_navigation(data, QUICK, grid, folds=2, record_path=record)
    assert sorted(json.loads(record.read_text())["cells"]) == ["0/1", "0/2", "1/1"]
    fake = FakeFit({0.01: 3.0, 0.1: 5.0})
    monkeypatch.setattr(fit_module, "fit_navigation", fake)
    lines = []
    first = select_navigation(data, QUICK, grid, folds=2, record_path=record, progress=lines.append)
    assert len(fake.calls) == 1 and sum("stored" in line for line in lines) == 3  # only the missing cell is fitted
    again = select_navigation(data, QUICK, grid, folds=2, record_path=record)
    assert len(fake.calls) == 1 and again.table == first.table
    stored = json.loads(record.read_text())
    assert stored["best"] == {"learning_rate": 0.01} and len(stored["table"]) == 2

    with pytest.raises(InputError, match=r"holds another selection \(grid: .*0\.1.* there, .*0\.2.* here"):
        select_navigation(data, QUICK, {"lr": [0.01, 0.2]}, folds=2, record_path=record)
    with pytest.raises(InputError, match=r"holds another selection \(data: "):
        select_navigation(tiny_dataset(4, 2, seed=1), QUICK, grid, folds=2, record_path=record)
    fake.costs[0.2] = 1.0
    select_navigation(data, QUICK, {"lr": [0.01, 0.2]}, folds=2, record_path=record, overwrite=True)
    assert len(fake.calls) == 5


def test_candidates_are_checked_by_the_config():
    assert navigation_candidates(QUICK, {"lr": [0.01, 0.1], "hidden": [(8, 8), 16]}) == [
        {"learning_rate": 0.01, "hidden": (8, 8)}, {"learning_rate": 0.01, "hidden": (16,)},
        {"learning_rate": 0.1, "hidden": (8, 8)}, {"learning_rate": 0.1, "hidden": (16,)}]
    with pytest.raises(InputError, match="'nope' is not a NavigationConfig field"):
        navigation_candidates(QUICK, {"nope": [1]})
    with pytest.raises(InputError, match=r"select: lr=-1\.0 is refused: .*learning_rate"):
        navigation_candidates(QUICK, {"lr": [0.01, -1.0]})
    with pytest.raises(InputError, match="select: model='tree' is refused"):
        navigation_candidates(QUICK, {"model": ["conv", "tree"]})
    with pytest.raises(InputError, match="connectivity cannot be selected"):
        navigation_candidates(QUICK, {"connectivity": [4, 8]})


# --- the command line (real fits: 2 candidates x 2 folds of one epoch) ----------------------------------


def write_data(directory: Path, dataset) -> Path:
    (directory / "maps").mkdir(parents=True)
    for name, features in dataset.maps.items():
        np.save(directory / "maps" / f"{name}.npy", features)
    with open(directory / "paths.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["path", "map", "row", "col"])
        for path in dataset.paths:
            writer.writerows((path.name, path.map, int(r), int(c)) for r, c in path.cells)
    return directory


def test_train_data_select_writes_the_selection_and_trains_the_choice(tmp_path, capsys, monkeypatch):
    """The selection's fits faked (known scores), the chosen setting trained for real."""
    fake, real, final = FakeFit({0.01: 3.0, 0.05: 40.0}), fit_module.fit_navigation, []

    def fit(train, validation=None, config=None, *, progress=None, checkpoint_dir=None, devices=None):
        if checkpoint_dir is None:  # a selection cell
            return fake(train, validation, config)
        final.append((names(train), names(validation), config))
        return real(train, validation, config, progress=progress, checkpoint_dir=checkpoint_dir)

    monkeypatch.setattr(fit_module, "fit_navigation", fit)
    data = write_data(tmp_path / "data", tiny_dataset(4, 3))
    run = tmp_path / "run"
    command = ["train", "--data", str(data), "--out", str(run), "--epochs", "1", "--model", "linear", "--batch", "4",
               "--val-fraction", "0.25", "--select", "lr=0.05,0.01", "--folds", "2"]
    assert main(command) == 0
    err = capsys.readouterr().err
    assert "select: 2 candidates x 2 folds" in err and "2 folds of whole maps" in err
    assert "deepirl train: selected learning_rate=0.01 (least mean" in err
    trained = next(line for line in err.splitlines() if line.startswith("deepirl train: navigation:"))
    assert " learning_rate=0.01 " in trained
    [(train_paths, held_out, chosen)] = final
    assert chosen.learning_rate == 0.01 and len(fake.calls) == 4
    for fitted, stopping, _ in fake.calls:  # the selection runs on the run's training part alone
        assert (fitted | stopping) <= train_paths and (fitted | stopping).isdisjoint(held_out)
    record = json.loads((run / "selection.json").read_text())
    assert sorted(record["cells"]) == ["0/1", "0/2", "1/1", "1/2"] and record["best"] == {"learning_rate": 0.01}
    metrics = json.loads((run / "metrics.json").read_text())
    selection = metrics["selection"]
    assert [row["candidate"] for row in selection["table"]] == [{"learning_rate": 0.05}, {"learning_rate": 0.01}]
    assert selection["best"] == {"learning_rate": 0.01} and selection["navigation"]["learning_rate"] == 0.01
    assert selection["table"][1]["mean"] < selection["table"][0]["mean"] and selection["fold_by"] == "maps"
    assert json.loads((run / "run.json").read_text())["select"] == {"folds": 2, "grid": {"learning_rate": [0.05, 0.01]}}
    assert read_model_info(run / "model")["metadata"]["navigation"]["learning_rate"] == 0.01
    assert main(command) == 0 and "complete; not training again" in capsys.readouterr().err
    assert len(fake.calls) == 4 and "selection.json" in DATA_RUN_FILES  # --overwrite deletes it with the run


def test_folds_without_select_and_bad_select_fields_are_refused(tmp_path, capsys):
    data = write_data(tmp_path / "data", tiny_dataset(2, 2))
    run = tmp_path / "run"
    assert main(["train", "--data", str(data), "--out", str(run), "--folds", "3"]) == 2
    assert "--folds applies to --select" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--out", str(run), "--select", "depth=1,2"]) == 1
    assert "'depth' is not a NavigationConfig field" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--out", str(run), "--select", "lr=0.1", "--folds", "1"]) == 2
    assert not run.exists()
