"""The method registry: a method added in one module and one registry entry — here, this file — runs
through ``deepirl train``, ``deepirl predict`` and a small ``deepirl reproduce`` sweep, with no other file edited."""

from __future__ import annotations

import csv
import json
import dataclasses
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import deepirl.paper.reproduce.command as reproduce_command
from deepirl import methods
from deepirl.cli import main
from deepirl.errors import InputError
from deepirl.methods import FitSummary, MethodEntry, Option, get_method, register, registered, unregister
from deepirl.paper.reproduce import Profile
from deepirl.saved import load_model, read_model_info

# --- the toy method: one module's worth ---------------------------------------------------------------


@dataclass(frozen=True)
class ToyConfig:
    """``passes`` averaging passes over the demonstrations (all alike: a knob for ``--iterations``)."""

    passes: int = 7
    seed: int = 0
    shrink: float = 0.0  # the weights are scaled by 1 - shrink (its own --toy-shrink option)


class ToyReward(eqx.Module):
    """A linear reward ``r = F w``: the demonstrated states' mean features less the world's."""

    weights: jax.Array
    in_features: int = eqx.field(static=True)

    def __init__(self, weights: Any):
        self.weights = jnp.asarray(weights)
        self.in_features = int(self.weights.shape[0])

    def __call__(self, features: Any) -> jax.Array:
        return jnp.asarray(features, self.weights.dtype) @ self.weights

    def spec(self) -> dict[str, Any]:
        return {"class": "ToyReward", "in_features": self.in_features}

    @classmethod
    def from_spec(cls, spec: dict[str, Any], dtype: Any) -> ToyReward:
        return cls(jnp.zeros(int(spec["in_features"]), dtype))


def toy_configs(*, seed: int = 0) -> dict[str, Any]:
    return {"toy": ToyConfig(seed=seed)}


def toy_fit(problem, configs, *, checkpoint_dir=None, progress=None):
    features = problem.features
    flat = np.asarray(features, np.float64).reshape(-1, np.shape(features)[-1])
    states = np.asarray(problem.demos.states)[np.asarray(problem.demos.mask, bool)]
    weights = flat[states].mean(axis=0) - flat.mean(axis=0)
    weights = weights * (1.0 - configs["toy"].shrink)
    passes = configs["toy"].passes
    summary = FitSummary(objective=0.0, iterations=passes, converged=passes >= 5, stopped_early=False)
    return ToyReward(jnp.asarray(weights, jnp.float32)), summary


def toy_note(summary: FitSummary, model: Any) -> str | None:
    return None if summary.converged else f"the toy stopped after {summary.iterations} passes (raise --iterations)"


