"""Objectworld (SPEC §2; the IRL toolkit's objectworldbuild / objectworldfeatures, [GP11] §7.1).

An ``n x n`` grid with coloured objects, each with an *outer* and an *inner* colour. Features are
distances to the nearest object of each colour; the true reward is a small tree over two of them:

    r = +5   if d(outer 1) < 3 and d(outer 2) < 2
    r = -10  if d(outer 1) < 3 and d(outer 2) >= 2
    r =  0   otherwise

Colours are 0-based here (the toolkit's outer colour 1 is index 0); an empty cell has colour -1.
Distances are Euclidean between integer cell coordinates, so every test is done exactly on integer
squared distances (``d < 3`` is ``dx² + dy² < 9``) and the float distances are derived from them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from ...mdp import float_dtype
from ...validation import check_int, check_key, check_real, resolve_config, set_frozen
from .world import GridWorld, square_grid

__all__ = ["ObjectworldConfig", "Objectworld", "make_objectworld", "POSITIVE_LEAF", "NEGATIVE_LEAF"]

#: Leaf means of the toolkit's reward tree before scaling by ``reward_scale`` (SPEC §2.4).
POSITIVE_LEAF = 1.0
NEGATIVE_LEAF = -2.0
#: The tree's thresholds (strict ``<``) on the distances to outer colours 1 and 2 (SPEC §2.4).
OUTER_FIRST_RADIUS = 3
OUTER_SECOND_RADIUS = 2

# Larger than any squared distance on a grid we can build, small enough that adding a squared
# row offset stays inside int32.
_NO_OBJECT = 2**30


@dataclass(frozen=True)
class ObjectworldConfig:
    """Objectworld parameters; defaults are the benchmark values of SPEC §2.1.

    * ``size`` — grid side n: 32 ([TK] ``objectworlddefaultparams``, [GP11] Fig. 1, [DIRL] M = 32).
    * ``colours`` — number of outer colours c1: 2 ([TK]; the colour sweep uses 2..12, [GP11] Fig. 2).
      At least 2, because the true reward refers to outer colours 1 and 2.
    * ``inner_colours`` — number of inner colours c2; ``None`` means c2 = c1, as in every benchmark
      ([TK] ``objectworldtestcolor`` sets c2 = c1; "C colours" in [GP11]/[DIRL] means c1 = c2 = C).
    * ``placement`` — probability that an empty cell receives an object in a two-colour round: 0.05 ([TK]).
    * ``determinism`` — probability of the intended move: 0.7 ([TK] ``NIPS11_Tests``, [GP11] "30% chance
      of moving in a different random direction"; the toolkit's own default is 1.0).
    * ``discount`` — γ = 0.9 ([TK] default, never overridden in the tests).
    * ``reward_scale`` — the toolkit's ``R_SCALE`` = 5, which turns the leaf means +1 / −2 into
      +5 / −10 ([TK] ``objectworldfeatures``; the papers state only the sign pattern).
    """

    size: int = 32
    colours: int = 2
    inner_colours: int | None = None
    placement: float = 0.05
    determinism: float = 0.7
    discount: float = 0.9
    reward_scale: float = 5.0

    def __post_init__(self) -> None:
        set_frozen(self, "size", check_int("size", self.size, 2))
        set_frozen(self, "colours", check_int("colours", self.colours, 2))
        if self.inner_colours is not None:
            set_frozen(self, "inner_colours", check_int("inner_colours", self.inner_colours, 1))
        set_frozen(self, "placement", check_real("placement", self.placement, 0.0, 1.0))
        set_frozen(self, "determinism", check_real("determinism", self.determinism, 0.0, 1.0))
        set_frozen(self, "discount", check_real("discount", self.discount, 0.0, 1.0, open_high=True))
        set_frozen(self, "reward_scale", check_real("reward_scale", self.reward_scale, 0.0, math.inf, open_low=True))

    @property
    def num_outer(self) -> int:
        return self.colours

    @property
    def num_inner(self) -> int:
        return self.colours if self.inner_colours is None else self.inner_colours

    @property
    def num_rounds(self) -> int:
        """Placement rounds: one per pair of outer colours, ⌈c1 / 2⌉ (SPEC §2.2)."""
        return (self.num_outer + 1) // 2

    @property
    def absent_distance(self) -> float:
        """Distance used for a colour with no object: n·√2 (SPEC §2.3)."""
        return self.size * math.sqrt(2.0)


class Objectworld(GridWorld):
    """One Objectworld instance; build it with :func:`make_objectworld`.

    ``outer_colour`` / ``inner_colour`` ``[H, W]`` hold each cell's object colours (-1: no object);
    ``squared_distances [H, W, c1 + c2]`` the exact squared distance to the nearest object of each
    outer colour then each inner colour (``2 n²`` when a colour is absent, so its distance is n·√2).

    Feature kinds (SPEC §2.3, §4.3 of the paper):

    * ``continuous`` — the ``c1 + c2`` Euclidean distances;
    * ``discrete`` — ``(n − 1)(c1 + c2)`` thermometer indicators "distance < d", d = 1..n−1,
      threshold-major (block d holds one indicator per colour, outer then inner);
    * ``raw`` — ``c1 + c2`` per-cell channels: one-hot outer colour then one-hot inner colour of
      the object on that cell (all zero on an empty cell); nothing spatial.
    """

    config: ObjectworldConfig = eqx.field(static=True)
    outer_colour: jax.Array
    inner_colour: jax.Array
    squared_distances: jax.Array

    feature_kinds: ClassVar[tuple[str, ...]] = ("continuous", "discrete", "raw")
    #: The toolkit's default (``continuous = 0``) and the features of most benchmark runs.
    default_feature_kind: ClassVar[str] = "discrete"

    @property
    def num_objects(self) -> jax.Array:
        return jnp.sum(self.outer_colour >= 0)

    @property
    def distances(self) -> jax.Array:
        """Euclidean distances ``[H, W, c1 + c2]`` (the continuous features)."""
        return jnp.sqrt(self.squared_distances.astype(float_dtype()))

    def _features(self, kind: str) -> jax.Array:
        if kind == "continuous":
            return self.distances
        if kind == "discrete":
            return thermometer(self.squared_distances, self.config.size).astype(float_dtype())
        return jnp.concatenate(
            [
                jax.nn.one_hot(self.outer_colour, self.config.num_outer, dtype=float_dtype()),
                jax.nn.one_hot(self.inner_colour, self.config.num_inner, dtype=float_dtype()),
            ],
            axis=-1,
        )


def thermometer(squared_distances: jax.Array, size: int) -> jax.Array:
    """Indicators "distance < d" for d = 1..size−1, threshold-major: ``[..., (size − 1) · K]`` bool."""
    thresholds = jnp.arange(1, size, dtype=squared_distances.dtype) ** 2
    below = squared_distances[..., None, :] < thresholds[:, None]  # [..., d, K]
    return below.reshape(*squared_distances.shape[:-1], -1)


def place_objects(config: ObjectworldConfig, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Outer and inner colour maps ``[n, n]`` (-1 = empty) by the toolkit's procedure (SPEC §2.2).

    Round k offers outer colours {2k, 2k + 1}; a round with one colour left uses half the placement
    probability. Within a round every still-empty cell independently receives an object, so a
    round is one vectorised draw (the toolkit's in-order scan differs only in its random stream).
    Round k draws from ``fold_in(key, k)``, so raising the colour count keeps every earlier round's
    objects and only adds distractors — the toolkit's rationale for rounds.
    """
    shape = (config.size, config.size)
    outer = jnp.full(shape, -1, jnp.int32)
    inner = jnp.full(shape, -1, jnp.int32)
    for round_index in range(config.num_rounds):
        round_key = jax.random.fold_in(key, round_index)
        first = 2 * round_index
        candidates = min(2, config.num_outer - first)
        probability = config.placement if candidates == 2 else config.placement / 2
        place_key, outer_key, inner_key = jax.random.split(round_key, 3)
        # float32 draws whatever the x64 mode, so a seed names the same world in both modes.
        placed = (outer < 0) & (jax.random.uniform(place_key, shape, jnp.float32) < probability)
        new_outer = first + jax.random.randint(outer_key, shape, 0, candidates, jnp.int32)
        new_inner = jax.random.randint(inner_key, shape, 0, config.num_inner, jnp.int32)
        outer = jnp.where(placed, new_outer, outer)
        inner = jnp.where(placed, new_inner, inner)
    return outer, inner


def nearest_squared_distance(occupied: jax.Array) -> jax.Array:
    """Squared Euclidean distance ``[H, W]`` from each cell to the nearest ``True`` cell (int32).

    Separable: min over (r', c') of (r − r')² + (c − c')² = min over r' of [(r − r')² + g(r', c)],
    with g the row-wise nearest squared column offset — O(n³) work instead of O(n⁴). Cells with no
    occupied cell at all get a value of at least ``_NO_OBJECT``.
    """
    height, width = occupied.shape
    cols = jnp.arange(width, dtype=jnp.int32)
    rows = jnp.arange(height, dtype=jnp.int32)
    col_offsets = (cols[:, None] - cols[None, :]) ** 2  # [c, c']
    row_offsets = (rows[:, None] - rows[None, :]) ** 2  # [r, r']
    within_row = jnp.min(jnp.where(occupied[:, None, :], col_offsets[None], _NO_OBJECT), axis=2)  # [r', c]
    return jnp.min(row_offsets[:, :, None] + within_row[None, :, :], axis=1)


def colour_squared_distances(config: ObjectworldConfig, outer: jax.Array, inner: jax.Array) -> jax.Array:
    """``[n, n, c1 + c2]``: squared distance to the nearest object of each outer, then inner, colour."""
    absent = 2 * config.size**2
    masks = [outer == c for c in range(config.num_outer)] + [inner == c for c in range(config.num_inner)]
    distances = [nearest_squared_distance(mask) for mask in masks]
    return jnp.stack([jnp.where(d >= _NO_OBJECT, absent, d) for d in distances], axis=-1)


def objectworld_reward(config: ObjectworldConfig, squared_distances: jax.Array) -> jax.Array:
    """The true reward map ``[n, n]`` from the squared distances (SPEC §2.4)."""
    near_first = squared_distances[..., 0] < OUTER_FIRST_RADIUS**2
    near_second = squared_distances[..., 1] < OUTER_SECOND_RADIUS**2
    leaf = jnp.where(near_second, POSITIVE_LEAF, NEGATIVE_LEAF)
    return jnp.where(near_first, config.reward_scale * leaf, 0.0).astype(float_dtype())


@functools.partial(jax.jit, static_argnums=0)
def _build(config: ObjectworldConfig, key: jax.Array) -> Objectworld:
    outer, inner = place_objects(config, key)
    squared = colour_squared_distances(config, outer, inner)
    return Objectworld(
        mdp=square_grid(config),
        reward_map=objectworld_reward(config, squared),
        config=config,
        outer_colour=outer,
        inner_colour=inner,
        squared_distances=squared,
    )


def make_objectworld(config: ObjectworldConfig | None = None, *, key: Any) -> Objectworld:
    """An Objectworld drawn with ``key``: a pure function of ``(config, key)``, jittable and vmappable."""
    config = resolve_config(config, ObjectworldConfig)
    check_key(key)
    return _build(config, key)
