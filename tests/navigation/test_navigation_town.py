"""The synthetic town of the navigation example: layout, features, true cost, endpoints, settings."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from deepirl.errors import InputError
from deepirl.navigation.terrain import (
    BUILDING, GRASS, PAVEMENT, ROAD, ROUGH, SLOPE_CHANNEL, SLOPE_COST, TERRAIN_COLOURS, TERRAINS, TOWN_CHANNELS, TRUE_COST,
    town_channels_text, true_cost,
)
from deepirl.navigation.town import Town, TownConfig, make_town, sample_endpoints, terrain_fractions

SEEDS = range(6)
SMALL = TownConfig(height=40, width=52)


def _reached(mask: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Cells of ``mask`` reached from ``start`` by 4-connected steps inside ``mask``."""
    seen = np.zeros_like(mask)
    seen[start] = True
    queue = deque([start])
    h, w = mask.shape
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and mask[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                queue.append((nr, nc))
    return seen


@pytest.mark.parametrize("config", [TownConfig(), SMALL], ids=["default", "40x52"])
def test_shapes_dtypes_and_one_hot_terrain(config):
    for seed in SEEDS:
        t = make_town(config, seed)
        h, w = config.height, config.width
        assert t.features.shape == (h, w, len(TOWN_CHANNELS)) and t.features.dtype == np.float32
        assert t.terrain.shape == (h, w) and np.issubdtype(t.terrain.dtype, np.integer)
        assert t.cost.shape == (h, w) and t.passable.shape == (h, w) and t.passable.dtype == bool
        assert t.shape == (h, w)
        onehot = t.features[..., :SLOPE_CHANNEL]
        assert set(np.unique(onehot)) <= {0.0, 1.0}
        np.testing.assert_array_equal(onehot.sum(axis=-1), 1.0)
        np.testing.assert_array_equal(onehot.argmax(axis=-1), t.terrain)
        assert t.terrain.min() >= 0 and t.terrain.max() < len(TERRAINS)
        np.testing.assert_array_equal(t.passable, t.terrain != BUILDING)


def test_every_terrain_appears_in_default_towns():
    totals = np.zeros(len(TERRAINS))
    for seed in SEEDS:
        totals += np.array(list(terrain_fractions(make_town(seed=seed)).values()))
    assert np.all(totals > 0), dict(zip(TERRAINS, totals))
    fractions = terrain_fractions(make_town(seed=0))
    assert list(fractions) == list(TERRAINS) and sum(fractions.values()) == pytest.approx(1.0)


def test_slope_is_a_smooth_field_in_unit_interval():
    for seed in SEEDS:
        slope = make_town(seed=seed).features[..., SLOPE_CHANNEL]
        assert slope.min() >= 0.0 and slope.max() <= 1.0
        assert slope.min() == pytest.approx(0.0) and slope.max() == pytest.approx(1.0)  # normalised
        # smooth: neighbouring cells differ far less than the full range
        assert np.abs(np.diff(slope, axis=0)).max() < 0.25 and np.abs(np.diff(slope, axis=1)).max() < 0.25
    flat = make_town(TownConfig(slope_bumps=0), 3).features[..., SLOPE_CHANNEL]
    np.testing.assert_array_equal(flat, 0.0)


def test_cost_is_positive_and_equals_true_cost_of_features():
    for seed in SEEDS:
        t = make_town(seed=seed)
        assert np.all(t.cost > 0) and np.all(np.isfinite(t.cost))
        np.testing.assert_array_equal(t.cost, true_cost(t.features))
        # per cell: the terrain's base cost plus the slope off buildings
        slope = t.features[..., SLOPE_CHANNEL].astype(np.float64)
        base = np.array([TRUE_COST[name] for name in TERRAINS])[t.terrain]
        expected = base + SLOPE_COST * slope * (t.terrain != BUILDING)
        np.testing.assert_allclose(t.cost, expected, rtol=0, atol=1e-12)


def test_true_cost_table_and_order():
    f = np.zeros((2, 5, 6), np.float32)
    f[0, np.arange(5), np.arange(5)] = 1.0  # one cell of each terrain, flat
    f[1, np.arange(5), np.arange(5)] = 1.0
    f[1, :, SLOPE_CHANNEL] = 0.5
    cost = true_cost(f)
    np.testing.assert_allclose(cost[0], [9.0, 6.0, 7.0, 12.0, 40.0])
    np.testing.assert_allclose(cost[1], [11.0, 8.0, 9.0, 14.0, 40.0])  # no slope term on a building
    assert cost[0, PAVEMENT] < cost[0, GRASS] < cost[0, ROAD] < cost[0, ROUGH] < cost[0, BUILDING]
    with pytest.raises(InputError, match="6 channels"):
        true_cost(np.zeros((3, 3, 5)))
    with pytest.raises(InputError, match="finite"):
        true_cost(np.full((3, 3, 6), np.nan))


def test_reproducible_by_seed_and_different_across_seeds():
    a, b = make_town(seed=7), make_town(seed=7)
    for name in ("features", "terrain", "cost", "passable"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    towns = [make_town(seed=s) for s in SEEDS]
    for i in range(len(towns)):
        for j in range(i + 1, len(towns)):
            assert (towns[i].terrain != towns[j].terrain).mean() > 0.05, (i, j)
            assert not np.array_equal(towns[i].features[..., SLOPE_CHANNEL], towns[j].features[..., SLOPE_CHANNEL])
    # the street grid itself is jittered: road rows differ between seeds
    road_rows = {tuple(np.nonzero((t.terrain == ROAD).all(axis=1))[0]) for t in towns}
    assert len(road_rows) > 1


@pytest.mark.parametrize("config", [TownConfig(), SMALL, TownConfig(side_street_prob=1.0)], ids=["default", "40x52", "streets"])
def test_road_network_is_connected(config):
    for seed in SEEDS:
        t = make_town(config, seed)
        road = t.terrain == ROAD
        assert (road.all(axis=1)).any() and (road.all(axis=0)).any()  # a main road each way
        network = road | (t.terrain == PAVEMENT)
        start = tuple(int(x) for x in np.argwhere(road)[0])
        reached = _reached(network, start)
        assert reached[road].all(), seed
        assert reached[t.terrain == PAVEMENT].all(), seed


def test_all_passable_cells_are_connected():
    for seed in SEEDS:
        t = make_town(seed=seed)
        start = tuple(int(x) for x in np.argwhere(t.passable)[0])
        assert _reached(t.passable, start)[t.passable].all(), seed


def test_side_streets_follow_side_street_prob():
    def side_street_cells(t: Town) -> int:
        road = t.terrain == ROAD
        main = road.all(axis=1)[:, None] | road.all(axis=0)[None, :]
        return int((road & ~main).sum())

    assert all(side_street_cells(make_town(TownConfig(side_street_prob=0.0), s)) == 0 for s in SEEDS)
    assert all(side_street_cells(make_town(TownConfig(side_street_prob=1.0), s)) > 0 for s in SEEDS)


def test_block_fractions_steer_the_land_use():
    for seed in SEEDS:
        waste = make_town(TownConfig(building_fraction=0.0, park_fraction=0.0, patches=0), seed)
        assert not (waste.terrain == BUILDING).any()
        assert (waste.terrain == ROUGH).sum() > (waste.terrain == GRASS).sum()
        built = make_town(TownConfig(building_fraction=1.0, park_fraction=0.0), seed)
        assert not (built.terrain == ROUGH).any() and (built.terrain == BUILDING).mean() > 0.1


def test_town_arrays_are_read_only():
    t = make_town(seed=0)
    for name in ("features", "terrain", "cost", "passable"):
        with pytest.raises(ValueError):
            getattr(t, name)[0, 0] = 0


def test_sample_endpoints():
    t = make_town(seed=2)
    pairs = sample_endpoints(t, 40, seed=5)
    assert len(pairs) == 40
    min_d = max(t.shape) / 3
    for (r0, c0), (r1, c1) in pairs:
        for r, c in ((r0, c0), (r1, c1)):
            assert all(isinstance(x, int) for x in (r, c))
            assert 0 <= r < t.shape[0] and 0 <= c < t.shape[1]
            assert t.passable[r, c] and t.terrain[r, c] in (PAVEMENT, GRASS)
        assert (r0, c0) != (r1, c1)
        assert np.hypot(r1 - r0, c1 - c0) >= min_d
    assert sample_endpoints(t, 40, seed=5) == pairs
    assert sample_endpoints(t, 40, seed=6) != pairs
    far = sample_endpoints(t, 10, seed=1, min_distance=60.0)
    assert all(np.hypot(b[0] - a[0], b[1] - a[1]) >= 60.0 for a, b in far)
    near = sample_endpoints(t, 10, seed=1, min_distance=0)
    assert all(a != b for a, b in near)
    assert sample_endpoints(t, 0, seed=1) == []


def test_sample_endpoints_errors():
    t = make_town(seed=0)
    with pytest.raises(InputError, match="min_distance"):
        sample_endpoints(t, 3, seed=0, min_distance=1000.0)  # farther than the map's diagonal
    with pytest.raises(InputError, match="min_distance"):
        sample_endpoints(t, 3, seed=0, min_distance=-1.0)
    with pytest.raises(InputError, match="num"):
        sample_endpoints(t, -1, seed=0)
    with pytest.raises(InputError, match="seed"):
        sample_endpoints(t, 1, seed=-3)
    with pytest.raises(InputError, match="town"):
        sample_endpoints(t.features, 1, seed=0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("height", 0),
        ("height", 5),
        ("width", 10.0),
        ("width", True),
        ("min_block", -1),
        ("max_block", 0),
        ("road_width", 0),
        ("road_width", 40),
        ("pavement_width", 0),
        ("min_lot", 2),
        ("max_lot", 5),  # < 2 * min_lot - 1 with min_lot = 4
        ("patches", -1),
        ("slope_bumps", 1.5),
        ("side_street_prob", 1.5),
        ("building_fraction", -0.1),
        ("park_fraction", "a lot"),
        ("building_prob", 2),
    ],
)
def test_config_validation_names_the_field(field, value):
    with pytest.raises(InputError, match=field):
        TownConfig(**{field: value})


def test_config_cross_field_validation():
    with pytest.raises(InputError, match="min_block"):
        TownConfig(min_block=20, max_block=10)
    with pytest.raises(InputError, match="min_block"):
        TownConfig(min_block=2, max_block=10, pavement_width=1)
    with pytest.raises(InputError, match="building_fraction"):
        TownConfig(building_fraction=0.7, park_fraction=0.5)
    with pytest.raises(InputError, match="seed"):
        make_town(TownConfig(), -1)
    with pytest.raises(InputError, match="config"):
        make_town({"height": 10}, 0)
    TownConfig(height=8, width=8, min_block=3, max_block=3, road_width=1, min_lot=3, max_lot=5)  # smallest legal


def test_tiny_town_still_has_roads_and_endpoints():
    config = TownConfig(height=8, width=9, min_block=3, max_block=3, road_width=1, min_lot=3, max_lot=5)
    for seed in SEEDS:
        t = make_town(config, seed)
        assert (t.terrain == ROAD).any() and np.all(t.cost > 0)
        assert len(sample_endpoints(t, 2, seed, min_distance=2.0)) == 2


def test_channels_text_and_colours():
    text = town_channels_text()
    assert text.endswith("\n") and text.splitlines() == list(TOWN_CHANNELS)
    assert TOWN_CHANNELS == ("road", "pavement", "grass", "rough", "building", "slope")
    assert TERRAINS == TOWN_CHANNELS[:5] and (ROAD, PAVEMENT, GRASS, ROUGH, BUILDING) == (0, 1, 2, 3, 4)
    assert len(TERRAIN_COLOURS) == len(TERRAINS) and len(set(TERRAIN_COLOURS)) == len(TERRAINS)
    assert all(len(rgb) == 3 and all(0 <= v <= 255 for v in rgb) for rgb in TERRAIN_COLOURS)
