"""deepirl train --data, predict --map, evaluate --data, forecast and town: a user's own maps and paths
from the command line, and the errors bad data gets."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from deepirl.cli import main
from deepirl.rewards import LinearReward
from deepirl.saved import load_model, read_model_info, save_model

from ..navigation.test_navigation_saved import write_old_format

QUICK = ["--epochs", "2", "--batch", "1"]  # one goal a step: one compiled step per bucket shape (2 straddled maps)


def write_user_data(directory: Path, rows: list[tuple], *, maps: dict[str, np.ndarray] | None = None) -> Path:
    """A dataset written by hand, as a user would: maps/NAME.npy and paths.csv."""
    (directory / "maps").mkdir(parents=True)
    rng = np.random.default_rng(0)
    maps = maps or {"street": rng.random((20, 30, 3)).astype(np.float32), "park": rng.random((20, 30, 3)).astype(np.float32)}
    for name, features in maps.items():
        np.save(directory / "maps" / f"{name}.npy", features)
    with open(directory / "paths.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["path", "map", "row", "col"])
        writer.writerows(rows)
    return directory


def diagonal_rows(path: str, map_name: str, start: tuple[int, int], steps: int) -> list[tuple]:
    return [(path, map_name, start[0] + i, start[1] + i) for i in range(steps + 1)]


@pytest.fixture(scope="module")
def town_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("own")
    data = root / "town"
    assert main(["town", "--out", str(data), "--maps", "4", "--paths", "3", "--size", "16", "--seed", "5"]) == 0
    run = root / "run"
    assert main(["train", "--data", str(data), "--out", str(run), "--val-fraction", "0.25", *QUICK]) == 0
    return data, run


def test_town_writes_the_own_data_format(town_run):
    data, _ = town_run
    assert sorted(p.name for p in (data / "maps").iterdir()) == [f"town00{i}.npy" for i in range(4)]
    assert (data / "channels.txt").read_text().split() == ["road", "pavement", "grass", "rough", "building", "slope"]
    with open(data / "paths.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert list(rows[0]) == ["path", "map", "row", "col"] and len({row["path"] for row in rows}) == 12
    assert np.load(data / "true_cost" / "town000.npy").shape == (16, 16)
    assert json.loads((data / "town.json").read_text())["maps"] == 4


def test_train_writes_a_run_and_reports_it(town_run, capsys):
    data, run = town_run
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["epochs_run"] == 2 and 0 <= metrics["best_epoch"] <= 2  # 0: the untrained network (the constant) won
    assert metrics["val_nll"] is not None and metrics["constant_val_nll"] is not None
    # 4 maps are too few to hold whole maps out: a quarter of the 12 paths is held out instead, on those maps.
    assert metrics["held_out"] == "paths" and ", 3 paths," in metrics["validation"] and ", 9 paths," in metrics["train"]
    assert json.loads((run / "run.json").read_text())["navigation"]["epochs"] == 2
    assert {Path(p).name for p in metrics["pictures"]} >= {"nll.png"} and len(metrics["pictures"]) == 1 + 3  # the 3 maps with held-out paths
    assert all(Path(p).stat().st_size > 0 for p in metrics["pictures"])
    # The same command again reports the finished run; a different one is refused without --overwrite.
    assert main(["train", "--data", str(data), "--out", str(run), "--val-fraction", "0.25", *QUICK]) == 0
    assert "already holds this run, complete" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--out", str(run), "--val-fraction", "0.25", "--epochs", "3", "--batch", "1"]) == 1
    assert "holds a different run (navigation.epochs: 2 there, 3 here" in capsys.readouterr().err


def test_predict_evaluate_and_forecast_read_the_model(town_run, tmp_path, capsys):
    data, run = town_run
    network = load_model(run / "model")
    features = np.load(data / "maps" / "town001.npy")
    out = tmp_path / "reward.npy"
    assert main(["predict", "--model", str(run / "model"), "--map", str(data / "maps" / "town001.npy"),
                 "--out", str(out), "--png", str(tmp_path / "cost.png")]) == 0
    np.testing.assert_allclose(np.load(out), -np.asarray(network(features)), rtol=1e-6)
    assert (tmp_path / "cost.png").stat().st_size > 0

    scores_file = tmp_path / "scores.json"
    assert main(["evaluate", "--model", str(run / "model"), "--data", str(data), "--out", str(scores_file)]) == 0
    printed = capsys.readouterr().out
    assert "NLL per move" in printed and "MHD most likely" in printed
    scores = json.loads(scores_file.read_text())
    for side in ("learned", "constant"):
        assert scores[side]["paths"] == 12 and scores[side]["nll_per_move"] > 0
        assert scores[side]["hausdorff_most_likely"] >= 0 and scores[side]["hausdorff_sampled"] >= 0
    assert scores["constant"]["cost"] == json.loads((run / "metrics.json").read_text())["constant_cost"]

    picture = tmp_path / "forecast.png"
    assert main(["forecast", "--model", str(run / "model"), "--map", str(data / "maps" / "town001.npy"),
                 "--start", "1", "1", "--goal", "14", "14", "--out", str(picture), "--npy", str(tmp_path / "f.npy")]) == 0
    forecast = np.load(tmp_path / "f.npy")
    assert forecast.shape == (16, 16) and forecast[1, 1] >= 1.0 - 1e-6 and forecast[14, 14] == 0.0
    assert picture.stat().st_size > 0
    assert main(["forecast", "--model", str(run / "model"), "--map", str(data / "maps" / "town001.npy"),
                 "--start", "1", "1", "--goal", "16", "3", "--out", str(picture)]) == 1
    assert "--goal (16, 3) is off the map of 16 x 16 cells" in capsys.readouterr().err


def test_a_users_own_map_and_paths_train_with_no_other_flag(tmp_path, capsys):
    """The issue's new user: maps of 20 x 30 cells and 3 channels, 12 paths as (row, col) cells."""
    rows = []
    for i in range(6):
        rows += diagonal_rows(f"s{i}", "street", (i, 2 * i), 10)
        rows += diagonal_rows(f"p{i}", "park", (i + 2, i), 8)
    data = write_user_data(tmp_path / "data", rows)
    run = tmp_path / "run"
    assert main(["train", "--data", str(data), "--out", str(run), "--epochs", "2"]) == 0
    out = capsys.readouterr().out
    assert "held-out NLL/move" in out and f"-> {run}/metrics.json" in out
    assert load_model(run / "model").channels == 3


