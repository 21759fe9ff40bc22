"""`deepirl train`, `deepirl predict` and `deepirl evaluate`, end to end on a small world."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.image import imread

from deepirl.paper.benchmarks import make
from deepirl.cli import main
from deepirl.metrics import score_reward
from deepirl.paper.protocol import sample_expert_demonstrations, transfer_seeds
from deepirl.saved import load_model, predict, read_model_info
from deepirl.sampling import demonstration_key

# Seed 1 at size 8 has positive and negative cells (seed 0's 8x8 reward is all zero), so the
# correlation is defined and the EVD can be non-zero.
SEED = 1
SMALL = ["--env", "objectworld", "--seed", str(SEED), "--size", "8"]
TRAIN = ["train", *SMALL, "--features", "continuous", "--demos", "8", "--iterations", "30", "--hidden", "8", "8"]
#: The base of the tests of one option each: the fixture's fit, so that their runs share its compiled
#: programs (the sampler of its 8 demonstrations, its step of 30 iterations on an 8 8 network).
BASE = TRAIN
METRIC_KEYS = {
    "evd_train", "evd_transfer", "evd_transfer_all", "log_likelihood", "log_likelihood_mean",
    "reward_correlation", "seconds", "seconds_total", "train_scores", "transfer_seeds", "transfer_scores",
    "fit", "converged", "convergence", "warnings", "config",
}


def config_only(err):
    """True when a train run's stderr is its effective configuration and nothing else."""
    lines = err.strip().splitlines()
    return bool(lines) and lines[0].startswith("deepirl train: run: ") and all(
        line.startswith("deepirl train: ") for line in lines
    )


