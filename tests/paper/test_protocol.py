"""The protocol run (deepirl.paper.protocol): one pipeline for `deepirl train` and the sweep's cells."""

from __future__ import annotations

import json

import pytest

from deepirl.paper import protocol
from deepirl.cli import main
from deepirl.errors import InputError
from deepirl.paper.reproduce.cells import run_cell
from deepirl.paper.reproduce.presets import Cell


def test_train_and_a_sweep_cell_of_the_same_settings_give_the_same_scores(tmp_path):
    cell = Cell("maxent", "objectworld", "continuous", 4, 2, world=(("size", 8),))
    assert cell.seed == 1 and protocol.run_of_seed(cell.seed) == cell.run
    args = ["train", "--env", "objectworld", "--size", "8", "--seed", "1", "--features", "continuous",
            "--algo", "maxent", "--demos", "4", "--out", str(tmp_path / "run")]
    assert main(args) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    record = run_cell(cell)["record"]

    training, *transfer = record["scores"]
    assert {name: training[name] for name in metrics["train_scores"]} == metrics["train_scores"]
    assert [row["world_seed"] for row in transfer] == metrics["transfer_seeds"]
    assert [{name: row[name] for name in scores} for row, scores in zip(transfer, metrics["transfer_scores"])] == metrics["transfer_scores"]
    assert record["log_likelihood"] == metrics["log_likelihood_mean"]
    assert record["configs"] == {name: metrics["config"][name] for name in record["configs"]}


def test_the_run_of_a_seed_inverts_run_seed():
    assert [protocol.run_of_seed(protocol.run_seed(r)) for r in range(1, 9)] == list(range(1, 9))
    assert protocol.run_of_seed(10, base_seed=10) == 1
    for bad in (-1, True, 1.0):
        with pytest.raises(InputError):
            protocol.run_of_seed(bad)