@pytest.mark.parametrize("rows, message", [
    ([("a", "nowhere", 0, 0), ("a", "nowhere", 1, 1)], r"paths.csv line 2: map 'nowhere' is not in .*known maps: 'park', 'street'"),
    ([("a", "street", 0, 0), ("a", "street", 20, 1)], r"paths.csv line 3 \(path 'a'\): cell \(row 20, col 1\) is off map 'street', which is 20×30"),
    ([("a", "street", 0, 0)], r"paths.csv line 2.*one cell"),
    ([("a", "street", 0, 0), ("a", "street", 0, 3)], r"path 'a' step 1.*--fill-gaps"),
    ([("a", "street", 0, 0), ("a", "street", 0, 0), ("a", "street", 1, 1)], r"path 'a'.*--drop-repeats"),
])
def test_bad_paths_are_refused_naming_file_and_line(tmp_path, capsys, rows, message):
    data = write_user_data(tmp_path / "data", rows)
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "run"), "--val-fraction", "0", *QUICK]) == 1
    error = capsys.readouterr().err
    assert error.startswith("deepirl: error:") and len(error.strip().splitlines()) == 1
    import re

    assert re.search(message, error), error
    assert not (tmp_path / "run").exists()


def test_gaps_and_repeats_are_repaired_on_request(tmp_path, capsys):
    rows = [("a", "street", 0, 0), ("a", "street", 0, 0), ("a", "street", 0, 4), ("a", "street", 1, 5)]
    # One 12 x 12 map of 3 channels: the shapes of the PNG maps' run below, whose compiled step it reuses.
    street = np.random.default_rng(0).random((12, 12, 3)).astype(np.float32)
    data = write_user_data(tmp_path / "data", rows, maps={"street": street})
    run = tmp_path / "run"
    assert main(["train", "--data", str(data), "--out", str(run), "--val-fraction", "0", "--fill-gaps", "--drop-repeats",
                 *QUICK]) == 0
    err = capsys.readouterr().err
    assert "gaps filled 1" in err and "cells added 3" in err and "repeats dropped 1" in err
    assert json.loads((run / "metrics.json").read_text())["repairs"] == {"gaps_filled": 1, "cells_added": 3, "repeats_dropped": 1}


