"""Choosing settings from the demonstrations alone: folds, overrides, the choice and its record."""

from __future__ import annotations

import json

import numpy as np
import pytest

import deepirl
from deepirl.cli import main
from deepirl.paper.protocol import run_demonstrations
from deepirl.paper.recommended import study_configs
from deepirl.selection import apply_overrides, candidate_grid, select_configs, trajectory_folds


def _problem(n: int = 24, seed: int = 1):
    # The first n of 24 demonstrations: each count drawn would compile its own sampler.
    assert n <= 24
    world = deepirl.make("objectworld", seed=seed, size=8, placement=0.1)
    drawn = run_demonstrations(world, seed, 24)
    demos = deepirl.Demonstrations(*(np.asarray(x)[:n] for x in (drawn.states, drawn.actions, drawn.mask)))
    return deepirl.Problem(world.mdp, world.features("continuous"), demos)


def _configs(iterations: int = 60):
    configs = study_configs("deepirl", "continuous", 24, seed=0)
    return apply_overrides(configs, {"iterations": iterations, "hidden": (8, 8)})


def test_every_trajectory_is_held_out_exactly_once_in_folds_of_near_equal_size():
    demos = _problem(n=10).demos
    splits = trajectory_folds(demos, 3, seed=5)
    held = [np.asarray(h.states) for _, h in splits]
    assert sorted(len(h) for h in held) == [3, 3, 4]
    rows = {tuple(r) for h in held for r in h}
    assert rows == {tuple(r) for r in np.asarray(demos.states)} and sum(len(h) for h in held) == 10
    for kept, h in splits:
        assert kept.num_trajectories + h.num_trajectories == 10
        assert not {tuple(r) for r in np.asarray(kept.states)} & {tuple(r) for r in np.asarray(h.states)}
    again = trajectory_folds(demos, 3, seed=5)
    assert all(np.array_equal(a.states, b.states) for (_, a), (_, b) in zip(splits, again))
    other = trajectory_folds(demos, 3, seed=6)
    assert any(not np.array_equal(a.states, b.states) for (_, a), (_, b) in zip(splits, other))
    with pytest.raises(ValueError, match="5 folds need at least 5 demonstrations"):
        trajectory_folds(_problem(n=4).demos, 5)


def test_overrides_name_their_config_or_say_what_exists():
    configs = _configs()
    changed = apply_overrides(configs, {"weight_decay": 0.5, "train.iterations": 7, "hidden": [4, 4]})
    assert changed["optimiser"].weight_decay == 0.5 and changed["train"].iterations == 7
    assert changed["model"].hidden == (4, 4) and configs["optimiser"].weight_decay != 0.5  # a copy
    with pytest.raises(ValueError, match="no config has that field; fields: .*optimiser.weight_decay"):
        apply_overrides(configs, {"decay": 1.0})
    with pytest.raises(ValueError, match="train has no field 'weight_decay'"):
        apply_overrides(configs, {"train.weight_decay": 1.0})
    with pytest.raises(ValueError, match="weight_decay must be >= 0"):
        apply_overrides(configs, {"weight_decay": -1.0})
    assert candidate_grid({"a": [1, 2], "b": [3]}) == [{"a": 1, "b": 3}, {"a": 2, "b": 3}]
    with pytest.raises(ValueError, match="no candidate values for 'a'"):
        candidate_grid({"a": []})


def test_selection_prefers_the_setting_the_held_out_demonstrations_support(tmp_path, monkeypatch):
    problem = _problem()
    # A weight decay of 100 flattens the reward to a constant: the held-out moves look random.
    candidates = [{"weight_decay": 100.0}, {"weight_decay": 1e-3}]
    record = tmp_path / "selection.json"
    lines = []
    result = select_configs("deepirl", problem, _configs(), candidates, folds=3, seed=0, progress=lines.append,
                            record_path=record)
    assert result.best == {"weight_decay": 1e-3} and result.configs["optimiser"].weight_decay == 1e-3
    flat, fitted = (row["mean"] for row in result.table)
    assert fitted > flat + 0.05, result.table
    assert all(len(row["fold_log_likelihood"]) == 3 for row in result.table) and len(lines) == 2
    # The flat reward's held-out likelihood is that of the uniform policy over the moves.
    assert flat == pytest.approx(-np.log(problem.mdp.num_actions), abs=0.05)
    # Stored: a rerun fits nothing.
    import deepirl.methods

    monkeypatch.setattr(deepirl.methods, "fit_method", lambda *a, **k: (_ for _ in ()).throw(AssertionError("refit")))
    again = select_configs("deepirl", problem, _configs(), candidates, folds=3, seed=0, record_path=record)
    assert again.table == json.loads(record.read_text())["table"] and again.best == result.best
    # Other folds are another selection: its rows are not reused.
    with pytest.raises(AssertionError, match="refit"):
        select_configs("deepirl", problem, _configs(), candidates, folds=2, seed=0, record_path=record)


def test_train_select_on_the_command_line(tmp_path, capsys):
    # The problem of _problem() (world seed 1, 24 demonstrations) and the settings of _configs (the
    # study's at N = 24, its 8 8 network and 60 iterations), so the fits run the selection's compiled step.
    args = ["train", "--env", "objectworld", "--seed", "1", "--size", "8", "--features", "continuous",
            "--demos", "24", "--iterations", "60", "--hidden", "8", "8", "--select", "weight_decay=100,0.001",
            "--folds", "3", "--out", str(tmp_path)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "select: folds=3 weight_decay=100,0.001" in err and "selected weight_decay=0.001" in err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["selection"]["best"] == {"weight_decay": 0.001}
    assert metrics["selected_configs"]["optimiser"]["weight_decay"] == 0.001
    assert json.loads((tmp_path / "selection.json").read_text())["table"][1]["overrides"] == {"weight_decay": 0.001}


@pytest.mark.parametrize("bad, message", [
    ("weight_decay", "expected FIELD=V1,V2"),
    ("nope=1,2", "override 'nope': no config has that field"),
])
def test_train_select_errors_are_one_line(tmp_path, capsys, bad, message):
    args = ["train", "--env", "objectworld", "--seed", "1", "--size", "8", "--features", "continuous",
            "--demos", "9", "--select", bad, "--out", str(tmp_path / "out")]
    assert main(args) != 0
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