def toy_options(configs: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    toy = configs["toy"]
    changes = {field: given[dest] for field, dest in (("passes", "iterations"), ("shrink", "toy_shrink")) if given[dest] is not None}
    return {"toy": dataclasses.replace(toy, **changes)}


TOY = MethodEntry(
    "toy", "Toy", (ToyConfig,), toy_configs, toy_fit, (ToyReward,), ("toy", "passes"),
    description="toy (a test)", iterations_unit="passes", convergence_note=toy_note,
    options=(Option("toy_shrink", "--toy-shrink", "shrink the weights by this fraction", {"type": float},
                    lambda configs: configs["toy"].shrink),),
    apply_options=toy_options,
)


@pytest.fixture
def toy():
    register(TOY)
    try:
        yield TOY
    finally:
        unregister("toy")
    assert "toy" not in registered()


# --- the tests -------------------------------------------------------------------------------------------

# test_cli_inputs' SMALL world and N (and test_protocol's): their compiled demonstration sampler serves.
SMALL = ["--env", "objectworld", "--seed", "1", "--size", "8", "--features", "continuous", "--demos", "4"]


def test_builtins_are_registered_in_the_papers_order():
    assert registered()[:4] == methods.METHODS == ("deepirl", "maxent", "gpirl", "npbfirl")
    assert [get_method(m).label for m in methods.METHODS] == ["DeepIRL", "MaxEnt", "GPIRL", "NPB-FIRL"]
    assert [m for m in methods.METHODS if get_method(m).binary_features] == ["npbfirl"]
    assert [m for m in methods.METHODS if get_method(m).single_thread_training] == ["deepirl"]
    with pytest.raises(InputError, match="already registered"):
        register(get_method("maxent"))
    with pytest.raises(InputError, match="built-in"):
        unregister("deepirl")
    with pytest.raises(InputError, match="needs spec"):
        register(MethodEntry("bad", "Bad", (ToyConfig,), toy_configs, toy_fit, (dict,), ("toy", "passes")))
    assert "bad" not in registered()
    clash = (Option("lr", "--learning-rate", "another spelling of deepirl's --lr"),)
    with pytest.raises(InputError, match="--learning-rate \\(dest lr\\) of 'bad' clashes with --lr"):
        register(MethodEntry("bad", "Bad", (ToyConfig,), toy_configs, toy_fit, (ToyReward,), ("toy", "passes"), options=clash))
    assert "bad" not in registered()


def test_a_registered_method_trains_saves_and_predicts(toy, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", *SMALL, "--algo", "toy", "--iterations", "3", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "deepirl train: toy: passes=3 seed=1" in captured.err
    assert "WARNING: the toy stopped after 3 passes (raise --iterations)" in captured.out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["config"]["algo"] == "toy" and metrics["config"]["toy"] == {"passes": 3, "seed": 1, "shrink": 0.0}
    assert metrics["fit"] == {
        "objective": 0.0, "iterations": 3, "converged": False, "stopped_early": False, "unconverged_iterations": None,
    } and not metrics["converged"]
    assert len(metrics["evd_transfer_all"]) == 4 and metrics["evd_train"] >= 0

    # The saved model is described by its spec() and rebuilt by from_spec().
    info = read_model_info(out / "model")
    assert info["model"] == {"class": "ToyReward", "in_features": 2 * 2} and info["metadata"]["algo"] == "toy"
    model = load_model(out / "model")
    assert isinstance(model, ToyReward)

    # deepirl predict on the saved model, with the training world's features.
    features = np.load(out / "world.npz")["features_continuous"]
    np.save(tmp_path / "features.npy", features)
    assert main(["predict", "--model", str(out / "model"), "--features", str(tmp_path / "features.npy"),
                 "--out", str(tmp_path / "reward.npy")]) == 0
    reward = np.load(tmp_path / "reward.npy")
    assert reward.shape == features.shape[:-1]
    np.testing.assert_array_equal(reward, np.asarray(model(features)))

    # The registry entry says which options apply: the deep trainer's are refused.
    assert main(["train", *SMALL, "--algo", "toy", "--lr", "0.1", "--out", str(tmp_path / "other")]) != 0
    assert "--lr applies to --algo deepirl only" in capsys.readouterr().err
    # Its own option applies to it alone, and changes its fit.
    assert main(["train", *SMALL, "--algo", "deepirl", "--toy-shrink", "0.5", "--out", str(tmp_path / "other")]) != 0
    assert "--toy-shrink applies to --algo toy only" in capsys.readouterr().err
    shrunk = tmp_path / "shrunk"
    assert main(["train", *SMALL, "--algo", "toy", "--iterations", "3", "--toy-shrink", "0.5", "--out", str(shrunk)]) == 0
    capsys.readouterr()
    assert json.loads((shrunk / "metrics.json").read_text())["config"]["toy"]["shrink"] == 0.5
    np.testing.assert_allclose(np.asarray(load_model(shrunk / "model").weights), 0.5 * np.asarray(model.weights), rtol=1e-6)
    # Its --iterations default and unit are in the help, read from its configs.
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "toy 7 (passes)" in help_text and "toy (a test)" in help_text
    assert "toy only: --toy-shrink TOY_SHRINK shrink the weights by this fraction; default: 0" in help_text


# 8x8 worlds, one run, N = 4 (the train test's N: its sampler serves): two toy cells (continuous and
# discrete features).
TINY = Profile("tiny", runs=1, demos=(4,), colours=(2,), world=(("size", 8),), changes=("8x8 worlds: a test profile",))


def test_a_registered_method_joins_a_reproduce_sweep(toy, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(reproduce_command, "QUICK", TINY)
    args = ["reproduce", "objectworld-demos", "--quick", "--methods", "toy", "--out", str(tmp_path)]
    assert main(args) == 0
    assert "2 cells (objectworld-demos, tiny profile): 0 already done, 2 computed, 0 failed" in capsys.readouterr().out
    with open(tmp_path / "results.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert {(row["method"], row["features"]) for row in rows} == {("toy", "continuous"), ("toy", "discrete")}
    assert len(rows) == 2 * 5  # the training world and 4 transfer worlds per cell
    assert "Toy" in (tmp_path / "report.md").read_text()
    assert main(args) == 0  # again: nothing recomputed
    assert "2 already done, 0 computed" in capsys.readouterr().out