def run(args, capsys):
    status = main([str(a) for a in args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(TRAIN + ["--out", str(out)]) == 0
    return out


def test_train_writes_every_file(trained):
    assert {p.name for p in trained.iterdir()} >= {"metrics.json", "model", "world.npz", "demos.npz", "reward.png", "checkpoint"}
    metrics = json.loads((trained / "metrics.json").read_text())
    assert set(metrics) == METRIC_KEYS
    assert len(metrics["evd_transfer_all"]) == 4
    assert metrics["evd_transfer"] == pytest.approx(np.mean(metrics["evd_transfer_all"]))
    assert metrics["transfer_seeds"] == list(transfer_seeds(SEED + 1))
    assert metrics["evd_train"] == metrics["train_scores"]["evd"] >= 0
    assert -1 <= metrics["reward_correlation"] <= 1
    assert metrics["log_likelihood"] < 0 and metrics["seconds"] > 0
    assert metrics["fit"]["iterations"] == 30
    config = metrics["config"]
    assert config["env"] == "objectworld" and config["world"]["size"] == 8 and config["features"] == "continuous"
    assert config["algo"] == "deepirl" and config["demos"] == 8 and config["seed"] == SEED
    assert config["model"]["hidden"] == [8, 8] and config["train"]["iterations"] == 30 and config["train"]["seed"] == SEED
    assert config["optimiser"] == {"name": "adagrad", "learning_rate": 0.3, "weight_decay": 0.003, "input_penalty": 0.1}
    assert config["model"]["feature_transform"] == "log1p" and config["model"]["standardise"]
    image = imread(trained / "reward.png")
    assert image.ndim == 3 and image.shape[1] > image.shape[0]  # two panels side by side


def test_train_outputs_rebuild_the_run(trained, tmp_path, capsys):
    # world.npz is what `deepirl world` writes for the same world.
    assert run(["world", *SMALL, "--out", tmp_path], capsys)[0] == 0
    with np.load(trained / "world.npz") as ours, np.load(tmp_path / "world.npz") as theirs:
        assert set(ours) == set(theirs)
        for name in ours:
            np.testing.assert_array_equal(ours[name], theirs[name])
    world = make("objectworld", seed=SEED, size=8)
    demos = sample_expert_demonstrations(world, 8, key=demonstration_key(SEED))
    with np.load(trained / "demos.npz") as stored:
        assert set(stored) == {"states", "actions", "mask"}
        np.testing.assert_array_equal(stored["states"], np.asarray(demos.states))
        np.testing.assert_array_equal(stored["actions"], np.asarray(demos.actions))
        np.testing.assert_array_equal(stored["mask"], np.asarray(demos.mask))
    # The saved model reproduces the reported training score.
    model = load_model(trained / "model")
    metrics = json.loads((trained / "metrics.json").read_text())
    scores = score_reward(world.mdp, world.true_reward, predict(model, world.features("continuous")))
    assert float(scores.evd) == pytest.approx(metrics["evd_train"], abs=1e-6)
    assert read_model_info(trained / "model")["metadata"] == metrics["config"]


def test_train_prints_a_summary(tmp_path, capsys):
    # BASE, the fit that the option tests below vary: their runs share its compiled programs.
    status, out, err = run([*BASE, "--out", tmp_path], capsys)
    assert status == 0 and config_only(err), err
    assert "EVD train" in out and "transfer" in out and str(tmp_path / "reward.png") in out


def test_train_layer_decay(tmp_path, capsys):
    status, _, err = run([*BASE, "--layer-decay", "1", "1", "0.1", "--out", tmp_path / "ok"], capsys)
    assert status == 0, err
    assert "weight_decay=0.003 input_penalty=0.1 layer_decay=1,1,0.1" in err
    optimiser = json.loads((tmp_path / "ok" / "metrics.json").read_text())["config"]["optimiser"]
    assert optimiser["layer_decay"] == [1.0, 1.0, 0.1]
    status, _, err = run([*BASE, "--layer-decay", "1", "0.1", "--out", tmp_path / "bad"], capsys)
    assert status != 0 and "layer_decay has 2 values" in err and "has 3 weight arrays" in err, err


def test_train_input_penalty_warmup(tmp_path, capsys):
    status, _, err = run([*BASE, "--input-penalty-warmup", "100", "--out", tmp_path / "ok"], capsys)
    assert status == 0, err
    assert "input_penalty_warmup=100" in err
    optimiser = json.loads((tmp_path / "ok" / "metrics.json").read_text())["config"]["optimiser"]
    assert optimiser["input_penalty_warmup"] == 100
    status, _, err = run([*BASE, "--input-penalty-warmup", "-5", "--out", tmp_path / "bad"], capsys)
    assert status != 0 and "input_penalty_warmup must be at least 0, got -5" in err, err
    status, _, err = run([*BASE, "--input-penalty-warmup", "0", "100", "--out", tmp_path / "both"], capsys)
    assert status == 0, err
    assert "input_penalty_warmup=0,100" in err
    optimiser = json.loads((tmp_path / "both" / "metrics.json").read_text())["config"]["optimiser"]
    assert optimiser["input_penalty_warmup"] == [0, 100]


@pytest.mark.parametrize("colours, steps", [(2, 8), (4, 1)])
def test_train_warps_by_the_worlds_feature_depth(tmp_path, capsys, colours, steps):
    # Objectworld's continuous features are 2C distances: 4 take 8 steps each, 8 or more one.
    # 16 demonstrations: the warp is the default from N = 16. The fit is BASE's otherwise, so the 8-step
    # warp of C = 2 compiles the step that test_train_input_warp's --input-warp 8 runs.
    status, _, err = run(["train", *SMALL, "--colours", colours, "--features", "continuous", "--demos", "16",
                          "--iterations", "30", "--hidden", "8", "8", "--out", tmp_path], capsys)
    assert status == 0, err
    assert json.loads((tmp_path / "metrics.json").read_text())["config"]["model"]["input_warp"] == steps


def test_train_input_warp(tmp_path, capsys):
    # With BASE's 8 demonstrations the default is no warp (0): the 8 steps are the option's.
    status, _, err = run([*BASE, "--input-warp", "8", "--out", tmp_path / "ok"], capsys)
    assert status == 0, err
    assert json.loads((tmp_path / "ok" / "metrics.json").read_text())["config"]["model"]["input_warp"] == 8
    status, _, err = run([*BASE, "--model", "conv", "--input-warp", "2", "--out", tmp_path / "bad"], capsys)
    assert status != 0 and "input_warp applies to standardised features of kind 'mlp' or 'linear'" in err, err


def test_train_maxent(tmp_path, capsys):
    status, out, err = run(["train", *SMALL, "--features", "continuous", "--algo", "maxent", "--demos", "8",
                            "--iterations", "20", "--out", tmp_path], capsys)
    assert status == 0 and config_only(err), err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["config"]["algo"] == "maxent" and metrics["config"]["maxent"]["max_iterations"] == 20
    assert 0 < metrics["fit"]["iterations"] <= 20
    assert read_model_info(tmp_path / "model")["model"] == {
        "class": "LinearMaxEntResult", "in_features": 4, "constant_feature": True,
    }


@pytest.mark.parametrize("features,warped", [("discrete", False), ("continuous", True)])
def test_train_gpirl_and_reload_its_model(tmp_path, capsys, features, warped):
    # N = 32: test_gpirl's 8x8 Objectworld fits' N (the iteration cap is traced), so the compiled L-BFGS
    # runs (jit(_run), ~11-15 s each feature kind) are theirs.
    status, out, err = run(["train", *SMALL, "--features", features, "--algo", "gpirl", "--demos", "32",
                            "--iterations", "15", "--out", tmp_path], capsys)
    assert status == 0 and config_only(err), err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["config"]["algo"] == "gpirl" and metrics["config"]["gpirl"]["warp"] is warped
    info = read_model_info(tmp_path / "model")["model"]
    assert info["class"] == "GPIRLResult" and info["warped"] is warped
    # The reloaded GP scores exactly what the command scored with the model in memory.
    train_world = make("objectworld", seed=SEED, size=8)
    reloaded = predict(load_model(tmp_path / "model"), train_world.features(features))
    scores = score_reward(train_world.mdp, train_world.true_reward, reloaded)
    assert float(scores.evd) == pytest.approx(metrics["evd_train"], abs=1e-6)
    # It transfers to another world (discrete depth depends on the size: keep it) and reloads to the
    # same predictions bit for bit.
    world = make("objectworld", seed=5, size=8)
    reward = predict(load_model(tmp_path / "model"), world.features(features))
    assert reward.shape == (8, 8) and np.all(np.isfinite(reward))
    again = predict(load_model(tmp_path / "model"), world.features(features))
    np.testing.assert_array_equal(reward, again)


def test_predict_on_another_size_and_layout(trained, tmp_path, capsys):
    features = np.asarray(make("objectworld", seed=5, size=11).features("continuous"))
    np.save(tmp_path / "f.npy", features)
    status, out, err = run(["predict", "--model", trained / "model", "--features", tmp_path / "f.npy",
                            "--out", tmp_path / "r.npy"], capsys)
    assert status == 0 and err == "" and "(11, 11)" in out
    reward = np.load(tmp_path / "r.npy")
    np.testing.assert_array_equal(reward, predict(load_model(trained / "model"), features))
    np.save(tmp_path / "flat.npy", features.reshape(121, -1))
    assert run(["predict", "--model", trained / "model", "--features", tmp_path / "flat.npy",
                "--out", tmp_path / "flat_r.npy"], capsys)[0] == 0
    np.testing.assert_allclose(np.load(tmp_path / "flat_r.npy"), reward.reshape(-1), rtol=1e-5, atol=1e-6)


def test_evaluate(trained, tmp_path, capsys):
    metrics = json.loads((trained / "metrics.json").read_text())
    # On the training world (feature kind taken from the model) it repeats train's scores.
    status, out, err = run(["evaluate", "--model", trained / "model", *SMALL, "--out", tmp_path / "m.json"], capsys)
    assert status == 0 and err == ""
    assert "EVD" in out and "misprediction" in out and "correlation" in out
    scores = json.loads((tmp_path / "m.json").read_text())
    assert scores["features"] == "continuous"
    for name, value in metrics["train_scores"].items():
        assert scores[name] == pytest.approx(value, abs=1e-6), name
    # Any other world, here of another size (test_predict_on_another_size_and_layout's, so its world
    # build is compiled once).
    status, out, _ = run(["evaluate", "--model", trained / "model", "--env", "objectworld", "--seed", "4",
                          "--size", "11", "--features", "continuous"], capsys)
    assert status == 0 and "(11x11)" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", *SMALL, "--features", "continuous", "--demos", "0"], "argument --demos: must be a positive integer, got 0"),
        (["train", *SMALL, "--features", "continuous", "--demos", "4", "--bogus"], "unrecognized arguments: --bogus"),
        (["train", *SMALL, "--features", "colour", "--demos", "4"], "no feature kind 'colour'; kinds: continuous"),
        (["train", *SMALL, "--features", "raw", "--demos", "4", "--algo", "maxent", "--hidden", "4"],
         "--hidden applies to --algo deepirl only"),
        (["train", *SMALL, "--features", "raw", "--demos", "4", "--optimiser", "nope"], "unknown optimiser 'nope'"),
        (["train", *SMALL, "--features", "continuous", "--demos", "4", "--no-standardise", "--feature-transform", "log1p"],
         "feature_transform 'log1p' is part of standardisation: needs standardise=True"),
        (["train", "--env", "binaryworld", "--seed", "0", "--colours", "3", "--features", "raw", "--demos", "4"],
         "--colours does not apply to binaryworld"),
        (["evaluate", "--model", "{tmp}/none", *SMALL], "no saved model at {tmp}/none"),
        (["predict", "--model", "{tmp}/none", "--features", "{tmp}/f.npy", "--out", "{tmp}/r.npy"], "no saved model at {tmp}/none"),
        (["predict", "--model", "{model}", "--features", "{tmp}/deep.npy", "--out", "{tmp}/r.npy"],
         "expects features [H, W, 4] or [S, 4], got shape (3, 3, 5)"),
        (["predict", "--model", "{model}", "--features", "{tmp}/absent.npy", "--out", "{tmp}/r.npy"],
         "No such file or directory"),
        (["reproduce", "figure-9", "--out", "{tmp}/out"], "unknown preset 'figure-9'"),
        (["reproduce", "distractors", "--out", "{tmp}/out", "--address", "auto"], "--address applies to --executor ray only"),
        (["reproduce", "distractors", "--out", "{tmp}/out", "--methods", "deepirl", "svm"], "svm"),
    ],
)
def test_user_errors_are_one_line(trained, tmp_path, capsys, args, message):
    np.save(tmp_path / "deep.npy", np.zeros((3, 3, 5)))
    fill = {"tmp": tmp_path, "model": trained / "model"}
    args = [a.format(**fill) for a in args] + (["--out", str(tmp_path / "out")] if args[0] == "train" else [])
    status, out, err = run(args, capsys)
    assert status != 0
    assert message.format(**fill) in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing was written before the mistake was found
