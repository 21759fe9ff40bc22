"""Figures of the navigation model: path/forecast panels, cost-map grids, terrain images, NLL curves."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from deepirl.errors import InputError  # noqa: E402
from deepirl.figures import save_figure  # noqa: E402
from deepirl.navigation.cost_figures import (  # noqa: E402
    FORECAST_FLOOR,
    cost_maps_figure,
    nll_curve_figure,
    path_figure,
)
from deepirl.navigation.map_images import terrain_image  # noqa: E402
from deepirl.navigation.terrain import TERRAIN_COLOURS, TOWN_CHANNELS  # noqa: E402

H, W = 12, 15


@pytest.fixture
def figures():
    """Collects figures and closes them after the test."""
    made: list[Figure] = []
    yield made
    for figure in made:
        plt.close(figure)


def _walk(rng, start, steps):
    """A random 8-connected walk on the H x W map (clipped to it)."""
    cells = [np.array(start)]
    for _ in range(steps):
        cells.append(np.clip(cells[-1] + rng.integers(-1, 2, size=2), [0, 0], [H - 1, W - 1]))
    return np.stack(cells).astype(np.int64)


@pytest.fixture
def scene():
    rng = np.random.default_rng(0)
    terrain = rng.integers(0, 5, size=(H, W))
    features = np.zeros((H, W, 6))
    features[np.arange(H)[:, None], np.arange(W)[None, :], terrain] = 1.0
    features[..., 5] = rng.random((H, W))
    return {
        "cost": rng.uniform(2.0, 30.0, size=(H, W)),
        "demonstrated": _walk(rng, (1, 2), 14),
        "likely": _walk(rng, (1, 2), 10),
        "samples": [_walk(rng, (1, 2), 8) for _ in range(3)],
        "forecast": rng.random((H, W)) ** 4,
        "features": features,
        "terrain": terrain,
    }


def _panels(figure):
    """Image panels (axes holding an image, not colour bars) and colour-bar axes."""
    images = [ax for ax in figure.axes if ax.images and not hasattr(ax, "_colorbar")]
    bars = [ax for ax in figure.axes if hasattr(ax, "_colorbar")]
    return images, bars


def _line(ax, label):
    found = [line for line in ax.get_lines() if line.get_label() == label]
    assert len(found) == 1, f"{label!r}: {[line.get_label() for line in ax.get_lines()]}"
    return found[0]


# --- path_figure ------------------------------------------------------------------------------------


def test_path_figure_full_has_map_cost_and_forecast_panels(scene, figures, tmp_path):
    figure = path_figure(
        scene["cost"], demonstrated=scene["demonstrated"], likely=scene["likely"], forecast=scene["forecast"],
        samples=scene["samples"], title="town 3", base=scene["features"], channel_names=TOWN_CHANNELS,
    )
    figures.append(figure)
    images, bars = _panels(figure)
    assert [ax.get_title() for ax in images] == ["road", "cost", "forecast"]
    assert sorted(bar.get_ylabel() for bar in bars) == sorted(["road", "cost", "visits (log10, relative)"])
    assert figure.get_suptitle() == "town 3"
    # the map panel shows channel 0 of the features, grey
    np.testing.assert_array_equal(np.asarray(images[0].images[0].get_array()), scene["features"][..., 0])
    np.testing.assert_array_equal(np.asarray(images[1].images[0].get_array()), scene["cost"])
    # row 0 at the top, cell centres on integers
    for ax in images:
        assert ax.images[0].origin == "upper"
        assert ax.get_ylim() == (H - 0.5, -0.5) and ax.get_xlim() == (-0.5, W - 0.5)
    path = tmp_path / "paths.png"
    assert save_figure(figure, path) == path
    assert path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_path_lines_go_through_cell_centres_col_x_row_y(scene, figures):
    figure = path_figure(scene["cost"], demonstrated=scene["demonstrated"], likely=scene["likely"],
                         forecast=scene["forecast"], samples=scene["samples"])
    figures.append(figure)
    images, _ = _panels(figure)
    assert [ax.get_title() for ax in images] == ["cost", "forecast"]
    demo, likely = scene["demonstrated"], scene["likely"]
    for ax in images:  # the same overlays on cost and forecast
        line = _line(ax, "demonstrated")
        np.testing.assert_array_equal(line.get_xdata(), demo[:, 1])
        np.testing.assert_array_equal(line.get_ydata(), demo[:, 0])
        assert line.get_linestyle() == "-" and line.get_color() == "white"
        dashed = _line(ax, "most likely")
        np.testing.assert_array_equal(dashed.get_xdata(), likely[:, 1])
        np.testing.assert_array_equal(dashed.get_ydata(), likely[:, 0])
        assert dashed.get_linestyle() == "--" and dashed.get_color() != "white"
        start, goal = _line(ax, "start"), _line(ax, "goal")
        assert start.get_marker() == "o" and goal.get_marker() == "*"
        assert (start.get_xdata()[0], start.get_ydata()[0]) == (demo[0, 1], demo[0, 0])
        assert (goal.get_xdata()[0], goal.get_ydata()[0]) == (demo[-1, 1], demo[-1, 0])
        sampled = [line for line in ax.get_lines() if line.get_label() in ("sampled", "_sampled")]
        assert len(sampled) == len(scene["samples"])
        for line, cells in zip(sampled, scene["samples"]):
            np.testing.assert_array_equal(line.get_xdata(), cells[:, 1])
            np.testing.assert_array_equal(line.get_ydata(), cells[:, 0])
            assert line.get_alpha() < 1 and line.get_linewidth() < dashed.get_linewidth()
    legend = images[0].get_legend()
    assert legend is not None
    names = [text.get_text() for text in legend.get_texts()]
    assert {"demonstrated", "most likely", "sampled"} <= set(names)
    assert names.count("sampled") == 1


def test_forecast_panel_is_log_relative_visits_with_a_floor(scene, figures):
    forecast = scene["forecast"].copy()
    forecast[0, 0] = 0.0
    figure = path_figure(scene["cost"], forecast=forecast)
    figures.append(figure)
    images, _ = _panels(figure)
    shown = np.asarray(images[1].images[0].get_array())
    expected = np.log10(np.maximum(forecast / forecast.max(), FORECAST_FLOOR))
    np.testing.assert_allclose(shown, expected)
    assert shown.max() == 0.0 and shown[0, 0] == np.log10(FORECAST_FLOOR)
    assert images[1].images[0].get_clim() == (np.log10(FORECAST_FLOOR), 0.0)
    assert images[0].get_legend() is None  # no paths, no legend


def test_cost_only_path_figure_is_one_panel(scene, figures):
    figure = path_figure(scene["cost"])
    figures.append(figure)
    images, bars = _panels(figure)
    assert len(images) == 1 and len(bars) == 1 and figure.get_suptitle() == ""
    assert images[0].get_lines() == []


def test_rgb_base_is_shown_as_is(scene, figures):
    rgb = terrain_image(scene["features"], TERRAIN_COLOURS)
    figure = path_figure(scene["cost"], base=rgb, likely=scene["likely"])
    figures.append(figure)
    images, bars = _panels(figure)
    assert [ax.get_title() for ax in images] == ["map", "cost"]
    assert len(bars) == 1  # no colour bar for an RGB image
    np.testing.assert_array_equal(np.asarray(images[0].images[0].get_array()), rgb)
    # without a demonstrated path the most likely path's ends are marked
    start = _line(images[1], "start")
    assert (start.get_xdata()[0], start.get_ydata()[0]) == (scene["likely"][0, 1], scene["likely"][0, 0])


def _marker(ax, label):
    line = _line(ax, label)
    return int(line.get_ydata()[0]), int(line.get_xdata()[0])


def test_goal_star_stays_at_the_goal_when_the_most_likely_path_falls_short(scene, figures):
    demo = scene["demonstrated"]
    short = np.array([demo[0], demo[0] + [1, 1], demo[0] + [2, 1]])  # starts right, ends short of the goal
    assert tuple(short[-1]) != tuple(demo[-1])
    figure = path_figure(scene["cost"], demonstrated=demo, likely=short, forecast=scene["forecast"])
    figures.append(figure)
    images, _ = _panels(figure)
    for ax in images:  # cost and forecast panels
        assert _marker(ax, "goal") == tuple(demo[-1]) and _line(ax, "goal").get_marker() == "*"
        assert _marker(ax, "start") == tuple(demo[0])
        end = _line(ax, "most likely path ends")
        assert _marker(ax, "most likely path ends") == tuple(short[-1]) and end.get_marker() not in ("*", "o")
    assert "most likely path ends" in [text.get_text() for text in images[0].get_legend().get_texts()]

    # a forecast: no demonstrated path, the goal given
    goal = (H - 1, W - 1)
    figure = path_figure(scene["cost"], likely=short, forecast=scene["forecast"], start=tuple(short[0]), goal=goal)
    figures.append(figure)
    images, _ = _panels(figure)
    assert _marker(images[0], "goal") == goal and _marker(images[0], "most likely path ends") == tuple(short[-1])
    # a most likely path that reaches the goal has no end marker of its own
    reached = np.array([[H - 3, W - 3], [H - 2, W - 2], [H - 1, W - 1]])
    figure = path_figure(scene["cost"], likely=reached, start=(H - 3, W - 3), goal=goal)
    figures.append(figure)
    ax = _panels(figure)[0][0]
    assert _marker(ax, "goal") == goal
    assert "most likely path ends" not in [line.get_label() for line in ax.get_lines()]
    # with no goal known, the most likely path's end is not called the goal
    figure = path_figure(scene["cost"], likely=short)
    figures.append(figure)
    ax = _panels(figure)[0][0]
    assert "goal" not in [line.get_label() for line in ax.get_lines()]
    assert _marker(ax, "most likely path ends") == tuple(short[-1])


def test_start_and_goal_must_agree_with_the_demonstrated_path(scene):
    demo = scene["demonstrated"]
    with pytest.raises(InputError, match=r"goal \(0, 0\) is not the demonstrated path's last cell"):
        path_figure(scene["cost"], demonstrated=demo, goal=(0, 0))
    with pytest.raises(InputError, match="start"):
        path_figure(scene["cost"], likely=scene["likely"], start=(H, 0))
    with pytest.raises(InputError, match="goal must be one"):
        path_figure(scene["cost"], likely=scene["likely"], goal=(1, 2, 3))


def _map_panel_image(figure):
    images, _ = _panels(figure)
    assert images[0].get_title() == "map"
    return np.asarray(images[0].images[0].get_array())


def test_rgb_maps_are_drawn_in_colour(scene, figures):
    rng = np.random.default_rng(3)
    image = rng.random((H, W, 3))
    # an image file's channels (default names, values in [0, 1]): RGB, and RGBA drawn over white
    figure = path_figure(scene["cost"], base=image, channel_names=["channel 0", "channel 1", "channel 2"])
    figures.append(figure)
    np.testing.assert_allclose(_map_panel_image(figure), image)
    alpha = rng.random((H, W, 1))
    figure = path_figure(scene["cost"], base=np.concatenate([image, alpha], axis=2))
    figures.append(figure)
    shown = _map_panel_image(figure)
    assert shown.shape == (H, W, 3)
    np.testing.assert_allclose(shown, image * alpha + 1 - alpha)
    # channels named red, green, blue among others, in 0..255: those three, scaled
    features = np.concatenate([np.zeros((H, W, 1)), 255 * image[..., ::-1]], axis=2)
    figure = path_figure(scene["cost"], base=features, channel_names=["obstacle", "Blue", "Green", "Red"])
    figures.append(figure)
    np.testing.assert_allclose(_map_panel_image(figure), image)
    assert len(_panels(figure)[1]) == 1  # no colour bar for a colour image
    # features that are no image stay channel 0 in grey
    for base, names in ((3 * image, None), (image, ["slope", "height", "wetness"])):
        figure = path_figure(scene["cost"], base=base, channel_names=names)
        figures.append(figure)
        images, _ = _panels(figure)
        assert np.asarray(images[0].images[0].get_array()).shape == (H, W)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"cost": np.zeros((H, W, 2))}, "cost"),
        ({"cost": np.zeros(H * W)}, "cost"),
        ({"demonstrated": np.array([[0, 0], [H, 3]])}, "demonstrated"),
        ({"demonstrated": np.array([[0, 0], [2, -1]])}, "demonstrated"),
        ({"demonstrated": np.array([0, 0, 1, 1])}, "demonstrated"),
        ({"likely": np.array([[0, W]])}, "likely"),
        ({"samples": [np.array([[0, 0]]), np.array([[0, 0], [-1, 0]])]}, "samples[1]"),
        ({"forecast": np.ones((W, H))}, "forecast"),
        ({"forecast": -np.ones((H, W))}, "forecast"),
        ({"base": np.ones((H, W + 1, 6))}, "base"),
        ({"base": np.ones((H, W, 6)), "channel_names": ("a", "b")}, "channel_names"),
    ],
)
def test_path_figure_bad_inputs_name_the_argument(scene, kwargs, name):
    arguments = {"cost": scene["cost"], **kwargs}
    cost = arguments.pop("cost")
    with pytest.raises(InputError, match=name.replace("[", r"\[").replace("]", r"\]")):
        path_figure(cost, **arguments)


# --- cost_maps_figure -------------------------------------------------------------------------------


def test_cost_maps_grid_of_several_maps(figures, tmp_path):
    rng = np.random.default_rng(1)
    costs = {f"map {i}": rng.random((H + i, W - i)) for i in range(6)}
    figure = cost_maps_figure(costs, title="learned costs")
    figures.append(figure)
    images, bars = _panels(figure)
    assert [ax.get_title() for ax in images] == list(costs)
    assert len(bars) == 6 and all(bar.get_ylabel() == "cost" for bar in bars)
    geometry = {ax.get_subplotspec().get_geometry()[:2] for ax in images}
    assert geometry == {(2, 4)}  # at most four a row
    for ax, cost in zip(images, costs.values()):
        np.testing.assert_array_equal(np.asarray(ax.images[0].get_array()), cost)
    assert figure.get_suptitle() == "learned costs"
    path = save_figure(figure, tmp_path / "costs.png")
    assert path.stat().st_size > 1000


def test_cost_maps_learned_versus_truth(figures):
    rng = np.random.default_rng(2)
    truth, learned = rng.random((H, W)), rng.random((H, W))
    figure = cost_maps_figure({"learned": learned}, truth=truth)
    figures.append(figure)
    images, bars = _panels(figure)
    assert [ax.get_title() for ax in images] == ["true cost", "learned"]
    np.testing.assert_array_equal(np.asarray(images[0].images[0].get_array()), truth)
    assert len(bars) == 2


def test_cost_maps_bad_inputs():
    with pytest.raises(InputError, match="no cost maps"):
        cost_maps_figure({})
    with pytest.raises(InputError, match=r"costs\['b'\]"):
        cost_maps_figure({"a": np.zeros((H, W)), "b": np.zeros((H, W, 1))})
    with pytest.raises(InputError, match=r"costs\['a'\].*shape"):
        cost_maps_figure({"a": np.zeros((H, W + 1))}, truth=np.zeros((H, W)))
    with pytest.raises(InputError, match="truth"):
        cost_maps_figure({"a": np.zeros((H, W))}, truth=np.zeros(H))


# --- terrain_image ----------------------------------------------------------------------------------


def test_terrain_image_colours_one_hot_cells_exactly(scene):
    image = terrain_image(scene["features"], TERRAIN_COLOURS)
    assert image.shape == (H, W, 3) and image.dtype == np.float64
    palette = np.array(TERRAIN_COLOURS) / 255.0
    for row in range(H):
        for col in range(W):
            np.testing.assert_array_equal(image[row, col], palette[scene["terrain"][row, col]])
    assert image.min() >= 0.0 and image.max() <= 1.0


def test_terrain_image_black_where_unset_and_float_colours():
    features = np.zeros((3, 4, 2))
    features[0, 0, 0] = 1.0
    features[1, 2, 1] = 1.0
    image = terrain_image(features, [(1.0, 0.0, 0.0), (0.0, 0.5, 1.0)])
    np.testing.assert_array_equal(image[0, 0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(image[1, 2], [0.0, 0.5, 1.0])
    unset = np.ones((3, 4), bool)
    unset[0, 0] = unset[1, 2] = False
    assert np.all(image[unset] == 0.0)


def test_terrain_image_bad_inputs():
    with pytest.raises(InputError, match="features"):
        terrain_image(np.zeros((H, W, 3)), TERRAIN_COLOURS)  # fewer channels than terrains
    with pytest.raises(InputError, match="features"):
        terrain_image(np.zeros((H, W)), [(0, 0, 0)])
    with pytest.raises(InputError, match="colours"):
        terrain_image(np.zeros((H, W, 2)), [(0, 0), (1, 1)])
    with pytest.raises(InputError, match="colours"):
        terrain_image(np.zeros((H, W, 1)), [(0.0, 2.0, 0.0)])
    with pytest.raises(InputError, match="colours"):
        terrain_image(np.zeros((H, W, 1)), [(0, 300, 0)])


# --- nll_curve_figure -------------------------------------------------------------------------------


HISTORY = [
    {"epoch": 1, "train_nll": 2.0, "val_nll": 2.1, "seconds": 0.5},
    {"epoch": 2, "train_nll": 1.6, "val_nll": 1.7},
    {"epoch": 3, "train_nll": 1.4, "val_nll": 1.65},
    {"epoch": 4, "train_nll": 1.3, "val_nll": 1.68},
]


def test_nll_curve_train_held_out_constants_and_best_epoch(figures, tmp_path):
    figure = nll_curve_figure(HISTORY, constant_val=1.9, constant_train=1.8)
    figures.append(figure)
    assert len(figure.axes) == 1
    ax = figure.axes[0]
    assert ax.get_xlabel() == "epoch" and ax.get_ylabel() == "NLL per move"
    train, held_out = _line(ax, "train"), _line(ax, "held-out")
    np.testing.assert_array_equal(train.get_xdata(), [1, 2, 3, 4])
    np.testing.assert_array_equal(train.get_ydata(), [2.0, 1.6, 1.4, 1.3])
    np.testing.assert_array_equal(held_out.get_ydata(), [2.1, 1.7, 1.65, 1.68])
    for label, value in (("constant cost (train)", 1.8), ("constant cost (held-out)", 1.9)):
        line = _line(ax, label)
        assert line.get_linestyle() == "--"
        np.testing.assert_array_equal(line.get_ydata(), [value, value])
    best = _line(ax, "best held-out (epoch 3)")
    assert (best.get_xdata()[0], best.get_ydata()[0]) == (3, 1.65)
    names = [text.get_text() for text in ax.get_legend().get_texts()]
    assert "best held-out (epoch 3)" in names and "constant cost (held-out)" in names
    assert save_figure(figure, tmp_path / "nll.png").stat().st_size > 1000


def test_nll_curve_without_held_out_data(figures):
    history = [{"epoch": e, "train_nll": 3.0 - e / 10} for e in range(1, 6)]
    figure = nll_curve_figure(history, constant_train=2.95)
    figures.append(figure)
    ax = figure.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert "train" in labels and "constant cost (train)" in labels
    assert not any(label.startswith(("held-out", "best", "constant cost (held")) for label in labels)


def test_nll_curve_bad_inputs():
    with pytest.raises(InputError, match="history"):
        nll_curve_figure([])
    with pytest.raises(InputError, match=r"history\[1\]"):
        nll_curve_figure([{"epoch": 1, "train_nll": 1.0}, {"epoch": 2}])
    with pytest.raises(InputError, match="constant_val"):
        nll_curve_figure(HISTORY, constant_val=float("nan"))