def test_options_of_the_other_mode_are_refused(town_run, tmp_path, capsys):
    data, run = town_run
    assert main(["train", "--data", str(data), "--env", "objectworld", "--out", str(tmp_path / "x")]) == 2
    assert "--env applies to benchmark runs (--env), not to --data" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--size", "8", "--out", str(tmp_path / "x")]) == 2
    assert "--size applies to benchmark runs" in capsys.readouterr().err
    for option in (["--input-warp", "2"], ["--layer-decay", "1", "0.1"], ["--input-penalty", "0.1"], ["--horizon", "5"],
                   ["--input-penalty-warmup", "100"]):
        assert main(["train", "--data", str(data), *option, "--out", str(tmp_path / "x")]) == 2, option
        assert f"{option[0]} applies to benchmark runs (--env), not to --data" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "x"), "--env", "objectworld"]) == 2
    assert "the following arguments are required: --seed, --features, --demos" in capsys.readouterr().err
    assert main(["predict", "--model", str(run / "model"), "--features", str(data / "maps" / "town000.npy"),
                 "--out", str(tmp_path / "r.npy")]) == 1
    holds = f"{run / 'model'} holds a cost network of deepirl train --data (ConvCost); "
    assert holds + "--features needs a reward model: pass --map FILE" in capsys.readouterr().err
    assert main(["evaluate", "--model", str(run / "model"), "--env", "objectworld", "--seed", "0"]) == 1
    assert holds + "--env needs a reward model: pass --data DIR" in capsys.readouterr().err
    # A reward model where a cost network is needed: refused naming the directory and what it holds.
    reward = save_model(LinearReward(6, key=jax.random.key(0)), tmp_path / "reward")
    town_map = str(data / "maps" / "town000.npy")
    for command, needed in ((["predict", "--map", town_map, "--out", str(tmp_path / "r.npy")],
                             "--map needs a cost network of deepirl train --data (use --features)"),
                            (["evaluate", "--data", str(data)], "--data needs a cost network of deepirl train --data (use --env)"),
                            (["forecast", "--map", town_map, "--start", "1", "1", "--goal", "5", "5", "--out", str(tmp_path / "f.png")],
                             "deepirl forecast needs a cost network of deepirl train --data")):
        assert main([command[0], "--model", str(reward), *command[1:]]) == 1
        assert f"deepirl: error: {reward} holds a reward model (LinearReward); {needed}" in capsys.readouterr().err


def test_an_interrupted_run_resumes_from_its_checkpoint(town_run, tmp_path, capsys):
    data, _ = town_run
    run = tmp_path / "run"
    command = ["train", "--data", str(data), "--out", str(run), "--val-fraction", "0.25", *QUICK]
    assert main(command) == 0
    first = json.loads((run / "metrics.json").read_text())
    (run / "metrics.json").unlink()  # as if stopped after the last epoch, before the end
    capsys.readouterr()
    assert main(command) == 0
    assert "unfinished: resuming after epoch 2" in capsys.readouterr().err
    again = json.loads((run / "metrics.json").read_text())
    assert [r["val_nll"] for r in again["history"]] == [r["val_nll"] for r in first["history"]]
    assert main([*command, "--overwrite"]) == 0  # --overwrite deletes the checkpoint too and trains afresh
    assert "resuming" not in capsys.readouterr().err


