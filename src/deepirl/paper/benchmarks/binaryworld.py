"""Binaryworld (SPEC §3; [DIRL] §4.2, reference implementation [DGP] ``binaryworldbuild``).

Every cell is blue or red. A cell's features are the colours of its 3x3 neighbourhood; its true
reward depends only on how many of those nine cells are blue:

    r = +scale  if exactly 4 are blue
    r = -scale  if exactly 5 are blue
    r =  0      otherwise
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
from ...validation import check_bool, check_int, check_key, check_real, resolve_config, set_frozen
from .world import GridWorld, square_grid

__all__ = ["BinaryworldConfig", "Binaryworld", "make_binaryworld", "NEIGHBOURHOOD_OFFSETS"]

#: ``(row, col)`` offsets of the 3x3 neighbourhood in feature order: row offset outer, column
#: offset inner (SPEC §3.2: the library's row-major order; [DGP] lists them x-major).
NEIGHBOURHOOD_OFFSETS = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1))
#: Blue counts that carry reward ([DIRL] §4.2): +scale for exactly 4 of 9, −scale for exactly 5.
POSITIVE_BLUE_COUNT = 4
NEGATIVE_BLUE_COUNT = 5


@dataclass(frozen=True)
class BinaryworldConfig:
    """Binaryworld parameters; defaults are the library's recommendation of SPEC §3.2.

    * ``size`` — grid side n: 32 ([DGP] ``binaryworlddefaultparams``; [DIRL] does not say — inferred).
    * ``blue_prob`` — probability that a cell is blue: 0.5 ([DGP] ``placeblue_prob``).
    * ``reward_scale`` — magnitude of the ±reward: 5 ([DGP] ``R_SCALE``). The paper's text states
      ±1: pass ``reward_scale=1.0``. The scale sets how optimal the soft expert is (SPEC §3.2).
    * ``outside_blue`` — colour of neighbours outside the grid: ``False`` ("pad with red", [DGP];
      inferred for [DIRL]); ``True`` counts them as blue.
    * ``determinism`` — 0.7, as Objectworld's benchmarks (SPEC §3.2 recommendation; [DGP] default 1.0).
    * ``discount`` — γ = 0.9 ([DGP] default).
    """

    size: int = 32
    blue_prob: float = 0.5
    reward_scale: float = 5.0
    outside_blue: bool = False
    determinism: float = 0.7
    discount: float = 0.9

    def __post_init__(self) -> None:
        set_frozen(self, "size", check_int("size", self.size, 1))
        set_frozen(self, "blue_prob", check_real("blue_prob", self.blue_prob, 0.0, 1.0))
        set_frozen(self, "reward_scale", check_real("reward_scale", self.reward_scale, 0.0, math.inf, open_low=True))
        set_frozen(self, "outside_blue", check_bool("outside_blue", self.outside_blue))
        set_frozen(self, "determinism", check_real("determinism", self.determinism, 0.0, 1.0))
        set_frozen(self, "discount", check_real("discount", self.discount, 0.0, 1.0, open_high=True))


class Binaryworld(GridWorld):
    """One Binaryworld instance; build it with :func:`make_binaryworld`.

    ``blue [H, W]`` is the colour map. Feature kinds:

    * ``neighbourhood`` — the 9 colours (1 = blue) of the 3x3 block in :data:`NEIGHBOURHOOD_OFFSETS`
      order, cells outside the grid as ``config.outside_blue`` says;
    * ``raw`` — the blue map alone, one channel.
    """

    config: BinaryworldConfig = eqx.field(static=True)
    blue: jax.Array

    feature_kinds: ClassVar[tuple[str, ...]] = ("neighbourhood", "raw")
    default_feature_kind: ClassVar[str] = "neighbourhood"

    def _features(self, kind: str) -> jax.Array:
        if kind == "neighbourhood":
            return neighbourhood(self.blue, self.config.outside_blue).astype(float_dtype())
        return self.blue[..., None].astype(float_dtype())


def neighbourhood(blue: jax.Array, outside_blue: bool) -> jax.Array:
    """``[H, W, 9]`` bool: the colour of each cell's 3x3 neighbours, in ``NEIGHBOURHOOD_OFFSETS`` order."""
    height, width = blue.shape
    padded = jnp.pad(blue, 1, constant_values=outside_blue)
    return jnp.stack(
        [padded[1 + dr : 1 + dr + height, 1 + dc : 1 + dc + width] for dr, dc in NEIGHBOURHOOD_OFFSETS],
        axis=-1,
    )


def binaryworld_reward(config: BinaryworldConfig, blue: jax.Array) -> jax.Array:
    """The true reward map ``[H, W]`` from the blue map (SPEC §3.1)."""
    count = jnp.sum(neighbourhood(blue, config.outside_blue), axis=-1)
    sign = jnp.where(count == POSITIVE_BLUE_COUNT, 1.0, jnp.where(count == NEGATIVE_BLUE_COUNT, -1.0, 0.0))
    return (config.reward_scale * sign).astype(float_dtype())


@functools.partial(jax.jit, static_argnums=0)
def _build(config: BinaryworldConfig, key: jax.Array) -> Binaryworld:
    # float32 draws whatever the x64 mode, so a seed names the same world in both modes.
    blue = jax.random.uniform(key, (config.size, config.size), jnp.float32) < config.blue_prob
    return Binaryworld(
        mdp=square_grid(config),
        reward_map=binaryworld_reward(config, blue),
        config=config,
        blue=blue,
    )


def make_binaryworld(config: BinaryworldConfig | None = None, *, key: Any) -> Binaryworld:
    """A Binaryworld drawn with ``key``: a pure function of ``(config, key)``, jittable and vmappable."""
    config = resolve_config(config, BinaryworldConfig)
    check_key(key)
    return _build(config, key)
