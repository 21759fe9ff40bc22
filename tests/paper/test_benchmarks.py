"""Objectworld and Binaryworld against SPEC §2-§3, the registry, and the shipped contract battery."""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import deepirl
from deepirl.paper.benchmarks import (
    Binaryworld,
    BinaryworldConfig,
    ContractViolation,
    GridWorld,
    Objectworld,
    ObjectworldConfig,
    BenchmarkEntry,
    check_benchmark,
    make,
    make_binaryworld,
    make_objectworld,
    registered,
    world_config,
)
from deepirl.paper.benchmarks.contract import CHECKS

SEEDS = st.integers(0, 2**31 - 1)


def worlds(build, config, seeds):
    """Worlds for several seeds (the builder is jitted once per config)."""
    return [build(config, key=jax.random.key(s)) for s in seeds]


# --- the contract battery over every registered benchmark ----------------------------------------


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("name", registered())
def test_registered_benchmarks_meet_the_contract(name, check):
    check_benchmark(name, checks=[check])


class NotADataclass:
    pass


@dataclasses.dataclass(frozen=True)
class _Tiny:
    size: int = 4


class _TinyWorld(GridWorld):
    feature_kinds = ("raw",)
    default_feature_kind = "raw"

    def _features(self, kind):
        return self.reward_map[..., None]


def _tiny(config, *, key):
    reward = jax.random.normal(key, (config.size, config.size))
    return _TinyWorld(mdp=deepirl.grid_mdp(config.size, config.size), reward_map=reward)


def test_contract_accepts_a_user_benchmark():
    check_benchmark(BenchmarkEntry("tiny", _Tiny, _tiny))


def test_contract_catches_a_builder_that_ignores_its_key():
    def keyless(config, *, key):
        return _tiny(config, key=jax.random.key(0))

    with pytest.raises(ContractViolation, match="deterministic.*key is ignored"):
        check_benchmark(BenchmarkEntry("keyless", _Tiny, keyless))


def test_contract_catches_a_misshapen_reward():
    def flat(config, *, key):
        world = _tiny(config, key=key)
        return eqx.tree_at(lambda w: w.reward_map, world, world.reward_map.reshape(-1))

    with pytest.raises(ContractViolation, match="well_formed.*reward_map has shape"):
        check_benchmark(BenchmarkEntry("flat", _Tiny, flat), checks=["well_formed"])


def test_contract_catches_impure_randomness():
    rng = np.random.default_rng(0)

    def impure(config, *, key):  # hidden global randomness: the anti-pattern the contract exists for
        return _TinyWorld(mdp=deepirl.grid_mdp(4, 4), reward_map=jnp.asarray(rng.normal(size=(4, 4)), jnp.float32))

    with pytest.raises(ContractViolation, match="two builds with one key differ"):
        check_benchmark(BenchmarkEntry("impure", _Tiny, impure), checks=["deterministic"])


# --- registry ------------------------------------------------------------------------------------