def test_a_run_of_an_older_deepirl_is_read_reported_complete_and_resumed(town_run, tmp_path, capsys):
    """An older deepirl saved the run's cost network as model/spec.json: the same command reports the
    run complete, predict, evaluate and forecast read its model as they read model.json, and resuming
    the run replaces spec.json with model.json (the run's own output; nothing else is touched)."""
    data, run = town_run
    old = tmp_path / "old-run"
    shutil.copytree(run, old)
    network, info = load_model(old / "model"), read_model_info(old / "model")
    (old / "model" / "model.json").unlink()
    write_old_format(network, old / "model", info["metadata"])
    assert (old / "model" / "weights.eqx").read_bytes() == (run / "model" / "weights.eqx").read_bytes()
    command = ["train", "--data", str(data), "--out", str(old), "--val-fraction", "0.25", *QUICK]
    capsys.readouterr()
    assert main(command) == 0
    assert "already holds this run, complete; not training again" in capsys.readouterr().err
    assert sorted(p.name for p in (old / "model").iterdir()) == ["spec.json", "weights.eqx"]

    town_map = str(data / "maps" / "town001.npy")
    written = {}
    for name, model in (("new", run / "model"), ("old", old / "model")):
        out = tmp_path / name
        out.mkdir()
        assert main(["predict", "--model", str(model), "--map", town_map, "--out", str(out / "r.npy"), "--png", str(out / "r.png")]) == 0
        assert main(["evaluate", "--model", str(model), "--data", str(data), "--out", str(out / "scores.json")]) == 0
        assert main(["forecast", "--model", str(model), "--map", town_map, "--start", "1", "1", "--goal", "14", "14",
                     "--out", str(out / "f.png"), "--npy", str(out / "f.npy")]) == 0
        printed = capsys.readouterr().out.replace(str(out), "OUT")
        scores = json.loads((out / "scores.json").read_text())
        assert scores.pop("model") == str(model)
        written[name] = (printed, scores, {p.name: p.read_bytes() for p in out.iterdir() if p.name != "scores.json"})
    assert written["old"] == written["new"]

    (old / "metrics.json").unlink()  # as if stopped after the last epoch, before the end
    assert main(command) == 0
    assert "unfinished: resuming after epoch 2" in capsys.readouterr().err
    assert sorted(p.name for p in (old / "model").iterdir()) == ["model.json", "weights.eqx"]
    assert (old / "model" / "weights.eqx").read_bytes() == (run / "model" / "weights.eqx").read_bytes()
    assert read_model_info(old / "model") == read_model_info(run / "model")
    assert sorted(p.relative_to(old).as_posix() for p in old.rglob("*")) == sorted(p.relative_to(run).as_posix() for p in run.rglob("*"))


def test_geotiff_maps_with_world_coordinates_train_and_predict(tmp_path, capsys):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    data = tmp_path / "data"
    (data / "maps").mkdir(parents=True)
    rng = np.random.default_rng(7)
    transform = from_origin(500000.0, 4000000.0, 0.25, 0.25)  # 0.25 m cells, as the authors' driving maps
    for name in ("north", "south"):  # 3 bands, padded to 16 x 16 cells: the PNG maps' shapes below
        with rasterio.open(data / "maps" / f"{name}.tif", "w", driver="GTiff", height=12, width=16, count=3,
                           dtype="float32", crs="EPSG:32630", transform=transform) as dst:
            dst.write(rng.random((3, 12, 16)).astype(np.float32))
    lines = ["path,map,x,y"]
    for name in ("north", "south"):
        for k in range(3):  # cell (row r, col c) is centred on x = 500000 + 0.25 (c + 0.5), y = 4000000 - 0.25 (r + 0.5)
            lines += [f"{name}{k},{name},{500000 + 0.25 * (c + 0.5)},{4000000 - 0.25 * (k + 0.5)}" for c in range(2, 9)]
    (data / "paths.csv").write_text("\n".join(lines) + "\n")
    run = tmp_path / "run"
    assert main(["train", "--data", str(data), "--out", str(run), "--val-fraction", "0.5", *QUICK]) == 0
    from deepirl.navigation.datadir import load_dataset

    first = load_dataset(data).paths[0]  # the points landed on the cells they are centred on
    assert first.map == "north" and first.cells.tolist() == [[0, c] for c in range(2, 9)]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["train_moves"] + metrics["val_moves"] == 6 * 6
    out = tmp_path / "reward.npy"
    assert main(["predict", "--model", str(run / "model"), "--map", str(data / "maps" / "north.tif"), "--out", str(out)]) == 0
    assert np.load(out).shape == (12, 16)


