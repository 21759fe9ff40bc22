"""Bad input to the command line: one line naming what is wrong; a bug keeps its traceback.

Feature files and model directories (`deepirl predict`, `deepirl evaluate`), the output directory
of `deepirl train` (resume, refuse, --overwrite), `deepirl world` over other files, the defaults
`--help` shows, and convergence in the summary. Models are saved directly (no training) where the
test is about reading them; the train runs are 8x8, N = 4, 5 iterations.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import warnings
import zipfile

import jax
import numpy as np
import pytest

import deepirl.saved
from deepirl.cli import main
from deepirl.cli.files import load_array
from deepirl.cli.reporting import reported_warnings
from deepirl.cli.train import _config_lines, convergence_warning
from deepirl.cli.train_defaults import _over_demos
from deepirl.errors import DeepIRLWarning, InputError
from deepirl.methods import FitSummary
from deepirl.rewards import LinearReward
from deepirl.saved import load_model, predict, save_model
from deepirl.paper.recommended import recommended_configs
from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig

DEPTH = 4  # objectworld's continuous features with C = 2 colours


def run(args, capsys):
    status = main([str(a) for a in args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def one_line(err):
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("model")
    metadata = {"env": "objectworld", "features": "continuous"}
    save_model(LinearReward(DEPTH, key=jax.random.key(0)), directory, metadata=metadata)
    return directory


def _features(shape, seed=0):
    return np.random.default_rng(seed).normal(size=shape).astype(np.float32)


# --- deepirl predict: feature files ----------------------------------------------------------------


def _write_bad_files(tmp):
    """Every kind of bad feature file, by name."""
    nan_map = _features((3, 4, DEPTH))
    nan_map[1, 2, 3] = np.nan
    np.save(tmp / "nan_map.npy", nan_map)
    inf_states = _features((12, DEPTH))
    inf_states[5, 0] = -np.inf
    np.save(tmp / "inf_states.npy", inf_states)
    np.save(tmp / "strings.npy", np.full((3, 3, DEPTH), "a"))
    np.save(tmp / "complex.npy", np.ones((3, 3, DEPTH), complex))
    np.save(tmp / "objects.npy", np.array([[1, 2, 3, 4]], dtype=object), allow_pickle=True)
    np.save(tmp / "deep.npy", np.zeros((3, 3, 5), np.float32))
    np.save(tmp / "flat.npy", np.zeros(7, np.float32))
    np.save(tmp / "no_states.npy", np.zeros((0, DEPTH), np.float32))
    np.save(tmp / "huge.npy", np.full((2, 2, DEPTH), 1e39))
    (tmp / "text.npy").write_text("0.1 0.2 0.3 0.4\n")
    (tmp / "empty.npy").write_bytes(b"")
    whole = (tmp / "nan_map.npy").read_bytes()
    (tmp / "truncated.npy").write_bytes(whole[: len(whole) - 20])
    np.savez(tmp / "two.npz", a=_features((3, 3, DEPTH)), b=_features((3, 3, DEPTH)))
    archive = (tmp / "two.npz").read_bytes()
    (tmp / "truncated.npz").write_bytes(archive[: len(archive) // 2])
    np.savez(tmp / "none.npz")
    with open(tmp / "npy_named.npz", "wb") as file:  # an .npy under an .npz name (np.save(path) would add .npy)
        np.save(file, _features((3, 3, DEPTH)))


@pytest.mark.parametrize(
    "features, message",
    [
        ("nan_map.npy", "nan_map.npy: features are not finite at row 1, col 2, channel 3 (nan)"),
        ("inf_states.npy", "inf_states.npy: features are not finite at state 5, channel 0 (-inf)"),
        ("strings.npy", "strings.npy: features must be real numbers, got dtype <U1"),
        ("complex.npy", "complex.npy: features must be real numbers, got dtype complex128"),
        ("objects.npy", "objects.npy is not a readable .npy or .npz file: not .npy/.npz numbers"),
        ("text.npy", "text.npy is not a readable .npy or .npz file: not .npy/.npz numbers"),
        ("empty.npy", "empty.npy is not a readable .npy or .npz file: empty or truncated"),
        ("truncated.npy", "truncated.npy is not a readable .npy or .npz file: Failed to read all data"),
        ("truncated.npz", "truncated.npz is not a readable .npy or .npz file: a damaged .npz archive"),
        ("deep.npy", "deep.npy: the model expects features [H, W, 4] or [S, 4], got shape (3, 3, 5): depth 5, the model's is 4"),
        ("flat.npy", "flat.npy: the model expects features [H, W, 4] or [S, 4], got shape (7,)"),
        ("no_states.npy", "no_states.npy: no states (shape (0, 4))"),
        ("huge.npy", "huge.npy: features overflow float32 at row 0, col 0, channel 0 (1e+39)"),
        ("two.npz", "two.npz holds 2 arrays (a, b); choose one as {tmp}/two.npz:KEY"),
        ("two.npz:c", "two.npz has no array 'c'; its arrays: a, b"),
        ("none.npz", "none.npz is an .npz archive without arrays"),
        ("npy_named.npz:a", "npy_named.npz holds one .npy array, not an .npz archive: drop :a"),
        ("absent.npy", "No such file or directory"),
    ],
)
def test_bad_feature_files_are_one_line(model_dir, tmp_path, capsys, features, message):
    _write_bad_files(tmp_path)
    status, out, err = run(["predict", "--model", model_dir, "--features", tmp_path / features,
                            "--out", tmp_path / "r.npy"], capsys)
    assert status == 1 and one_line(err), err
    assert message.format(tmp=tmp_path) in err
    assert not (tmp_path / "r.npy").exists()  # no NaN (or anything else) was written


def test_npz_features_one_array_or_a_named_key(model_dir, tmp_path, capsys):
    model = load_model(model_dir)
    a, b = _features((3, 3, DEPTH), 1), _features((5, DEPTH), 2)
    np.savez(tmp_path / "one.npz", only=a)
    np.savez(tmp_path / "two.npz", a=a, b=b)
    status, out, err = run(["predict", "--model", model_dir, "--features", tmp_path / "one.npz",
                            "--out", tmp_path / "one.npy"], capsys)
    assert status == 0 and err == "" and "(3, 3)" in out
    np.testing.assert_array_equal(np.load(tmp_path / "one.npy"), predict(model, a))
    status, out, err = run(["predict", "--model", model_dir, "--features", f"{tmp_path / 'two.npz'}:b",
                            "--out", tmp_path / "b.npy"], capsys)
    assert status == 0 and err == "" and "(5,)" in out
    np.testing.assert_array_equal(np.load(tmp_path / "b.npy"), predict(model, b))


def test_integer_features_are_converted_and_said_once(model_dir, tmp_path, capsys):
    counts = np.arange(3 * 3 * DEPTH).reshape(3, 3, DEPTH) % 2
    np.save(tmp_path / "counts.npy", counts)
    status, out, err = run(["predict", "--model", model_dir, "--features", tmp_path / "counts.npy",
                            "--out", tmp_path / "r.npy"], capsys)
    assert status == 0
    assert err.strip().splitlines() == [f"deepirl: warning: {tmp_path / 'counts.npy'}: int64 features converted to float32, the model's dtype"]
    np.testing.assert_array_equal(np.load(tmp_path / "r.npy"), predict(load_model(model_dir), counts.astype(np.float32)))


def test_predict_writes_exactly_the_named_file_and_says_it_replaced_one(model_dir, tmp_path, capsys):
    np.save(tmp_path / "f.npy", _features((3, 3, DEPTH)))
    args = ["predict", "--model", model_dir, "--features", tmp_path / "f.npy", "--out", tmp_path / "reward"]
    status, out, _ = run(args, capsys)
    assert status == 0 and "replaced" not in out
    assert (tmp_path / "reward").is_file() and not (tmp_path / "reward.npy").exists()  # np.save would add .npy
    status, out, _ = run(args, capsys)
    assert status == 0 and "(replaced the earlier file)" in out


# --- model directories (predict and evaluate) ----------------------------------------------------------


def _damaged_model(model_dir, tmp_path, damage):
    copy = tmp_path / "m"
    shutil.copytree(model_dir, copy)
    damage(copy)
    return copy


def _set_field(name, value):
    def damage(directory):
        record = json.loads((directory / "model.json").read_text())
        record[name] = value
        (directory / "model.json").write_text(json.dumps(record))
    return damage


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda d: (d / "weights.eqx").write_bytes((d / "weights.eqx").read_bytes()[:10]), "m/weights.eqx does not match"),
        (lambda d: (d / "weights.eqx").unlink(), "m/weights.eqx is missing"),
        (lambda d: (d / "model.json").write_text('{"format": "deepirl-model", "vers'), "m/model.json is not valid JSON"),
        (lambda d: (d / "model.json").write_bytes(b"\x89PNG\r\n\x1a\n\x00"), "m/model.json is not a text file"),
        (lambda d: (d / "model.json").write_text("[1, 2]"), "m/model.json is not a deepirl model description"),
        (_set_field("model", {"class": "LinearReward", "in_features": "four"}), "m/model.json has an invalid model description"),
        (_set_field("dtype", "float99"), "m/model.json has an invalid model description"),
        (_set_field("version", 99), "m/model.json has format version 99"),
        (lambda d: shutil.rmtree(d), "no saved model at {tmp}/m: not a directory"),
    ],
)
@pytest.mark.parametrize("command", ["predict", "evaluate"])
def test_damaged_model_directories_are_one_line(model_dir, tmp_path, capsys, command, damage, message):
    model = _damaged_model(model_dir, tmp_path, damage)
    np.save(tmp_path / "f.npy", _features((3, 3, DEPTH)))
    rest = {
        "predict": ["--features", tmp_path / "f.npy", "--out", tmp_path / "r.npy"],
        "evaluate": ["--env", "objectworld", "--seed", "1", "--size", "4"],
    }[command]
    status, out, err = run([command, "--model", model, *rest], capsys)
    assert status == 1 and one_line(err), err
    assert message.format(tmp=tmp_path) in err


def test_evaluate_on_a_world_without_the_model_features(model_dir, tmp_path, capsys):
    status, _, err = run(["evaluate", "--model", model_dir, "--env", "binaryworld", "--seed", "0", "--size", "4"], capsys)
    assert status == 1 and one_line(err)
    assert "was trained on 'continuous' features of objectworld, which binaryworld does not have" in err
    # Another colour count changes the depth: both depths and the world are named.
    status, _, err = run(["evaluate", "--model", model_dir, "--env", "objectworld", "--seed", "0", "--size", "4",
                          "--colours", "3"], capsys)
    assert status == 1 and one_line(err)
    assert "objectworld seed 0 'continuous' features: " in err and "depth 6, the model's is 4" in err


def test_evaluate_says_which_kind_it_uses_without_metadata(tmp_path, capsys):
    save_model(LinearReward(DEPTH, key=jax.random.key(0)), tmp_path / "m", metadata=None)
    status, out, err = run(["evaluate", "--model", tmp_path / "m", "--env", "objectworld", "--seed", "0", "--size", "4",
                            "--features", "continuous", "--out", tmp_path / "s.json"], capsys)
    assert status == 0 and err == "" and json.loads((tmp_path / "s.json").read_text())["features"] == "continuous"
    status, out, err = run(["evaluate", "--model", tmp_path / "m", "--env", "binaryworld", "--seed", "0", "--size", "4",
                            "--out", tmp_path / "s.json"], capsys)
    # No kind recorded: the world's default is used, and named.
    assert "records no feature kind; using binaryworld's default 'neighbourhood'" in err
    assert status == 1 and "depth 9, the model's is 4" in err


# --- bugs against bad input ----------------------------------------------------------------------


def test_an_internal_bug_keeps_its_traceback(model_dir, tmp_path, monkeypatch):
    np.save(tmp_path / "f.npy", _features((3, 3, DEPTH)))
    args = ["predict", "--model", str(model_dir), "--features", str(tmp_path / "f.npy"), "--out", str(tmp_path / "r.npy")]
    for bug in (KeyError("weights"), ValueError("operands could not be broadcast")):
        def broken(*_, error=bug, **__):
            raise error
        monkeypatch.setattr(deepirl.saved, "predict", broken)
        with pytest.raises(type(bug)):  # not turned into "deepirl: error: ..." and exit 1
            main(args)


def test_input_errors_are_exactly_one_line_and_exit_1(model_dir, tmp_path, monkeypatch, capsys):
    def refuse(*_, **__):
        raise InputError("features.npy: not finite at row 0, col 0, channel 0 (nan)")

    monkeypatch.setattr(deepirl.saved, "predict", refuse)
    np.save(tmp_path / "f.npy", _features((3, 3, DEPTH)))
    status, out, err = run(["predict", "--model", model_dir, "--features", tmp_path / "f.npy",
                            "--out", tmp_path / "r.npy"], capsys)
    assert status == 1 and out == ""
    assert err == "deepirl: error: features.npy: not finite at row 0, col 0, channel 0 (nan)\n"


def test_bad_thread_counts_are_one_line(model_dir, tmp_path, capsys):
    status, _, err = run(["predict", "--model", model_dir, "--features", tmp_path / "f.npy", "--out",
                          tmp_path / "r.npy", "--cpu-threads", "none"], capsys)
    assert status == 2 and one_line(err) and "--cpu-threads" in err


def test_each_distinct_warning_is_printed_once(capsys):
    with reported_warnings() as lines:
        for _ in range(3):
            warnings.warn("soft value iteration did not converge within 10 sweeps", DeepIRLWarning)
        warnings.warn("state visitation did not converge", DeepIRLWarning)
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "deepirl: warning: soft value iteration did not converge within 10 sweeps (3 times)",
        "deepirl: warning: state visitation did not converge",
    ]
    assert lines == [line.removeprefix("deepirl: warning: ") for line in err.splitlines()]


# --- --help shows the defaults that are used --------------------------------------------------------


def test_defaults_by_demonstration_count_are_found_exactly():
    steps = lambda n: 1 if n < 100 else (2 if n < 300 else 3)  # noqa: E731
    assert _over_demos(steps) == "1 (2 from N = 100, 3 from N = 300)"
    assert _over_demos(lambda n: 0.5) == "0.5"


def test_train_help_shows_the_recommended_defaults(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    continuous, discrete = recommended_configs("continuous", 1), recommended_configs("discrete", 1)
    assert (
        f"deepirl {continuous[2].iterations} for continuous, {discrete[2].iterations} for discrete, "
        f"{TrainConfig().iterations} otherwise" in text
    )
    many = recommended_configs("continuous", 128)[1].weight_decay  # the recommendation changes at N = 128
    assert f"default: {continuous[1].weight_decay:g} ({many:g} from N = 128) for continuous" in text
    assert f"{OptimiserConfig().weight_decay:g} otherwise" in text
    assert f"log1p for continuous, {ModelConfig().feature_transform} otherwise" in text
    assert "--max-iter" in text and "--overwrite" in text


# --- deepirl train: the output directory ----------------------------------------------------------------

SMALL = ["--env", "objectworld", "--seed", "1", "--size", "8", "--features", "continuous", "--demos", "4"]
DEEP = ["train", *SMALL, "--iterations", "5", "--hidden", "4"]
MAXENT = ["train", *SMALL, "--algo", "maxent", "--iterations", "5"]


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("complete")  # exists and is empty: fine
    assert main([*DEEP, "--out", str(out)]) == 0
    return out


def _snapshot(directory):
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_train_writes_its_configuration_first_and_converged(complete_run):
    manifest = json.loads((complete_run / "run.json").read_text())
    metrics = json.loads((complete_run / "metrics.json").read_text())
    assert manifest["format"] == "deepirl-run" and manifest["config"] == metrics["config"]
    assert metrics["converged"] is True and metrics["convergence"] is None and metrics["warnings"] == []


def test_train_config_lines_name_every_field(capsys):
    run_config = {
        "env": "objectworld", "world": {"size": 8}, "features": "continuous", "algo": "deepirl", "demos": 4,
        "expert": "soft", "seed": 1, "model": dataclasses.asdict(ModelConfig()),
        "optimiser": dataclasses.asdict(OptimiserConfig()), "train": dataclasses.asdict(TrainConfig()),
    }
    lines = _config_lines(run_config)
    assert lines[0] == "run: env=objectworld seed=1 features=continuous algo=deepirl demos=4 expert=soft"
    for name, config in (("model", ModelConfig()), ("optimiser", OptimiserConfig()), ("train", TrainConfig())):
        (line,) = [line for line in lines if line.startswith(f"{name}: ")]
        assert [field.split("=")[0] for field in line.split()[1:]] == [f.name for f in dataclasses.fields(config)], line


def test_a_complete_run_is_not_trained_again(complete_run, capsys):
    before = _snapshot(complete_run)
    status, out, err = run([*DEEP, "--out", complete_run], capsys)
    assert status == 0 and one_line(err) and "already holds this run, complete; not training again" in err
    metrics = json.loads((complete_run / "metrics.json").read_text())
    assert f"EVD train {metrics['evd_train']:.3f}" in out
    assert _snapshot(complete_run) == before


@pytest.mark.parametrize(
    "args, difference",
    [
        (MAXENT, 'algo: "deepirl" there, "maxent" here'),
        ([*DEEP, "--seed", "2"], "seed: 1 there, 2 here"),
        ([*DEEP, "--demos", "5"], "demos: 4 there, 5 here"),
        ([*DEEP, "--lr", "0.05"], "optimiser.learning_rate: 0.3 there, 0.05 here"),
        ([*DEEP, "--size", "9"], "world.size: 8 there, 9 here"),
    ],
)
def test_a_different_run_is_refused_and_nothing_changes(complete_run, capsys, args, difference):
    before = _snapshot(complete_run)
    status, out, err = run([*args, "--out", complete_run], capsys)
    assert status == 1 and one_line(err), err
    assert "holds a different run (" in err and difference in err and "--overwrite" in err
    assert _snapshot(complete_run) == before


def test_unknown_files_and_damaged_records_are_refused(complete_run, tmp_path, capsys):
    cases = {
        "notes": (lambda d: (d / "notes.txt").write_text("mine"), "holds files deepirl train does not write (notes.txt)"),
        "model file": (lambda d: (shutil.rmtree(d / "model"), (d / "model").write_text("x")),
                       "model_file/model is not the directory deepirl train writes there"),
        "run.json": (lambda d: (d / "run.json").write_text("{"), "run.json is not valid JSON"),
        "foreign run.json": (lambda d: (d / "run.json").write_text("{}"), "run.json is not a deepirl run manifest"),
        "checkpoint": (lambda d: ((d / "metrics.json").unlink(), (d / "checkpoint" / "checkpoint.json").write_text("[")),
                       "checkpoint.json is not valid JSON"),
        "unknown config": (lambda d: [(d / name).unlink() for name in ("run.json", "metrics.json", "model/model.json")],
                           "whose configuration is unknown (no run.json)"),
    }
    for name, (damage, message) in cases.items():
        copy = tmp_path / name.replace(" ", "_")
        shutil.copytree(complete_run, copy)
        damage(copy)
        status, _, err = run([*DEEP, "--out", copy], capsys)
        assert status == 1 and one_line(err) and message in err, (name, err)


def test_an_earlier_run_without_a_manifest_is_compared_through_its_metrics(complete_run, tmp_path, capsys):
    copy = tmp_path / "old"
    shutil.copytree(complete_run, copy)
    (copy / "run.json").unlink()  # as deepirl wrote runs before run.json
    status, _, err = run([*DEEP, "--seed", "3", "--out", copy], capsys)
    assert status == 1 and "seed: 1 there, 3 here; train.seed: 1 there, 3 here; from " in err and "metrics.json" in err
    status, _, err = run([*DEEP, "--out", copy], capsys)
    assert status == 0 and "already holds this run" in err


def test_an_interrupted_run_resumes_from_its_checkpoint(complete_run, tmp_path, capsys):
    copy = tmp_path / "interrupted"
    shutil.copytree(complete_run, copy)
    (copy / "metrics.json").unlink()
    meta = copy / "checkpoint" / "checkpoint.json"
    record = json.loads(meta.read_text())
    record["history"] = {name: values[:2] for name, values in record["history"].items()}
    meta.write_text(json.dumps(record))
    status, out, err = run([*DEEP, "--out", copy], capsys)
    assert status == 0, err
    assert f"deepirl train: resuming from iteration 2 of 5 ({copy / 'checkpoint'})" in err.splitlines()
    assert json.loads((copy / "metrics.json").read_text())["fit"]["iterations"] == 5


def test_overwrite_replaces_the_earlier_run_and_keeps_other_files(complete_run, tmp_path, capsys):
    copy = tmp_path / "replaced"
    shutil.copytree(complete_run, copy)
    (copy / "notes.txt").write_text("mine")
    status, out, err = run([*MAXENT, "--out", copy, "--overwrite"], capsys)
    assert status == 0, err
    assert "--overwrite kept files deepirl train does not write: notes.txt" in err
    # The effective configuration, every field, on stderr before the work.
    (line,) = [line for line in err.splitlines() if line.startswith("deepirl train: maxent: ")]
    assert "max_iterations=5 " in line and line.count("=") == len(json.loads((copy / "run.json").read_text())["config"]["maxent"])
    assert (copy / "notes.txt").read_text() == "mine"
    assert not (copy / "checkpoint").exists()  # the deepirl run's checkpoint is gone, not left behind
    assert json.loads((copy / "run.json").read_text())["config"]["algo"] == "maxent"
    assert sorted(p.name for p in copy.iterdir()) == [
        "demos.npz", "metrics.json", "model", "notes.txt", "reward.png", "run.json", "world.npz",
    ]
    # An unfinished maxent run (no checkpoint) starts again, and says so.
    (copy / "metrics.json").unlink()
    (copy / "notes.txt").unlink()
    status, _, err = run([*MAXENT, "--out", copy], capsys)
    assert status == 0 and "holds an unfinished run of these settings without a checkpoint; starting it again" in err


# --- convergence in the summary -----------------------------------------------------------------------


def test_unconverged_solves_are_in_the_summary_and_metrics(tmp_path, capsys):
    status, out, err = run([*DEEP, "--max-iter", "2", "--out", tmp_path], capsys)
    assert status == 0, err
    assert "WARNING: the solves of 5 of 5 iterations did not converge (raise --max-iter" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["converged"] is False and "did not converge" in metrics["convergence"]
    assert metrics["fit"]["converged"] is False
    warned = [line for line in err.splitlines() if line.startswith("deepirl: warning:")]
    assert len(warned) == len(set(warned))  # each warning once


class _GP:
    def __init__(self, fallback):
        self.fallback = np.asarray(fallback)


@pytest.mark.parametrize(
    "algo, model, summary, expected",
    [
        ("maxent", None, {"converged": True, "iterations": 40}, None),
        ("maxent", None, {"converged": False, "iterations": 500}, "L-BFGS stopped after 500 iterations without converging (raise --iterations)"),
        ("gpirl", _GP(False), {"converged": False, "iterations": 15}, "L-BFGS stopped after 15 iterations"),
        ("gpirl", _GP(True), {"converged": True, "iterations": 15}, "eigendecomposition fallback"),
        ("npbfirl", None, {"converged": False, "iterations": 3}, "policy-iteration solves of the MCMC chain did not converge"),
        ("deepirl", None, {"converged": True, "iterations": 5}, None),
        ("deepirl", None, {"converged": False, "iterations": 5}, "some solves did not converge (raise --max-iter"),
        ("deepirl", None, {"converged": False, "unconverged_iterations": 3, "iterations": 5},
         "the solves of 3 of 5 iterations did not converge"),
    ],
)
def test_convergence_warning_of_every_method(algo, model, summary, expected):
    fields = {"objective": 0.0, "stopped_early": False, **summary}
    note = convergence_warning(algo, model, FitSummary(**fields))
    assert note == expected if expected is None else expected in note


# --- deepirl world over other files -----------------------------------------------------------------


def test_world_refuses_to_replace_another_world_or_a_train_run(complete_run, tmp_path, capsys):
    world = ["world", "--env", "objectworld", "--size", "4"]
    assert run([*world, "--seed", "0", "--out", tmp_path], capsys)[0] == 0
    assert run([*world, "--seed", "0", "--out", tmp_path], capsys)[0] == 0  # the same world again
    before = _snapshot(tmp_path)
    status, _, err = run([*world, "--seed", "1", "--out", tmp_path], capsys)
    assert status == 1 and one_line(err) and "holds another world (seed: 0 there, 1 here)" in err
    assert _snapshot(tmp_path) == before
    status, out, _ = run([*world, "--seed", "1", "--out", tmp_path, "--overwrite"], capsys)
    assert status == 0 and "(replaced another world (seed: 0 there, 1 here))" in out
    assert json.loads((tmp_path / "world.json").read_text())["seed"] == 1
    # A train run's world.npz has no world.json: refused rather than replaced.
    status, _, err = run([*world, "--seed", "1", "--out", complete_run], capsys)
    assert status == 1 and "world.npz without world.json" in err


def test_archives_are_checked_member_by_member(tmp_path):
    # A member whose bytes are damaged inside an intact archive is reported, not raised as zlib/CRC.
    np.savez_compressed(tmp_path / "a.npz", f=np.arange(1000.0))
    data = bytearray((tmp_path / "a.npz").read_bytes())
    with zipfile.ZipFile(tmp_path / "a.npz") as archive:
        start = archive.getinfo("f.npy").header_offset + 60
    data[start: start + 40] = bytes(40)
    (tmp_path / "a.npz").write_bytes(bytes(data))
    with pytest.raises(InputError, match="a.npz is not a readable .npy or .npz file"):
        load_array(str(tmp_path / "a.npz"))


def test_the_summary_of_a_run_whose_correlation_is_undefined(tmp_path):
    # A constant learned reward has no correlation: metrics.json stores null, and a rerun into the
    # finished directory must still print its summary instead of failing on the format.
    from deepirl.cli.train import summary_text

    metrics = {
        "config": {"env": "objectworld", "seed": 0, "features": "continuous", "algo": "maxent", "demos": 2},
        "evd_train": 1.0, "evd_transfer": 2.0, "evd_transfer_all": [2.0] * 4, "reward_correlation": None,
        "seconds": 0.5,
    }
    assert "correlation undefined" in summary_text(metrics, tmp_path)