def test_registry_builds_with_overrides_and_seed():
    world = make("objectworld", seed=3, size=16, colours=4)
    assert isinstance(world, Objectworld)
    assert world.config == ObjectworldConfig(size=16, colours=4)
    same = make_objectworld(ObjectworldConfig(size=16, colours=4), key=jax.random.key(3))
    assert eqx.tree_equal(world, same)
    assert world_config("binaryworld", reward_scale=1.0) == BinaryworldConfig(reward_scale=1.0)
    assert set(registered()) >= {"objectworld", "binaryworld"}


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: make("objectworld"), "exactly one of key= .* or seed="),
        (lambda: make("objectworld", seed=0, key=jax.random.key(0)), "exactly one of"),
        (lambda: make("objectworld", seed=-1), "seed must be a non-negative integer"),
        (lambda: make("objectworld", seed=0, blue_prob=0.3), "objectworld has no option 'blue_prob'"),
        (lambda: make("gridworld", seed=0), "unknown benchmark 'gridworld'"),
        (lambda: make_objectworld(key=3), "pass seed=3"),
        (lambda: make_binaryworld(ObjectworldConfig(), key=jax.random.key(0)), "config must be of type BinaryworldConfig"),
        (lambda: make("objectworld", seed=0).features("neighbourhood"), "no feature kind 'neighbourhood'"),
        (lambda: deepirl.paper.benchmarks.register("objectworld", ObjectworldConfig, make_objectworld), "already registered"),
        (lambda: deepirl.paper.benchmarks.register("x", NotADataclass, make_objectworld), "frozen dataclass"),
    ],
)
def test_registry_and_builders_reject_bad_input(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.parametrize(
    "config_type, field, value, message",
    [
        (ObjectworldConfig, "size", 1, "size must be at least 2"),
        (ObjectworldConfig, "size", 32.0, "size must be an integer"),
        (ObjectworldConfig, "colours", 1, "colours must be at least 2"),
        (ObjectworldConfig, "inner_colours", 0, "inner_colours must be at least 1"),
        (ObjectworldConfig, "placement", 1.5, r"placement must lie in \[0, 1\]"),
        (ObjectworldConfig, "determinism", -0.1, "determinism must lie in"),
        (ObjectworldConfig, "discount", 1.0, r"discount must lie in \[0, 1\)"),
        (ObjectworldConfig, "reward_scale", 0.0, r"reward_scale must lie in \(0"),
        (BinaryworldConfig, "blue_prob", float("nan"), "blue_prob must be a finite number"),
        (BinaryworldConfig, "outside_blue", 1, "outside_blue must be True or False"),
        (BinaryworldConfig, "size", True, "size must be an integer"),
    ],
)
def test_configs_reject_bad_values(config_type, field, value, message):
    with pytest.raises(ValueError, match=message):
        config_type(**{field: value})


def test_config_defaults_are_the_benchmark_values():
    assert ObjectworldConfig() == ObjectworldConfig(
        size=32, colours=2, inner_colours=None, placement=0.05, determinism=0.7, discount=0.9, reward_scale=5.0
    )
    assert ObjectworldConfig().num_inner == 2 and ObjectworldConfig(colours=6).num_inner == 6
    assert BinaryworldConfig() == BinaryworldConfig(
        size=32, blue_prob=0.5, reward_scale=5.0, outside_blue=False, determinism=0.7, discount=0.9
    )
    world = make("objectworld", seed=0)
    assert (world.height, world.width) == (32, 32)
    assert float(world.mdp.determinism) == pytest.approx(0.7)
    assert float(world.mdp.discount) == pytest.approx(0.9)


def test_same_seed_same_world_bit_for_bit():
    for name in ("objectworld", "binaryworld"):
        a, b = make(name, seed=11), make(name, seed=11)
        for kind in a.feature_kinds:
            np.testing.assert_array_equal(np.asarray(a.features(kind)), np.asarray(b.features(kind)))
        np.testing.assert_array_equal(np.asarray(a.reward_map), np.asarray(b.reward_map))
        assert not np.array_equal(np.asarray(a.reward_map), np.asarray(make(name, seed=12).reward_map))


# --- Objectworld ---------------------------------------------------------------------------------


def reward_from_distances(distances, scale=5.0):
    """SPEC §2.4 re-derived from the continuous features (outer colour 1 and 2 are columns 0, 1)."""
    near_first, near_second = distances[..., 0] < 3, distances[..., 1] < 2
    return np.where(near_first, np.where(near_second, scale, -2 * scale), 0.0)


def brute_force_distances(outer, inner, num_outer, num_inner):
    """Nearest-object Euclidean distance per colour by looping over every object (SPEC §2.3)."""
    n = outer.shape[0]
    rows, cols = np.mgrid[0:n, 0:n]
    out = np.full((n, n, num_outer + num_inner), n * math.sqrt(2.0))
    for r, c in zip(*np.nonzero(outer >= 0)):
        d = np.sqrt((rows - r) ** 2 + (cols - c) ** 2)
        for channel in (outer[r, c], num_outer + inner[r, c]):
            out[..., channel] = np.minimum(out[..., channel], d)
    return out


@settings(max_examples=10, deadline=None)
@given(seed=SEEDS)
def test_objectworld_reward_and_thermometer_follow_from_the_stored_distances(seed):
    world = make("objectworld", seed=seed)
    n, colours = 32, 4
    distances = np.asarray(world.features("continuous"))
    assert distances.shape == (n, n, colours)
    np.testing.assert_array_equal(np.asarray(world.reward_map), reward_from_distances(distances))
    discrete = np.asarray(world.features("discrete"))
    assert discrete.shape == (n, n, (n - 1) * colours) == (32, 32, 124)
    for d in range(1, n):  # block d (threshold-major) holds "distance < d" for each colour
        block = discrete[..., (d - 1) * colours : d * colours]
        np.testing.assert_array_equal(block, (distances < d).astype(block.dtype))


def test_objectworld_distances_match_brute_force_including_absent_colours():
    config = ObjectworldConfig(size=12, colours=3, inner_colours=4, placement=0.03)
    absent_seen = False
    for world in worlds(make_objectworld, config, range(8)):
        outer, inner = np.asarray(world.outer_colour), np.asarray(world.inner_colour)
        expected = brute_force_distances(outer, inner, config.num_outer, config.num_inner)
        np.testing.assert_allclose(np.asarray(world.features("continuous")), expected, rtol=1e-6)
        absent_seen |= bool(np.any(expected[0, 0] == config.absent_distance))
    assert absent_seen, "no world had an absent colour: the n·√2 case went untested"


@settings(max_examples=10, deadline=None)
@given(seed=SEEDS)
def test_objectworld_reward_is_the_chebyshev_box_rule(seed):
    """SPEC §2.4 derived: d < 3 ⇔ within the 5x5 box, d < 2 ⇔ within the 3x3 box."""
    world = make("objectworld", seed=seed)
    outer = np.asarray(world.outer_colour)
    n = outer.shape[0]

    def near(colour, radius):
        padded = np.pad(outer == colour, radius)
        return np.any([padded[radius + dr : radius + dr + n, radius + dc : radius + dc + n] for dr in range(-radius, radius + 1) for dc in range(-radius, radius + 1)], axis=0)

    expected = np.where(near(0, 2), np.where(near(1, 1), 5.0, -10.0), 0.0)
    np.testing.assert_array_equal(np.asarray(world.reward_map), expected)
    assert set(np.unique(expected)) <= {-10.0, 0.0, 5.0}


def test_objectworld_raw_features_name_the_object_on_each_cell():
    world = make("objectworld", seed=5, colours=3)
    raw = np.asarray(world.features("raw"))
    outer, inner = np.asarray(world.outer_colour), np.asarray(world.inner_colour)
    assert raw.shape == (32, 32, 6)
    occupied = outer >= 0
    np.testing.assert_array_equal(raw.sum(axis=-1), 2.0 * occupied)
    np.testing.assert_array_equal(raw[occupied, :3].argmax(axis=-1), outer[occupied])
    np.testing.assert_array_equal(raw[occupied, 3:].argmax(axis=-1), inner[occupied])
    assert np.all((outer >= 0) == (inner >= 0))


def test_objectworld_placement_rates_follow_the_rounds():
    """Round 1 (colours 1, 2) places with 0.05 on every cell; round 2 (colour 3 alone) with 0.025 on the rest."""
    config = ObjectworldConfig(colours=3)
    counts = np.zeros(3)
    inner_counts = np.zeros(3)
    batch = worlds(make_objectworld, config, range(32))
    for world in batch:
        outer = np.asarray(world.outer_colour)
        counts += [(outer == c).sum() for c in range(3)]
        inner_counts += [(np.asarray(world.inner_colour) == c).sum() for c in range(3)]
    cells = 32 * 1024
    expected = np.array([0.025, 0.025, 0.95 * 0.025]) * cells
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected)), (counts, expected)
    assert np.all(np.abs(inner_counts - counts.sum() / 3) < 5 * np.sqrt(counts.sum() / 3))