# --- the run record, maps without paths, pictures in colour, the help ------------------------------------


def write_image_data(directory: Path) -> Path:
    """PNG maps (RGB, 12 x 12): a and b with two paths each, and "empty" with none."""
    from PIL import Image

    (directory / "maps").mkdir(parents=True)
    rng = np.random.default_rng(11)
    for name in ("a", "b", "empty"):
        Image.fromarray(rng.integers(0, 256, (12, 12, 3), dtype=np.uint8)).save(directory / "maps" / f"{name}.png")
    def bent(path: str, map_name: str, start: tuple[int, int], across: int, diagonal: int) -> list[tuple]:
        across_rows = [(path, map_name, start[0], start[1] + i) for i in range(across)]
        return across_rows + diagonal_rows(path, map_name, (start[0], start[1] + across), diagonal)

    rows = [*bent("a0", "a", (0, 0), 3, 8), *bent("a1", "a", (3, 1), 2, 6),
            *bent("b0", "b", (1, 0), 1, 9), *bent("b1", "b", (0, 2), 2, 7)]
    with open(directory / "paths.csv", "w", newline="") as file:
        csv.writer(file).writerows([("path", "map", "row", "col"), *rows])
    return directory


@pytest.fixture(scope="module")
def image_run(tmp_path_factory):
    """A run on the PNG maps, trained in ROOT with the relative paths ``data`` and ``run`` (so a copy of
    ROOT holds the same run record)."""
    import contextlib
    import io
    import os

    root = tmp_path_factory.mktemp("images")
    write_image_data(root / "data")
    err, here = io.StringIO(), Path.cwd()
    os.chdir(root)
    try:
        with contextlib.redirect_stderr(err):
            assert main(_train_command()) == 0
    finally:
        os.chdir(here)
    return root / "data", root / "run", err.getvalue()


def _train_command(*more: str) -> list[str]:
    return ["train", "--data", "data", "--out", "run", "--val-fraction", "0", *QUICK, *more]


def test_maps_without_paths_are_named_and_not_counted(image_run):
    _, run, err = image_run
    assert "deepirl train: 1 map has no paths and is not used for training: 'empty'" in err
    assert "training on 2 maps with paths (12x12, 3 channels) and 1 without, 4 paths, 38 moves" in err
    assert json.loads((run / "metrics.json").read_text())["train"].startswith("2 maps with paths (12x12, 3 channels)")


def test_a_run_is_its_data_edited_paths_or_maps_are_refused(image_run, tmp_path, capsys, monkeypatch):
    import shutil

    from PIL import Image

    from deepirl.navigation import cost_figures as figures

    shutil.copytree(image_run[0].parent, tmp_path / "root")
    monkeypatch.chdir(tmp_path / "root")
    data = Path("data")
    digests = json.loads(Path("run/run.json").read_text())["digests"]
    assert digests["val"] is None and {len(digest) for digest in digests["data"].values()} == {64}
    assert json.loads(Path("run/metrics.json").read_text())["config"]["digests"] == digests
    assert main(_train_command()) == 0  # the copy holds the same run
    assert "already holds this run, complete" in capsys.readouterr().err
    paths_csv = (data / "paths.csv").read_text()
    (data / "paths.csv").write_text(paths_csv.replace("b1,b,7,11\n", ""))  # one cell fewer on path b1
    assert main(_train_command()) == 1
    err = capsys.readouterr().err
    old = digests["data"]["paths"][:12]
    assert ("--data data's paths changed since run was trained (paths digest " + old + "… → " in err
            and "pass --overwrite" in err and "maps" not in err), err
    # a map edited too (even one without paths: the digest is of everything read)
    pixels = np.asarray(Image.open(data / "maps" / "empty.png")).copy()
    pixels[0, 0] = 255 - pixels[0, 0]
    Image.fromarray(pixels).save(data / "maps" / "empty.png")
    assert main(_train_command()) == 1
    assert "--data data's maps and paths changed since run was trained (maps digest " in capsys.readouterr().err
    (data / "paths.csv").write_text(paths_csv)
    assert main(_train_command()) == 1
    assert "--data data's maps changed since run was trained (maps digest " in capsys.readouterr().err

    # --overwrite trains again on the new data; its pictures show the PNG maps in colour, the goal at the goal
    drawn = []
    real = figures.path_figure

    def recording(*args, **kwargs):
        drawn.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(figures, "path_figure", recording)
    assert main(_train_command("--overwrite")) == 0
    err = capsys.readouterr().err
    assert "already holds this run" not in err and "training on" in err
    now = json.loads(Path("run/run.json").read_text())["digests"]["data"]
    assert now["maps"] != digests["data"]["maps"] and now["paths"] == digests["data"]["paths"]
    assert main(_train_command()) == 0
    assert "already holds this run, complete" in capsys.readouterr().err
    assert len(drawn) == 2 and all(np.asarray(kwargs["base"]).shape == (12, 12, 3) for kwargs in drawn)
    assert all(kwargs["goal"] == tuple(kwargs["demonstrated"][-1]) for kwargs in drawn)


