"""The protocol run (deepirl.protocol): one pipeline for `deepirl train` and the sweep's cells."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

import deepirl.metrics
import deepirl.sampling
from deepirl import protocol
from deepirl.cli import main
from deepirl.errors import InputError
from deepirl.reproduce.cells import run_cell
from deepirl.reproduce.presets import Cell

SOURCE = Path(deepirl.metrics.__file__).parent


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


def _imported_modules(path: Path, *, module_level_only: bool) -> set[str]:
    """Every module ``path`` imports (relative imports resolved within deepirl)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    names = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = "deepirl." * bool(node.level) + (node.module or "")
            names.add(base)
            names.update(f"{base}.{alias.name}".replace("..", ".") for alias in node.names)
    return names


def test_metrics_imports_no_benchmark_module_and_sampling_not_the_protocol():
    metrics = _imported_modules(SOURCE / "metrics.py", module_level_only=False)
    assert not [name for name in metrics if "benchmarks" in name or "protocol" in name], metrics
    sampling = _imported_modules(SOURCE / "sampling.py", module_level_only=False)
    assert not [name for name in sampling if "registry" in name or "protocol" in name], sampling


def test_sampling_imports_no_benchmark_module():
    import ast
    import pathlib

    import deepirl.sampling

    tree = ast.parse(pathlib.Path(deepirl.sampling.__file__).read_text())
    modules = [node.module or "" for node in tree.body if isinstance(node, ast.ImportFrom)]
    assert not [m for m in modules if "benchmarks" in m], modules