def test_objectworld_object_count_is_about_five_percent_of_cells():
    numbers = [int(w.num_objects) for w in worlds(make_objectworld, ObjectworldConfig(), range(16))]
    assert abs(np.mean(numbers) - 0.05 * 1024) < 5 * math.sqrt(0.05 * 1024 / 16), numbers


def test_objectworld_more_colours_only_add_distractors():
    two, four = make("objectworld", seed=2, colours=2), make("objectworld", seed=2, colours=4)
    np.testing.assert_array_equal(np.asarray(two.reward_map), np.asarray(four.reward_map))
    outer_two, outer_four = np.asarray(two.outer_colour), np.asarray(four.outer_colour)
    np.testing.assert_array_equal(np.where(outer_four < 2, outer_four, -1), outer_two)
    assert int(four.num_objects) > int(two.num_objects)


# The overridden Objectworld is the brute-force distance test's (another size, colour and inner colour
# counts): one compiled build for both.
@pytest.mark.parametrize("env, overrides", [("objectworld", {}),
                                             ("objectworld", {"size": 12, "colours": 3, "inner_colours": 4, "placement": 0.03}),
                                             ("binaryworld", {})])
def test_feature_depth_is_the_built_worlds(env, overrides):
    from deepirl.paper.benchmarks import feature_depth, world_config

    config = world_config(env, **overrides)
    world = make(env, seed=1, **overrides)
    for kind in world.feature_kinds:
        assert feature_depth(config, kind) == world.features(kind).shape[-1]
    with pytest.raises(ValueError, match="no feature kind 'nope'"):
        feature_depth(config, "nope")