def test_predict_and_forecast_draw_image_maps_in_colour_and_the_true_goal(image_run, tmp_path, monkeypatch, capsys):
    import matplotlib.image

    from deepirl.navigation import cost_figures as figures

    data, run, _ = image_run
    shown = []
    real_imshow = matplotlib.axes.Axes.imshow

    def recording_imshow(self, image, *args, **kwargs):
        shown.append(np.asarray(image))
        return real_imshow(self, image, *args, **kwargs)

    drawn = []
    real = figures.path_figure

    def recording(*args, **kwargs):
        drawn.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "imshow", recording_imshow)
    monkeypatch.setattr(figures, "path_figure", recording)
    image = np.asarray(matplotlib.image.imread(data / "maps" / "a.png"))[..., :3]
    assert main(["predict", "--model", str(run / "model"), "--map", str(data / "maps" / "a.png"),
                 "--out", str(tmp_path / "r.npy"), "--png", str(tmp_path / "cost.png")]) == 0
    assert shown[0].shape == (12, 12, 3)  # the map panel: the PNG's colours, not channel 0 in grey
    np.testing.assert_allclose(shown[0], image, atol=1e-6)
    shown.clear()
    assert main(["forecast", "--model", str(run / "model"), "--map", str(data / "maps" / "b.png"),
                 "--start", "0", "0", "--goal", "11", "11", "--out", str(tmp_path / "f.png")]) == 0
    assert shown[0].shape == (12, 12, 3)
    assert drawn[-1]["start"] == (0, 0) and drawn[-1]["goal"] == (11, 11)


@pytest.mark.parametrize("command", ["train", "evaluate", "predict", "forecast", "town"])
def test_help_says_what_each_command_does_for_own_data(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    description = text.split(" options:")[0]
    assert "your own map" in description, description
    if command in ("train", "evaluate", "predict"):
        assert "benchmark" in description, description
    with pytest.raises(SystemExit):
        main(["--help"])
    top = " ".join(capsys.readouterr().out.split())
    assert "your own maps and demonstrated paths" in top and "benchmark worlds" in top


def test_train_data_takes_the_solver_and_the_solve_start(town_run, tmp_path):
    """--solver and --solve-start reach the fit and the saved model's settings; the values, and so
    the first epoch's training NLL, are the same to the tolerance whichever is chosen."""
    data, run = town_run
    other = tmp_path / "jacobi"
    assert main(["train", "--data", str(data), "--out", str(other), "--val-fraction", "0.25", *QUICK,
                 "--solver", "jacobi", "--solve-start", "wander"]) == 0
    saved = json.loads((other / "run.json").read_text())["navigation"]
    assert saved["solver"] == "jacobi" and saved["solve_start"] == "wander"
    first = [json.loads((r / "metrics.json").read_text())["history"][0]["train_nll"] for r in (run, other)]
    assert abs(first[0] - first[1]) <= 1e-4
    assert main(["train", "--data", str(data), "--out", str(tmp_path / "bad"), "--solver", "newton"]) == 2
