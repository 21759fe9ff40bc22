"""`deepirl world` and the figures it draws."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from deepirl.paper.benchmarks import make
from deepirl.cli import main
from deepirl.paper.benchmarks.world_figures import world_figure, world_overlay
from deepirl.figures import reward_maps_figure, save_figure


def run(args, capsys):
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_objectworld_files(tmp_path, capsys):
    status, out, err = run(["world", "--env", "objectworld", "--seed", "3", "--out", str(tmp_path / "ow")], capsys)
    assert status == 0 and err == ""
    assert "objectworld, seed 3: 32x32" in out
    with np.load(tmp_path / "ow" / "world.npz") as data:
        arrays = dict(data)
    assert set(arrays) == {"true_reward", "features_continuous", "features_discrete", "features_raw"}
    assert arrays["true_reward"].shape == (32, 32)
    assert arrays["features_continuous"].shape == (32, 32, 4)
    assert arrays["features_discrete"].shape == (32, 32, 124)
    assert arrays["features_raw"].shape == (32, 32, 4)
    # The stored files alone determine the reward and the thermometer (SPEC §2.3-2.4).
    distances = arrays["features_continuous"]
    expected = np.where(distances[..., 0] < 3, np.where(distances[..., 1] < 2, 5.0, -10.0), 0.0)
    np.testing.assert_array_equal(arrays["true_reward"], expected)
    thermometer = (distances[..., None, :] < np.arange(1, 32)[:, None]).reshape(32, 32, -1)
    np.testing.assert_array_equal(arrays["features_discrete"], thermometer)
    world = make("objectworld", seed=3)
    np.testing.assert_array_equal(arrays["features_raw"], np.asarray(world.features("raw")))
    image = imread(tmp_path / "ow" / "world.png")
    assert image.ndim == 3 and image.shape[0] > 200
    record = json.loads((tmp_path / "ow" / "world.json").read_text())
    assert record["seed"] == 3 and record["config"]["size"] == 32
    assert record["summary"]["objects"] == int(world.num_objects)


def test_binaryworld_files_with_options(tmp_path, capsys):
    args = ["world", "--env", "binaryworld", "--seed", "0", "--out", str(tmp_path), "--size", "12", "--reward-scale", "1"]
    status, _, err = run(args, capsys)
    assert status == 0 and err == ""
    with np.load(tmp_path / "world.npz") as data:
        arrays = dict(data)
    assert set(arrays) == {"true_reward", "features_neighbourhood", "features_raw"}
    assert arrays["features_neighbourhood"].shape == (12, 12, 9)
    assert arrays["features_raw"].shape == (12, 12, 1)
    count = arrays["features_neighbourhood"].sum(axis=-1)
    np.testing.assert_array_equal(arrays["true_reward"], np.where(count == 4, 1.0, np.where(count == 5, -1.0, 0.0)))
    np.testing.assert_array_equal(arrays["features_neighbourhood"][..., 4], arrays["features_raw"][..., 0])


@pytest.mark.parametrize(
    "extra, status, message",
    [
        (["--env", "binaryworld", "--colours", "3"], 2, "--colours does not apply to binaryworld"),
        (["--env", "objectworld", "--size", "1"], 1, "size must be at least 2"),
        (["--env", "objectworld", "--placement", "2"], 1, "placement must lie in"),
        (["--env", "gridworld"], 2, "invalid choice: 'gridworld'"),
        (["--env", "objectworld", "--size", "big"], 2, "invalid int value: 'big'"),
    ],
)
def test_user_errors_are_one_line(tmp_path, capsys, extra, status, message):
    code, out, err = run(["world", "--seed", "0", "--out", str(tmp_path)] + extra, capsys)
    assert code == status
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_missing_arguments_and_bad_output_directory(tmp_path, capsys):
    code, _, err = run(["world", "--env", "objectworld", "--out", str(tmp_path)], capsys)
    assert code == 2 and "--seed" in err and len(err.strip().splitlines()) == 1
    code, _, err = run([], capsys)
    assert code == 2 and "COMMAND" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run(["world", "--env", "binaryworld", "--seed", "0", "--size", "4", "--out", str(blocker)], capsys)
    assert code != 0 and "not a directory" in err


def test_console_entry_point_reports_without_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "deepirl.cli", "world", "--env", "objectworld", "--seed", "-2", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        timeout=120,
    )
    assert result.returncode == 1
    assert result.stderr.strip() == "deepirl: error: seed must be a non-negative integer, got -2"


# --- figures --------------------------------------------------------------------------------------


def test_reward_maps_share_one_grey_scale(tmp_path):
    world = make("binaryworld", seed=1, size=8)
    truth = np.asarray(world.reward_map)
    learned = {"small": 0.1 * truth, "shifted": truth.reshape(-1) + 20.0}
    figure = reward_maps_figure(truth, learned, overlay=world_overlay(world))
    images = [ax.images[0] for ax in figure.axes if ax.images]
    assert [ax.get_title() for ax in figure.axes if ax.images] == ["ground truth", "small", "shifted"]
    assert {im.get_clim() for im in images} == {(float(truth.min()), float(truth.max()) + 20.0)}
    assert all(im.get_cmap().name == "gray" for im in images)  # white high, black low
    normalised = reward_maps_figure(truth, [0.1 * truth], normalise=True)
    assert {ax.images[0].get_clim() for ax in normalised.axes if ax.images} == {(0.0, 1.0)}
    path = save_figure(figure, tmp_path / "maps.png")
    assert imread(path).shape[1] > imread(save_figure(world_figure(world), tmp_path / "one.png")).shape[1]
    with pytest.raises(ValueError, match=r"learned reward 'bad' must be a reward map of shape \(8, 8\)"):
        reward_maps_figure(truth, {"bad": np.zeros(10)})