def test_objectworld_reward_scale():
    assert set(np.unique(np.asarray(make("objectworld", seed=0, reward_scale=1.0).reward_map))) == {-2.0, 0.0, 1.0}


# --- Binaryworld ---------------------------------------------------------------------------------


def brute_force_neighbourhood(blue, outside):
    n = blue.shape[0]
    out = np.zeros((n, n, 9))
    for r in range(n):
        for c in range(n):
            for k, (dr, dc) in enumerate((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)):
                inside = 0 <= r + dr < n and 0 <= c + dc < n
                out[r, c, k] = blue[r + dr, c + dc] if inside else outside
    return out


@pytest.mark.parametrize("outside_blue", [False, True])
def test_binaryworld_features_and_reward_follow_the_definition(outside_blue):
    config = BinaryworldConfig(size=10, outside_blue=outside_blue)
    for world in worlds(make_binaryworld, config, range(4)):
        blue = np.asarray(world.blue)
        features = np.asarray(world.features("neighbourhood"))
        np.testing.assert_array_equal(features, brute_force_neighbourhood(blue, float(outside_blue)))
        np.testing.assert_array_equal(np.asarray(world.features("raw"))[..., 0], blue)
        np.testing.assert_array_equal(features[..., 4], blue)  # the centre is the cell itself
        count = features.sum(axis=-1)
        np.testing.assert_array_equal(np.asarray(world.reward_map), np.where(count == 4, 5.0, np.where(count == 5, -5.0, 0.0)))


def test_binaryworld_offsets_are_row_major():
    world = make("binaryworld", seed=4, size=10)  # the size of the definition test: one compiled build
    features, blue = np.asarray(world.features()), np.asarray(world.blue)
    np.testing.assert_array_equal(features[1:, :, 1], blue[:-1, :])  # (row - 1, col)
    np.testing.assert_array_equal(features[:, 1:, 3], blue[:, :-1])  # (row, col - 1)
    np.testing.assert_array_equal(features[:-1, :-1, 8], blue[1:, 1:])  # (row + 1, col + 1)


def test_binaryworld_colour_rate_and_reward_scale():
    # Both overrides in one config: one compiled build for the rate and the scale.
    batch = worlds(make_binaryworld, BinaryworldConfig(blue_prob=0.3, reward_scale=1.0), range(8))
    rate = np.mean([np.asarray(w.blue).mean() for w in batch])
    assert abs(rate - 0.3) < 5 * math.sqrt(0.3 * 0.7 / (8 * 1024))
    world = make("binaryworld", seed=0, blue_prob=0.3, reward_scale=1.0)
    assert set(np.unique(np.asarray(world.reward_map))) == {-1.0, 0.0, 1.0}
    assert isinstance(world, Binaryworld)


def test_binaryworld_reward_fractions_match_the_binomial():
    """Away from borders P(4 blue of 9) = P(5 of 9) = 126/512 (SPEC §3.2)."""
    batch = worlds(make_binaryworld, BinaryworldConfig(), range(8))
    inner = np.stack([np.asarray(w.reward_map)[1:-1, 1:-1] for w in batch])
    expected, samples = 126 / 512, inner.size
    tolerance = 5 * math.sqrt(expected * (1 - expected) / samples) * 3  # neighbouring cells are correlated
    assert abs(np.mean(inner > 0) - expected) < tolerance
    assert abs(np.mean(inner < 0) - expected) < tolerance


@pytest.mark.parametrize("name", ["objectworld", "binaryworld"])
def test_a_seed_names_the_same_world_in_x64_mode(name):
    # The default configs, whose float32 builds the other tests here compile.
    world = make(name, seed=6)
    with jax.enable_x64(True):
        wide = make(name, seed=6)
        assert wide.reward_map.dtype == jnp.float64
        for kind in world.feature_kinds:
            np.testing.assert_array_equal(np.asarray(wide.features(kind)), np.asarray(world.features(kind)))
    np.testing.assert_array_equal(np.asarray(wide.reward_map), np.asarray(world.reward_map))


def test_the_package_docstring_example_runs():
    import doctest

    import deepirl.paper.benchmarks

    outcome = doctest.testmod(deepirl.paper.benchmarks)
    assert outcome.attempted >= 3 and outcome.failed == 0
